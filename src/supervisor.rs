//! One Leader/Follower pair: each tick reads its follower, reads its leader from the board,
//! steps the controller and commands the wheels. Also the Leader's observer, which feeds the board.
use std::sync::Arc;
use std::time::{Duration, Instant};

use tracing::{info, warn};

use crate::board::{Board, Pose, SlotWriter};
use crate::config::{Band, BandState, Config, RoverId};
use crate::control::{Command, Controller, Diagnostics, Observation};
use crate::daemon::link::{Link, LinkError};
use crate::metrics::{CommandTiming, FollowerMetrics};
use crate::record::{GainColumns, RecordError, Recorder, SummaryRow, Tally, TickRow};
use crate::wire::{Action, Request};

/// One instant of a run, as every thread of the run counts it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stamp {
    /// Simulated seconds since the run started.
    pub sim_s: f64,
    /// The stamp put on poses: wall-clock ns since the run started in real time,
    /// simulated ns in lockstep, so that ages are deterministic there.
    pub ns: u64,
}

/// Where the current time comes from.
pub trait Clock {
    fn now(&self) -> Stamp;
}

/// Real time: wall clock scaled to simulated time.
#[derive(Debug, Clone, Copy)]
pub struct RunClock {
    pub start: Instant,
    pub time_scale: f64,
    /// Control period in simulated seconds.
    pub period_s: f64,
}

impl RunClock {
    pub fn sim_time(&self, at: Instant) -> f64 {
        at.saturating_duration_since(self.start).as_secs_f64() * self.time_scale
    }
    pub fn period_wall(&self) -> Duration {
        Duration::from_secs_f64(self.period_s / self.time_scale)
    }
    /// Wall-clock instant of tick `k`.
    pub fn tick_at(&self, k: u64) -> Instant {
        self.start + self.period_wall().mul_f64(k as f64)
    }
    /// Tick `k` as `Stamp::ns` counts it: ns since the run started.
    pub fn tick_ns(&self, k: u64) -> u64 {
        self.tick_at(k)
            .saturating_duration_since(self.start)
            .as_nanos() as u64
    }
}

impl Clock for RunClock {
    fn now(&self) -> Stamp {
        let at = Instant::now();
        Stamp {
            sim_s: self.sim_time(at),
            ns: at.saturating_duration_since(self.start).as_nanos() as u64,
        }
    }
}

/// Lockstep: the time is the world's, as the last `World,step` reply gave it.
#[derive(Debug, Clone, Copy)]
pub struct StepClock {
    pub sim_s: f64,
}

impl Clock for StepClock {
    fn now(&self) -> Stamp {
        Stamp {
            sim_s: self.sim_s,
            ns: (self.sim_s * 1e9).round() as u64,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum TickError {
    #[error(transparent)]
    Link(#[from] LinkError),
    #[error(transparent)]
    Record(#[from] RecordError),
    #[error("reply to {request} has {got} values, expected {expected}")]
    Shape {
        request: &'static str,
        expected: usize,
        got: usize,
    },
}

fn values<const N: usize>(v: &[f64], request: &'static str) -> Result<[f64; N], TickError> {
    v.try_into().map_err(|_| TickError::Shape {
        request,
        expected: N,
        got: v.len(),
    })
}

/// Speed from two successive position samples.
#[derive(Debug, Clone, Copy, Default)]
struct MotionEstimate {
    last: Option<(f64, f64, f64)>,
    speed: f64,
    heading_deg: Option<f64>,
}

impl MotionEstimate {
    /// Feeds a sample at simulated time `t`; returns true when the position moved.
    fn update(&mut self, x: f64, z: f64, t: f64) -> bool {
        match self.last {
            Some((lx, lz, lt)) if (x, z) == (lx, lz) => {
                // The Leader's GPS repeats between 4 Hz refreshes: keep the last estimate,
                // but a rover that has not moved for a second has stopped.
                if t - lt > 1.0 {
                    self.speed = 0.0;
                }
                false
            }
            Some((lx, lz, lt)) => {
                let dt = t - lt;
                if dt > 0.0 {
                    self.speed = (x - lx).hypot(z - lz) / dt;
                }
                self.heading_deg = Some((x - lx).atan2(z - lz).to_degrees().rem_euclid(360.0));
                self.last = Some((x, z, t));
                true
            }
            None => {
                self.last = Some((x, z, t));
                false
            }
        }
    }
}

/// Polls the Leader's GPS and publishes its pose, heading and speed derived from motion.
pub struct LeaderObserver {
    name: String,
    writer: SlotWriter,
    motion: MotionEstimate,
    start_heading_deg: f64,
    gps: Request,
}

impl LeaderObserver {
    pub fn new(cfg: &Config, writer: SlotWriter) -> Self {
        let leader = cfg.topology.leader();
        Self {
            name: leader.name.clone(),
            writer,
            motion: MotionEstimate::default(),
            start_heading_deg: leader.start.heading_deg,
            gps: Request::call(leader.name.clone(), Action::Gps),
        }
    }

    /// Sends `ready` (the Leader starts driving) and waits briefly for its confirmation.
    pub fn start(&mut self, link: &mut Link) -> Result<(), LinkError> {
        link.send(&Request::Ready)?;
        match link.read_raw_line()? {
            Some(line) => info!(leader = %self.name, confirmation = %line, "Leader started"),
            None => warn!(leader = %self.name, "no confirmation of `ready`; going on"),
        }
        Ok(())
    }

    pub fn tick(&mut self, link: &mut Link, clock: &dyn Clock) -> Result<(), TickError> {
        let reply = link.request(&self.gps)?;
        let now = clock.now();
        let [x, z] = values::<2>(&reply.values, "GPS()")?;
        self.feed(x, z, now);
        Ok(())
    }

    /// A tick without a socket: observe a GPS fix and publish the pose.
    pub fn feed(&mut self, x: f64, z: f64, now: Stamp) {
        let pose = self.observe(x, z, now);
        self.writer.publish(pose);
    }

    /// The pure part of a tick: a GPS fix in, the Leader's pose out.
    pub fn observe(&mut self, x: f64, z: f64, now: Stamp) -> Pose {
        self.motion.update(x, z, now.sim_s);
        Pose {
            x,
            z,
            heading_deg: self.motion.heading_deg.unwrap_or(self.start_heading_deg),
            speed: self.motion.speed,
            sampled_ns: now.ns,
            intent_accel: 0.0,
        }
    }
}

/// What one tick decided.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    pub command: Command,
    /// `None` when the tick lacked a sample of the follower or a pose of its leader.
    pub tick: Option<TickBasis>,
}

/// Everything a tick's decision rested on, for the records.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickBasis {
    pub time_s: f64,
    pub own: Pose,
    pub leader: Pose,
    pub leader_age_ms: f64,
    pub command: Command,
    pub diag: Diagnostics,
    pub state: BandState,
}

/// A follower's figures over the ticks so far.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Figures {
    pub tally: Tally,
    /// Infinite before the first tick.
    pub min_distance: f64,
    pub spacing_rms: f64,
}

/// One follower's control loop state.
pub struct Supervisor {
    name: String,
    leader_name: String,
    leader: RoverId,
    board: Arc<Board>,
    writer: SlotWriter,
    controller: Controller,
    band: Band,
    period_s: f64,
    gains: GainColumns,
    /// `None` in the tuner's in-process episodes, which keep only the figures.
    recorder: Option<Recorder>,
    tally: Tally,
    min_distance: f64,
    /// Sum of squared spacing errors (distance - optimal), for the RMS.
    spacing_sq_sum: f64,
    motion: MotionEstimate,
    /// The follower's pose from this tick's sample phase, for the act phase.
    sampled: Option<(Pose, f64)>,
    gps: Request,
    compass: Request,
    /// Timing figures for the summary and the metrics endpoint; `None` in the tuner's
    /// episodes, which send no commands.
    metrics: Option<Arc<FollowerMetrics>>,
    /// When this tick's own pose request went out (run clock ns), for the tick latency.
    tick_started_ns: Option<u64>,
}

impl Supervisor {
    pub fn new(cfg: &Config, id: RoverId, writer: SlotWriter, recorder: Option<Recorder>) -> Self {
        let spec = cfg.topology.get(id);
        let leader = spec.follows.unwrap_or(RoverId(0));
        Self {
            name: spec.name.clone(),
            leader_name: cfg.topology.get(leader).name.clone(),
            leader,
            board: Arc::clone(writer.board()),
            writer,
            controller: Controller::new(&cfg.control.law, cfg.band.optimal(), cfg.control.period_s),
            band: cfg.band,
            period_s: cfg.control.period_s,
            gains: GainColumns::of(&cfg.control.law),
            recorder,
            tally: Tally::default(),
            min_distance: f64::INFINITY,
            spacing_sq_sum: 0.0,
            motion: MotionEstimate::default(),
            sampled: None,
            gps: Request::call(spec.name.clone(), Action::Gps),
            compass: Request::call(spec.name.clone(), Action::GetCompass),
            metrics: None,
            tick_started_ns: None,
        }
    }

    /// The rover this Supervisor drives.
    pub fn id(&self) -> RoverId {
        self.writer.id()
    }

    /// The rover it follows.
    pub fn leader(&self) -> RoverId {
        self.leader
    }

    pub fn leader_name(&self) -> &str {
        &self.leader_name
    }

    /// The leader's latest pose on the board.
    pub fn leader_pose(&self) -> Option<Pose> {
        self.board.read(self.leader)
    }

    /// From now on every command is timed into `metrics`.
    pub fn attach_metrics(&mut self, metrics: Arc<FollowerMetrics>) {
        self.metrics = Some(metrics);
    }

    pub fn metrics(&self) -> Option<&Arc<FollowerMetrics>> {
        self.metrics.as_ref()
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    /// One control tick in real time: sample, then act at once.
    pub fn tick(&mut self, link: &mut Link, clock: &dyn Clock) -> Result<(), TickError> {
        self.sample(link, clock)?;
        self.act(link, clock)
    }

    /// Phase 1: read the follower's GPS and compass and publish its pose, so the next
    /// Supervisor sees it as early as possible.
    pub fn sample(&mut self, link: &mut Link, clock: &dyn Clock) -> Result<(), TickError> {
        self.sampled = None;
        // The pose is stamped when its GPS request goes out: the simulator samples the
        // position after that, never before, so ages are never understated. (The reply's
        // arrival is not seen: with a message gap it comes while the compass request waits.)
        let now = clock.now();
        self.tick_started_ns = Some(now.ns);
        // Both requests go out before either reply is read: one round trip, not two.
        let (gps, compass) = link.request_two(&self.gps, &self.compass)?;
        let [x, z] = values::<2>(&gps.values, "GPS()")?;
        let [heading] = values::<1>(&compass.values, "getCompass()")?;
        self.feed(x, z, heading, now);
        Ok(())
    }

    /// Phase 1 without a socket: observe a sample and publish it to the board.
    pub fn feed(&mut self, x: f64, z: f64, heading_deg: f64, now: Stamp) {
        let pose = self.observe(x, z, heading_deg, now);
        self.writer.publish(pose);
    }

    /// The pure part of phase 1.
    pub fn observe(&mut self, x: f64, z: f64, heading_deg: f64, now: Stamp) -> Pose {
        self.motion.update(x, z, now.sim_s);
        let pose = Pose {
            x,
            z,
            heading_deg,
            speed: self.motion.speed,
            sampled_ns: now.ns,
            intent_accel: self.controller.intent_accel(),
        };
        self.sampled = Some((pose, now.sim_s));
        pose
    }

    /// Phase 2: read the leader from the board, decide, command the wheels, record.
    pub fn act(&mut self, link: &mut Link, clock: &dyn Clock) -> Result<(), TickError> {
        let leader = self.board.read(self.leader);
        let decision = self.decide(leader, clock.now());
        link.send(&set_power(&self.name, decision.command))?;
        if let Some(m) = &self.metrics {
            m.on_command(&CommandTiming {
                tick_started_ns: self.tick_started_ns.take(),
                sent_ns: clock.now().ns,
                leader_sampled_ns: decision.tick.map(|d| d.leader.sampled_ns),
                outcome: decision.tick.map(|d| (d.diag.distance, d.state)),
            });
        }
        if let (Some(d), true) = (decision.tick, self.recorder.is_some()) {
            let row = self.row(&d);
            if let Some(r) = self.recorder.as_mut() {
                r.write(&row)?;
            }
        }
        Ok(())
    }

    /// The pure part of phase 2: the command for this tick and, if the tick had both a
    /// sample of the follower and a pose of its leader, what it was based on.
    pub fn decide(&mut self, leader: Option<Pose>, now: Stamp) -> Decision {
        let (Some((own, t)), Some(leader)) = (self.sampled.take(), leader) else {
            return Decision {
                command: Command::STOP,
                tick: None,
            };
        };
        let leader_age_ms = now.ns.saturating_sub(leader.sampled_ns) as f64 / 1e6;
        let out = self.controller.step(&Observation {
            follower_x: own.x,
            follower_z: own.z,
            follower_heading_deg: own.heading_deg,
            follower_speed: own.speed,
            leader_x: leader.x,
            leader_z: leader.z,
            leader_heading_deg: leader.heading_deg,
            leader_speed: leader.speed,
            leader_age_s: leader_age_ms / 1000.0,
            now_s: t,
            leader_is_follower: self.leader != RoverId(0),
            leader_intent_accel: leader.intent_accel,
        });
        let state = self.band.classify(out.diag.distance);
        self.tally.add(state);
        self.min_distance = self.min_distance.min(out.diag.distance);
        self.spacing_sq_sum += out.diag.linear_error * out.diag.linear_error;
        Decision {
            command: out.command,
            tick: Some(TickBasis {
                time_s: t,
                own,
                leader,
                leader_age_ms,
                command: out.command,
                diag: out.diag,
                state,
            }),
        }
    }

    /// The record of one tick.
    fn row(&self, d: &TickBasis) -> TickRow {
        let g = &self.gains;
        TickRow {
            time: d.time_s,
            delta_time: self.period_s,
            follower_world_cs_x: d.own.x,
            follower_world_cs_z: d.own.z,
            follower_compass_heading: d.own.heading_deg,
            leader_world_cs_x: d.leader.x,
            leader_world_cs_z: d.leader.z,
            leader_follower_cs_x: d.diag.leader_follower_x,
            leader_follower_cs_z: d.diag.leader_follower_z,
            compass_relative_error_heading: d.diag.theta_rad.to_degrees(),
            linear_distance_error: d.diag.linear_error,
            omega: d.diag.omega,
            v: d.diag.v,
            v_without_angle_error: d.diag.v_without_angle,
            v_max: g.v_max,
            left_wheel_velocity: d.command.left,
            right_wheel_velocity: d.command.right,
            follower_wheel_radius: g.follower_wheel_radius,
            follower_axle_length: g.follower_axle_length,
            proportional_gain: g.proportional_gain,
            integral_gain: g.integral_gain,
            derivative_gain: g.derivative_gain,
            logistic_function_mid: g.logistic_function_mid,
            logistic_function_growth_rate: g.logistic_function_growth_rate,
            lin_val_err_deriv_coeff: g.lin_val_err_deriv_coeff,
            max_follower_distance: self.band.too_far,
            min_follower_distance: self.band.too_close,
            optimal_follower_distance: self.band.optimal(),
            rover: self.name.clone(),
            leader: self.leader_name.clone(),
            distance: d.diag.distance,
            band_state: d.state.as_str(),
            follower_speed: d.own.speed,
            leader_compass_heading: d.leader.heading_deg,
            leader_speed: d.leader.speed,
            leader_pose_age_ms: d.leader_age_ms,
        }
    }

    /// The figures so far, without flushing anything.
    pub fn figures(&self) -> Figures {
        Figures {
            tally: self.tally,
            min_distance: self.min_distance,
            spacing_rms: self.spacing_rms(),
        }
    }

    fn spacing_rms(&self) -> f64 {
        match self.tally.ticks() {
            0 => 0.0,
            n => (self.spacing_sq_sum / n as f64).sqrt(),
        }
    }

    /// Stops the follower: `setLRPower(0,0)`.
    pub fn stop(&mut self, link: &mut Link) -> Result<(), LinkError> {
        link.send(&set_power(&self.name, Command::STOP))
    }

    /// Flushes the records and returns the run's figures.
    pub fn finish(mut self) -> (SummaryRow, Result<(), RecordError>) {
        let flushed = self.recorder.as_mut().map_or(Ok(()), Recorder::flush);
        let min = if self.min_distance.is_finite() {
            self.min_distance
        } else {
            0.0
        };
        let row = SummaryRow::new(
            &self.name,
            &self.leader_name,
            &self.tally,
            min,
            self.spacing_rms(),
            self.gains,
        );
        let row = match &self.metrics {
            Some(m) => row.with_timing(&m.snapshot()),
            None => row,
        };
        (row, flushed)
    }
}

pub fn set_power(name: &str, c: Command) -> Request {
    Request::call(
        name.to_string(),
        Action::SetLrPower {
            left: f64::from(c.left),
            right: f64::from(c.right),
        },
    )
}
