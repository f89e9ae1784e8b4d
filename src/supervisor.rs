//! One Leader/Follower pair: each tick reads its follower, reads its leader from the board,
//! steps the controller and commands the wheels. Also the Leader's observer, which feeds the board.
use std::sync::Arc;
use std::time::{Duration, Instant};

use tracing::{info, warn};

use crate::board::{Board, Pose, SlotWriter};
use crate::config::{Band, Config, RoverId};
use crate::control::{Command, Controller, Observation};
use crate::daemon::link::{Link, LinkError};
use crate::record::{GainColumns, RecordError, Recorder, SummaryRow, Tally, TickRow};
use crate::wire::{Action, Request};

/// Wall clock to simulated time for one run.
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
    board: Arc<Board>,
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
            board: Arc::clone(writer.board()),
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

    pub fn tick(&mut self, link: &mut Link, clock: &RunClock) -> Result<(), TickError> {
        let reply = link.request(&self.gps)?;
        let sampled = Instant::now();
        let [x, z] = values::<2>(&reply.values, "GPS()")?;
        self.motion.update(x, z, clock.sim_time(sampled));
        self.writer.publish(Pose {
            x,
            z,
            heading_deg: self.motion.heading_deg.unwrap_or(self.start_heading_deg),
            speed: self.motion.speed,
            sampled_ns: self.board.ns_at(sampled),
        });
        Ok(())
    }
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
    recorder: Recorder,
    tally: Tally,
    min_distance: f64,
    motion: MotionEstimate,
    gps: Request,
    compass: Request,
}

impl Supervisor {
    pub fn new(cfg: &Config, id: RoverId, writer: SlotWriter, recorder: Recorder) -> Self {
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
            motion: MotionEstimate::default(),
            gps: Request::call(spec.name.clone(), Action::Gps),
            compass: Request::call(spec.name.clone(), Action::GetCompass),
        }
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    /// One control tick: sample, publish, decide, command, record.
    pub fn tick(&mut self, link: &mut Link, clock: &RunClock) -> Result<(), TickError> {
        let tick_started = Instant::now();
        let gps = link.request(&self.gps)?;
        let sampled = Instant::now();
        let [x, z] = values::<2>(&gps.values, "GPS()")?;
        let compass = link.request(&self.compass)?;
        let [heading] = values::<1>(&compass.values, "getCompass()")?;
        let t = clock.sim_time(sampled);
        self.motion.update(x, z, t);
        // Published before the controller runs so the next Supervisor sees it at once.
        self.writer.publish(Pose {
            x,
            z,
            heading_deg: heading,
            speed: self.motion.speed,
            sampled_ns: self.board.ns_at(sampled),
        });
        let Some(leader) = self.leader_pose(clock, tick_started) else {
            link.send(&set_power(&self.name, Command::STOP))?;
            return Ok(());
        };
        let out = self.controller.step(&Observation {
            follower_x: x,
            follower_z: z,
            follower_heading_deg: heading,
            leader_x: leader.x,
            leader_z: leader.z,
        });
        link.send(&set_power(&self.name, out.command))?;
        let leader_age = self.board.age(&leader);
        let state = self.band.classify(out.diag.distance);
        self.tally.add(state);
        self.min_distance = self.min_distance.min(out.diag.distance);
        let g = &self.gains;
        self.recorder.write(&TickRow {
            time: t,
            delta_time: self.period_s,
            follower_world_cs_x: x,
            follower_world_cs_z: z,
            follower_compass_heading: heading,
            leader_world_cs_x: leader.x,
            leader_world_cs_z: leader.z,
            leader_follower_cs_x: out.diag.leader_follower_x,
            leader_follower_cs_z: out.diag.leader_follower_z,
            compass_relative_error_heading: out.diag.theta_rad.to_degrees(),
            linear_distance_error: out.diag.linear_error,
            omega: out.diag.omega,
            v: out.diag.v,
            v_without_angle_error: out.diag.v_without_angle,
            v_max: g.v_max,
            left_wheel_velocity: out.command.left,
            right_wheel_velocity: out.command.right,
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
            distance: out.diag.distance,
            band_state: state.as_str(),
            follower_speed: self.motion.speed,
            leader_compass_heading: leader.heading_deg,
            leader_speed: leader.speed,
            leader_pose_age_ms: leader_age.as_secs_f64() * 1000.0,
        })?;
        Ok(())
    }

    /// The leader's pose, waiting (at most half a period) for one sampled in this tick.
    ///
    /// Every Supervisor wakes at the same instant, so without the wait about half the reads
    /// got the leader's pose of the previous tick: the referee measured the daemon's in-band
    /// shares up to 5 points too high from that alone. In sequential mode the leader always
    /// ticked first, so this never waits.
    fn leader_pose(&self, clock: &RunClock, tick_started: Instant) -> Option<Pose> {
        let period = clock.period_wall();
        let k = (tick_started
            .saturating_duration_since(clock.start)
            .as_secs_f64()
            / period.as_secs_f64()) as u64;
        let this_tick_ns = self.board.ns_at(clock.tick_at(k));
        let deadline = tick_started + period / 2;
        loop {
            let pose = self.board.read(self.leader);
            match pose {
                Some(p) if p.sampled_ns >= this_tick_ns => return pose,
                _ if Instant::now() >= deadline => return pose,
                _ => std::thread::sleep(Duration::from_micros(50)),
            }
        }
    }

    /// Stops the follower: `setLRPower(0,0)`.
    pub fn stop(&mut self, link: &mut Link) -> Result<(), LinkError> {
        link.send(&set_power(&self.name, Command::STOP))
    }

    /// Flushes the records and returns the run's figures.
    pub fn finish(mut self) -> (SummaryRow, Result<(), RecordError>) {
        let flushed = self.recorder.flush();
        let min = if self.min_distance.is_finite() {
            self.min_distance
        } else {
            0.0
        };
        (
            SummaryRow::new(&self.name, &self.leader_name, &self.tally, min, self.gains),
            flushed,
        )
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
