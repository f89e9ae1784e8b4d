//! One Leader/Follower pair: each tick reads its follower, reads its leader from the board,
//! steps the controller and commands the wheels. Also the Leader's observer, which feeds the board.
//!
//! The watchdog lives here: a tick without a fresh pose of the leader, or without the
//! follower's own pose, commands `setLRPower(0,0)` instead of the controller's output, and
//! the first tick with fresh data again starts from a reset controller.
use std::sync::Arc;
use std::time::{Duration, Instant};

use tracing::{debug, info, warn};

use crate::board::{Board, Pose, SlotWriter};
use crate::config::{Band, BandState, Config, RoverId};
use crate::control::{Command, Controller, Diagnostics, Observation};
use crate::daemon::link::{Link, LinkError};
use crate::metrics::{CommandTiming, FollowerMetrics};
use crate::real::Real;
use crate::record::{GainColumns, Health, RecordError, Recorder, SummaryRow, Tally, TickRow};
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
            + RUN_NS_ORIGIN
    }
}

impl Clock for RunClock {
    fn now(&self) -> Stamp {
        let at = Instant::now();
        Stamp {
            sim_s: self.sim_time(at),
            ns: at.saturating_duration_since(self.start).as_nanos() as u64 + RUN_NS_ORIGIN,
        }
    }
}

/// `Stamp::ns` of the run's start. The priming sample, taken before the run's clock starts,
/// is stamped 0, so it is always older than anything sampled in tick 0.
pub const RUN_NS_ORIGIN: u64 = 1;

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
    #[error("reply to {request} has a value beyond +-1e9")]
    OutOfRange { request: &'static str },
}

/// Largest magnitude a position or heading from the simulator may have: past it the
/// differences the laws take overflow, so such a reply is a bad one.
const MAX_REPLY_VALUE: f64 = 1e9;

fn values<const N: usize>(v: &[f64], request: &'static str) -> Result<[f64; N], TickError> {
    if v.iter().any(|x| x.abs() > MAX_REPLY_VALUE) {
        return Err(TickError::OutOfRange { request });
    }
    v.try_into().map_err(|_| TickError::Shape {
        request,
        expected: N,
        got: v.len(),
    })
}

/// Speed (and heading) from two successive position samples; on lanes, of four episodes'
/// rovers sampled at the same instants.
#[derive(Debug, Clone, Copy)]
pub struct MotionEstimate<R: Real = f64> {
    /// A first sample has come.
    started: bool,
    /// The last sample that moved: x, z, time.
    last: (R, R, R),
    pub speed: R,
    /// The last displacement, whose direction is the heading of motion, and in which lanes
    /// there has been one.
    moved: (R, R),
    has_moved: R::Mask,
}

impl<R: Real> Default for MotionEstimate<R> {
    fn default() -> Self {
        let zero = R::splat(0.0);
        Self {
            started: false,
            last: (zero, zero, zero),
            speed: zero,
            moved: (zero, zero),
            has_moved: zero.lt(zero),
        }
    }
}

impl<R: Real> MotionEstimate<R> {
    /// Feeds a sample at simulated time `t`.
    #[inline(always)]
    pub fn update(&mut self, x: R, z: R, t: f64) {
        let t = R::splat(t);
        if !self.started {
            self.started = true;
            self.last = (x, z, t);
            return;
        }
        let (lx, lz, lt) = self.last;
        let dt = t - lt;
        let zero = R::splat(0.0);
        let same = x.eq(lx) & z.eq(lz);
        // The Leader's GPS repeats between 4 Hz refreshes: keep the last estimate, but a
        // rover that has not moved for a second has stopped.
        let speed = R::select(same & dt.gt(R::splat(1.0)), zero, self.speed);
        let moved = !same;
        let (dx, dz) = (x - lx, z - lz);
        let fresh = (dx * dx + dz * dz).sqrt() / dt;
        self.speed = R::select(moved & dt.gt(zero), fresh, speed);
        self.moved = (
            R::select(moved, dx, self.moved.0),
            R::select(moved, dz, self.moved.1),
        );
        self.has_moved = self.has_moved | moved;
        self.last = (
            R::select(moved, x, lx),
            R::select(moved, z, lz),
            R::select(moved, t, lt),
        );
    }
}

impl MotionEstimate {
    /// Compass heading of the last motion, degrees; worked out only when asked for (the
    /// Leader's), since followers have a compass.
    fn heading_deg(&self) -> Option<f64> {
        let (dx, dz) = self.moved;
        self.has_moved
            .then(|| dx.atan2(dz).to_degrees().rem_euclid(360.0))
    }
}

/// Why the watchdog stopped a follower on a tick instead of letting the controller drive it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopCause {
    /// No connection to the follower's channel.
    Disconnected,
    /// The follower's own GPS or compass could not be read this tick.
    FollowerUnread,
    /// The leader has no pose on the board yet.
    NoLeaderPose,
    /// The leader's pose is older than `[daemon] stale_after_ms`.
    LeaderStale,
}

impl StopCause {
    /// As written in the records' `watchdog` column.
    pub fn as_str(self) -> &'static str {
        match self {
            StopCause::Disconnected => "disconnected",
            StopCause::FollowerUnread => "follower_unread",
            StopCause::NoLeaderPose => "no_leader_pose",
            StopCause::LeaderStale => "leader_stale",
        }
    }
}

/// A run of consecutive stopped ticks.
#[derive(Debug, Clone, Copy)]
struct Episode {
    cause: StopCause,
    since_s: f64,
    ticks: u64,
}

/// Records are flushed at least this often, so a crash or a kill loses little.
const FLUSH_EVERY_ROWS: u32 = 10;

/// Polls the Leader's GPS and publishes its pose, heading and speed derived from motion.
pub struct LeaderObserver {
    name: String,
    writer: SlotWriter,
    motion: MotionEstimate,
    start_heading_deg: f64,
    gps: Request,
    health: Health,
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
            health: Health::default(),
        }
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    /// Bad replies, timeouts and reconnects of the Leader's channel.
    pub fn health(&self) -> Health {
        self.health
    }

    /// A new connection: the simulator may have restarted, so motion starts afresh.
    pub fn reconnected(&mut self) {
        self.health.reconnects += 1;
        self.motion = MotionEstimate::default();
    }

    /// Forgets the samples so far, so the next speed is not taken over a gap of unknown
    /// length (the priming sample before the run's clock starts).
    pub fn forget_motion(&mut self) {
        self.motion = MotionEstimate::default();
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
        let result = self.poll(link, clock);
        count(&mut self.health, link, &result);
        result
    }

    fn poll(&mut self, link: &mut Link, clock: &dyn Clock) -> Result<(), TickError> {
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
            heading_deg: self.motion.heading_deg().unwrap_or(self.start_heading_deg),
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
    /// `None` when the watchdog stopped the follower this tick.
    pub tick: Option<TickBasis>,
    /// Why the watchdog stopped the follower, and what was known.
    pub stopped: Option<Stopped>,
}

/// A tick the watchdog stopped.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stopped {
    pub own: Option<(Pose, f64)>,
    pub leader: Option<Pose>,
    pub now: Stamp,
    pub age_ns: Option<u64>,
    pub cause: StopCause,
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
    /// Why this tick has no sample, when it has none.
    unread: Option<StopCause>,
    /// A leader pose older than this many stamp units (ns of the clock that stamps poses)
    /// stops the follower.
    stale_after_ns: u64,
    /// Set while the watchdog holds the follower stopped.
    episode: Option<Episode>,
    health: Health,
    rows_since_flush: u32,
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
            unread: None,
            stale_after_ns: stale_after_ns(cfg),
            episode: None,
            health: Health::default(),
            rows_since_flush: 0,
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

    /// The reliability counters so far.
    pub fn health(&self) -> Health {
        self.health
    }

    /// Whether the watchdog holds the follower stopped, and why.
    pub fn stopped(&self) -> Option<StopCause> {
        self.episode.map(|e| e.cause)
    }

    /// One control tick in real time: sample, then act at once. Without a link (or when
    /// sampling fails) the tick still acts: the watchdog records the stop and, if there
    /// is a link, sends it.
    pub fn tick(&mut self, link: Option<&mut Link>, clock: &dyn Clock) -> Result<(), TickError> {
        let mut link = link;
        let sampled = match link.as_deref_mut() {
            Some(l) => self.sample(l, clock),
            None => {
                self.mark_disconnected();
                Ok(())
            }
        };
        let acted = self.act(link, clock);
        sampled.and(acted)
    }

    /// This tick has no connection to sample over.
    pub fn mark_disconnected(&mut self) {
        self.sampled = None;
        self.unread = Some(StopCause::Disconnected);
    }

    /// A new connection was made for this Supervisor.
    pub fn reconnected(&mut self) {
        self.health.reconnects += 1;
    }

    /// As [`LeaderObserver::forget_motion`].
    pub fn forget_motion(&mut self) {
        self.motion = MotionEstimate::default();
    }

    /// Phase 1: read the follower's GPS and compass and publish its pose, so the next
    /// Supervisor sees it as early as possible.
    pub fn sample(&mut self, link: &mut Link, clock: &dyn Clock) -> Result<(), TickError> {
        self.sampled = None;
        let result = self.read_own_pose(link, clock);
        count(&mut self.health, link, &result);
        self.unread = result.is_err().then_some(StopCause::FollowerUnread);
        result
    }

    fn read_own_pose(&mut self, link: &mut Link, clock: &dyn Clock) -> Result<(), TickError> {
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

    /// Phase 2: read the leader from the board, decide, command the wheels (if there is a
    /// link), record. The command goes out before the row is written.
    pub fn act(&mut self, link: Option<&mut Link>, clock: &dyn Clock) -> Result<(), TickError> {
        let leader = self.board.read(self.leader);
        let decision = self.decide(leader, clock.now());
        let sent = match link {
            Some(l) => l
                .send(&set_power(&self.name, decision.command))
                .map_err(TickError::from),
            None => Ok(()),
        };
        if let Some(m) = &self.metrics {
            m.on_command(&CommandTiming {
                tick_started_ns: self.tick_started_ns.take(),
                sent_ns: clock.now().ns,
                leader_sampled_ns: decision.tick.map(|d| d.leader.sampled_ns),
                outcome: decision.tick.map(|d| (d.diag.distance, d.state)),
            });
        }
        if self.recorder.is_some() {
            let row = self.row_of(&decision);
            if let (Some(row), Some(r)) = (row, self.recorder.as_mut()) {
                r.write(&row)?;
                self.rows_since_flush += 1;
                // The first row of a stop is flushed at once: whatever happens next, the
                // records up to the trouble are on disk.
                let stop_began = self.episode.is_some_and(|e| e.ticks == 1);
                if self.rows_since_flush >= FLUSH_EVERY_ROWS || stop_began {
                    r.flush()?;
                    self.rows_since_flush = 0;
                }
            }
        }
        sent
    }

    /// The pure part of phase 2: the command for this tick and what it was based on.
    ///
    /// The watchdog: without this tick's sample of the follower, or with a leader pose that
    /// is missing or older than `stale_after_ms`, the command is (0, 0) and the decision
    /// says why. The first tick with fresh data again resets the controller, so no integral
    /// wound up before the stop, and no derivative of the jump across it, reaches the wheels.
    pub fn decide(&mut self, leader: Option<Pose>, now: Stamp) -> Decision {
        let sampled = self.sampled.take();
        let unread = self.unread.take();
        let age_ns = leader.map(|l| now.ns.saturating_sub(l.sampled_ns));
        let cause = match (sampled, age_ns) {
            (None, _) => Some(unread.unwrap_or(StopCause::FollowerUnread)),
            (Some(_), None) => Some(StopCause::NoLeaderPose),
            (Some(_), Some(age)) if age > self.stale_after_ns => Some(StopCause::LeaderStale),
            _ => None,
        };
        let (Some((own, t)), Some(leader), None) = (sampled, leader, cause) else {
            let cause = cause.unwrap_or(StopCause::FollowerUnread);
            self.stop_tick(cause, now, age_ns);
            return Decision {
                command: Command::STOP,
                tick: None,
                stopped: Some(Stopped {
                    own: sampled,
                    leader,
                    now,
                    age_ns,
                    cause,
                }),
            };
        };
        if let Some(ep) = self.episode.take() {
            info!(
                rover = %self.name,
                leader = %self.leader_name,
                stopped_ticks = ep.ticks,
                stopped_s = now.sim_s - ep.since_s,
                "watchdog: fresh data again; controller reset, resuming"
            );
            self.controller.reset();
        }
        let leader_age_ms = age_ns.unwrap_or(0) as f64 / 1e6;
        let out = self.controller.step(&Observation::of(
            own.seen(),
            leader.seen(),
            leader_age_ms / 1000.0,
            t,
            self.leader != RoverId(0),
        ));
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
            stopped: None,
        }
    }

    /// The record of a decided tick, controlled or stopped.
    pub fn row_of(&self, decision: &Decision) -> Option<TickRow> {
        match (&decision.tick, &decision.stopped) {
            (Some(d), _) => Some(self.row(d)),
            (None, Some(st)) => {
                Some(self.stopped_row(st.own, st.leader, st.now, st.age_ns, st.cause))
            }
            (None, None) => None,
        }
    }

    /// A record with this Supervisor's constant columns (gains, band, names) filled in and
    /// every measured one empty (NaN, 0 power, no state).
    fn row_base(&self, time: f64) -> TickRow {
        let nan = f64::NAN;
        let g = &self.gains;
        TickRow {
            time,
            delta_time: self.period_s,
            follower_world_cs_x: nan,
            follower_world_cs_z: nan,
            follower_compass_heading: nan,
            leader_world_cs_x: nan,
            leader_world_cs_z: nan,
            leader_follower_cs_x: nan,
            leader_follower_cs_z: nan,
            compass_relative_error_heading: nan,
            linear_distance_error: nan,
            omega: nan,
            v: nan,
            v_without_angle_error: nan,
            v_max: g.v_max,
            left_wheel_velocity: 0,
            right_wheel_velocity: 0,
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
            distance: nan,
            band_state: "",
            follower_speed: nan,
            leader_compass_heading: nan,
            leader_speed: nan,
            leader_pose_age_ms: nan,
            watchdog: "",
        }
    }

    /// The record of one tick.
    fn row(&self, d: &TickBasis) -> TickRow {
        TickRow {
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
            left_wheel_velocity: d.command.left,
            right_wheel_velocity: d.command.right,
            distance: d.diag.distance,
            band_state: d.state.as_str(),
            follower_speed: d.own.speed,
            leader_compass_heading: d.leader.heading_deg,
            leader_speed: d.leader.speed,
            leader_pose_age_ms: d.leader_age_ms,
            ..self.row_base(d.time_s)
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

    /// Counts a stopped tick; the first of an episode is logged with its cause.
    fn stop_tick(&mut self, cause: StopCause, now: Stamp, age_ns: Option<u64>) {
        self.health.stale_ticks += 1;
        if matches!(cause, StopCause::Disconnected | StopCause::FollowerUnread) {
            // The next speed estimate must not span the gap (or a restarted world).
            self.motion = MotionEstimate::default();
        }
        match &mut self.episode {
            Some(ep) => {
                ep.ticks += 1;
                if ep.cause != cause {
                    debug!(rover = %self.name, from = ep.cause.as_str(), to = cause.as_str(), "watchdog: still stopped, for another reason");
                    ep.cause = cause;
                }
            }
            None => {
                self.health.watchdog_stops += 1;
                warn!(
                    rover = %self.name,
                    leader = %self.leader_name,
                    cause = cause.as_str(),
                    leader_pose_age_ms = age_ns.map(|a| a as f64 / 1e6),
                    "watchdog: follower stopped (setLRPower(0,0)) until fresh data returns"
                );
                self.episode = Some(Episode {
                    cause,
                    since_s: now.sim_s,
                    ticks: 1,
                });
            }
        }
    }

    /// The row of a stopped tick: what is known, NaN for what is not, command (0, 0).
    fn stopped_row(
        &self,
        own: Option<(Pose, f64)>,
        leader: Option<Pose>,
        now: Stamp,
        age_ns: Option<u64>,
        cause: StopCause,
    ) -> TickRow {
        let nan = f64::NAN;
        let (own_pose, t) = match own {
            Some((p, t)) => (Some(p), t),
            None => (None, now.sim_s),
        };
        let own_field = |f: fn(&Pose) -> f64| own_pose.as_ref().map_or(nan, f);
        let leader_field = |f: fn(&Pose) -> f64| leader.as_ref().map_or(nan, f);
        TickRow {
            follower_world_cs_x: own_field(|p| p.x),
            follower_world_cs_z: own_field(|p| p.z),
            follower_compass_heading: own_field(|p| p.heading_deg),
            leader_world_cs_x: leader_field(|p| p.x),
            leader_world_cs_z: leader_field(|p| p.z),
            follower_speed: own_field(|p| p.speed),
            leader_compass_heading: leader_field(|p| p.heading_deg),
            leader_speed: leader_field(|p| p.speed),
            leader_pose_age_ms: age_ns.map_or(nan, |a| a as f64 / 1e6),
            watchdog: cause.as_str(),
            ..self.row_base(t)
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
        )
        .with_health(self.health);
        let row = match &self.metrics {
            Some(m) => row.with_timing(&m.snapshot()),
            None => row,
        };
        (row, flushed)
    }
}

/// The watchdog's threshold in the units poses are stamped in: wall-clock ns in real time
/// (so simulated ms are divided by the time scale), simulated ns in lockstep.
fn stale_after_ns(cfg: &Config) -> u64 {
    let stamp_ns_per_sim_s = if cfg.simulator.lockstep {
        1e9
    } else {
        1e9 / cfg.simulator.time_scale
    };
    (cfg.daemon.stale_after_s * stamp_ns_per_sim_s).round() as u64
}

/// Adds what one tick's exchange went through to a channel's counters.
fn count(health: &mut Health, link: &mut Link, result: &Result<(), TickError>) {
    health.bad_replies += link.take_skipped();
    match result {
        Err(TickError::Link(LinkError::Timeout { .. })) => health.timeouts += 1,
        Err(TickError::Shape { .. } | TickError::OutOfRange { .. }) => health.bad_replies += 1,
        _ => {}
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replies_with_absurd_values_are_bad_replies() {
        assert!(values::<2>(&[1.0, 2.0], "GPS()").is_ok());
        assert!(matches!(
            values::<2>(&[1.7e308, 0.0], "GPS()"),
            Err(TickError::OutOfRange { .. })
        ));
        assert!(matches!(
            values::<1>(&[1.0, 2.0], "getCompass()"),
            Err(TickError::Shape { .. })
        ));
    }
    use crate::config;

    /// A Supervisor for Rover (following Leader) and the board slot of its leader.
    fn pair(toml: &str) -> (tempfile::TempDir, Supervisor, SlotWriter, Config) {
        let cfg = config::parse(toml, "t.toml").unwrap();
        let dir = tempfile::tempdir().unwrap();
        let (_board, mut writers) = Board::new(2);
        let own = writers.pop().unwrap();
        let leader = writers.pop().unwrap();
        let rec = Recorder::create(dir.path(), "Rover").unwrap();
        let s = Supervisor::new(&cfg, RoverId(1), own, Some(rec));
        (dir, s, leader, cfg)
    }

    fn decide_row(
        s: &mut Supervisor,
        leader: Option<Pose>,
        now: Stamp,
    ) -> (Command, Option<TickRow>) {
        let d = s.decide(leader, now);
        (d.command, s.row_of(&d))
    }

    fn at(ms: u64) -> Stamp {
        Stamp {
            sim_s: ms as f64 / 1000.0,
            ns: ms * 1_000_000,
        }
    }

    fn leader_at(ms: u64, z: f64) -> Pose {
        Pose {
            x: 1.0,
            z,
            heading_deg: 0.0,
            speed: 2.0,
            sampled_ns: ms * 1_000_000,
            intent_accel: 0.0,
        }
    }

    /// Follower sample and decision at `ms`, with the leader's pose as given.
    fn tick(s: &mut Supervisor, ms: u64, leader: Option<Pose>) -> (Command, TickRow) {
        s.observe(1.0, 0.9, 3.0, at(ms));
        let (c, row) = decide_row(s, leader, at(ms));
        (c, row.unwrap())
    }

    #[test]
    fn a_stale_leader_stops_the_follower_and_is_marked() {
        let (_d, mut s, _w, _) = pair("");
        // 300 ms (3 periods) is the default threshold: exactly that old still drives.
        let (c, row) = tick(&mut s, 1300, Some(leader_at(1000, 16.0)));
        assert_ne!(c, Command::STOP);
        assert_eq!(row.watchdog, "");
        assert_eq!(s.stopped(), None);
        let (c, row) = tick(&mut s, 1301, Some(leader_at(1000, 16.0)));
        assert_eq!(c, Command::STOP);
        assert_eq!(row.watchdog, "leader_stale");
        assert_eq!((row.left_wheel_velocity, row.right_wheel_velocity), (0, 0));
        assert!(row.distance.is_nan() && row.band_state.is_empty());
        assert!((row.leader_pose_age_ms - 301.0).abs() < 1e-9);
        assert_eq!(s.stopped(), Some(StopCause::LeaderStale));
        // A second stale tick is the same episode.
        tick(&mut s, 1400, Some(leader_at(1000, 16.0)));
        let h = s.health();
        assert_eq!((h.watchdog_stops, h.stale_ticks), (1, 2));
        // The band tally only counts the tick that was controlled.
        assert_eq!(s.tally.ticks(), 1);
    }

    #[test]
    fn no_sample_and_no_leader_are_stops_too() {
        let (_d, mut s, _w, _) = pair("");
        s.mark_disconnected();
        let (c, row) = decide_row(&mut s, Some(leader_at(0, 16.0)), at(10));
        assert_eq!((c, row.unwrap().watchdog), (Command::STOP, "disconnected"));
        // Without a sample and without a reason given, the follower was not read.
        let (_, row) = decide_row(&mut s, Some(leader_at(0, 16.0)), at(20));
        let row = row.unwrap();
        assert_eq!(row.watchdog, "follower_unread");
        assert!(row.follower_world_cs_x.is_nan());
        assert_eq!(row.leader_world_cs_z, 16.0);
        let (c, row) = tick(&mut s, 30, None);
        assert_eq!((c, row.watchdog), (Command::STOP, "no_leader_pose"));
        assert!(row.leader_world_cs_x.is_nan() && row.leader_pose_age_ms.is_nan());
        assert_eq!(s.health().watchdog_stops, 1, "one episode, three causes");
    }

    /// The pure reset: after a stop, the first command is what a fresh controller computes
    /// from the same observation, not what one carrying the old integral would.
    #[test]
    fn resuming_starts_from_a_reset_controller() {
        let (_d, mut s, _w, cfg) = pair("");
        // Drive a while with the leader off to the right: the bearing integral grows.
        let right = |ms: u64| Pose {
            x: 8.0,
            ..leader_at(ms, 10.0)
        };
        for k in 0..30u64 {
            let (c, _) = tick(&mut s, 100 * k, Some(right(100 * k)));
            assert_ne!(c, Command::STOP);
        }
        let (c, _) = tick(&mut s, 3500, Some(leader_at(3000, 17.0)));
        assert_eq!(c, Command::STOP);
        // Straight ahead at the optimal distance: nothing saturates.
        let obs_leader = Pose {
            x: 1.7,
            ..leader_at(3600, 14.4)
        };
        let (resumed, row) = tick(&mut s, 3600, Some(obs_leader));
        assert_eq!(row.watchdog, "");
        let obs = Observation {
            follower_x: 1.0,
            follower_z: 0.9,
            follower_heading_deg: 3.0,
            leader_x: 1.7,
            leader_z: 14.4,
            ..Observation::default()
        };
        let mut fresh = Controller::new(&cfg.control.law, cfg.band.optimal(), cfg.control.period_s);
        assert_eq!(resumed, fresh.step(&obs).command);
        // Without the reset the integral of 30 ticks would still be there.
        let (_d2, mut carried, _w2, _) = pair("");
        for k in 0..30u64 {
            tick(&mut carried, 100 * k, Some(right(100 * k)));
        }
        let (without_reset, _) = tick(&mut carried, 3600, Some(obs_leader));
        assert_ne!(
            without_reset, resumed,
            "the test would not see a missing reset"
        );
        assert_eq!(s.stopped(), None);
    }

    #[test]
    fn staleness_counts_simulated_time() {
        // At time scale 10, 300 simulated ms are 30 ms of the wall clock stamping poses.
        let (_d, mut s, _w, _) = pair("[simulator]\ntime_scale = 10\n");
        let (c, _) = tick(&mut s, 130, Some(leader_at(100, 16.0)));
        assert_ne!(c, Command::STOP);
        let (c, _) = tick(&mut s, 131, Some(leader_at(100, 16.0)));
        assert_eq!(c, Command::STOP);
        // In lockstep the stamps are simulated already.
        let (_d, mut s, _w, _) = pair("[simulator]\nlockstep = true\ntime_scale = 10\n");
        let (c, _) = tick(&mut s, 400, Some(leader_at(100, 16.0)));
        assert_ne!(c, Command::STOP);
        let (c, _) = tick(&mut s, 401, Some(leader_at(100, 16.0)));
        assert_eq!(c, Command::STOP);
    }
}
