//! One Leader/Follower pair: each tick reads its follower, reads its leader from the board,
//! steps the controller and commands the wheels. Also the Leader's observer, which feeds the board.
//!
//! Here: the [`Supervisor`] and its tick's outline (`tick`: `sample`, then `act`). Each
//! part of the tick has a room of its own: `decision.rs` (the pure `decide`, with the
//! watchdog: a tick without a fresh pose of the leader, or without the follower's own pose,
//! commands `setLRPower(0,0)` instead of the controller's output, and the first tick with
//! fresh data again starts from a reset controller), `guard.rs` (the safety filter),
//! `sweep.rs` (the scan), `contacts.rs`, `join_leave.rs` (the maneuver glue), `hooks.rs`
//! (e-stop, reload, re-link) and `figures.rs` (the figures and the summary row).
mod contacts;
mod decision;
mod estop;
mod exchange;
mod figures;
mod guard;
mod hooks;
mod join_leave;
pub mod lineup;
pub mod maneuver;
mod observer;
mod poller;
pub mod predict;
mod relink;
mod sweep;
mod watchdog;
pub mod watcher;

use std::sync::Arc;

use tracing::info;

use decision::slot_columns;
pub use decision::{Decision, SlotTick, Stopped, TickBasis};
pub use estop::{EstopFlag, Retune};
use estop::{Hold, Latch};
use exchange::{count, request_pose_and_scan, values};
pub use exchange::{set_power, TickError};
pub use figures::{Figures, TTC_BINS_S};
pub use guard::known_obstacles;
use maneuver::{Mode, Order, Orders};
pub use observer::LeaderObserver;
pub use poller::{GpsPoller, Polled};
pub use relink::Liveness;
use relink::Relink;
use sweep::Sweep;
pub use watchdog::StopCause;
use watchdog::{stale_after_ns, Episode};

use crate::band::Score;
use crate::board::{Board, Pose, SlotWriter};
use crate::clock::{Clock, Stamp};
use crate::config::{Config, RoverId, SimMode};
use crate::control::detour::SlotPlan;
use crate::control::trail::Trail;
use crate::control::{Command, Controller, LawConfig, PathHistory, PredictiveGains, Slot};
use crate::link::{Link, LinkError};
use crate::metrics::{CommandTiming, FollowerMetrics};
use crate::motion::MotionEstimate;
use crate::record::{GainColumns, Health, Recorder, RowHeader, ScanColumn, TickRow};
use crate::role::Role;
use crate::safety::scan::ScanMemory;
use crate::safety::{Body, Filter, Obstacle};
use crate::sim::contact::Footprint;
use crate::wire::{Action, Request};

/// Records are flushed at least this often, so a crash or a kill loses little.
const FLUSH_EVERY_ROWS: u32 = 10;

/// One follower's control loop state.
pub struct Supervisor {
    leader: RoverId,
    board: Arc<Board>,
    writer: SlotWriter,
    controller: Controller,
    /// Names, gains and band: the constant columns of every row, and the band it keeps.
    rows: RowHeader,
    /// `None` in the tuner's in-process episodes, which keep only the figures.
    recorder: Option<Recorder>,
    /// The band tally, closest distance and spacing error of the ticks the law drove.
    score: Score,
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
    /// `contacts()` when the simulator is known to be ours (embedded, or lockstep): Unity
    /// has no such action and would leave it unanswered.
    contacts_request: Option<Request>,
    /// The simulator's count at the last reading.
    contacts_seen: Option<u64>,
    /// Contacts begun since the first reading: the run's.
    contacts_total: u64,
    /// Contacts begun since the previous reading, for this tick's row.
    tick_contacts: Option<u64>,
    /// The follower's place in a formation, and the leader's path it is measured on.
    slot: Option<(Slot, PathHistory)>,
    /// The leader's path a follower without a slot steers along among rocks
    /// ([`Supervisor::set_obstacles`]); `None`: it steers at its leader.
    trail: Option<Trail>,
    /// A slotted follower's way past the rocks ([`Supervisor::set_obstacles`]); `None`:
    /// its slot keeps its offset throughout.
    detour: Option<SlotPlan>,
    /// The band's optimal distance: how far ahead of a slot the law is shown its leader.
    optimal: f64,
    /// Closest distance to the leader of the ticks the law drove (for a slotted follower;
    /// the score's is that of the slot error).
    min_leader_distance: f64,
    /// The service's e-stop latch of this convoy, when it runs under `convoy serve`.
    latch: Option<Latch>,
    /// Gains and band a reload publishes, and the generation taken last.
    retune: Option<(Arc<Retune>, u64)>,
    /// The collision-avoidance filter between the law and the wheels (`None`: off).
    safety: Option<Filter>,
    /// The static obstacles the filter keeps clear of.
    obstacles: Vec<Obstacle>,
    /// Bodies off the board the filter keeps clear of too (the World's intruders in an
    /// in-process episode), as of this tick.
    extra_bodies: Vec<Body>,
    /// The rovers the daemon watches but does not drive (`[watch]`), kept clear of too.
    watched: Option<watcher::Watched>,
    /// `scan()` each tick, and what the filter makes of it (`None`: `[safety] scan` off).
    sweep: Option<Sweep>,
    avoid_ticks: u64,
    /// Ticks in avoidance that were in band ([`Figures::avoid_in_band_ticks`]).
    avoid_in_band_ticks: u64,
    ttc_ticks: [u64; 3],
    /// Stamp units (ns) per simulated second when the law is shown its leader carried
    /// forward to now from the pose's stamp (`convoy supervise`: the pose crossed a
    /// network); `None` in one process, where a pose is of this very tick.
    predict_ns_per_s: Option<f64>,
    /// Whom to follow when the leader's host is gone (`[zenoh] relink`), and the law to
    /// start afresh with on a change.
    relink: Option<(Relink, LawConfig)>,
    /// Joining, making room or leaving (`maneuver.rs`); `Follow` otherwise.
    mode: Mode,
    /// The service's orders for a join or a leave, when it runs under `convoy serve`.
    orders: Option<Arc<Orders>>,
    /// Sent once a joiner in the side lane has moved over: the rover that made room
    /// re-links to it.
    on_merged: Option<(Arc<Orders>, Order)>,
    /// A joiner's rover that makes room for it, and when its shown side lane reached the
    /// chain's line (simulated s): the hand-over waits until the joiner is in line.
    making_room: Option<(RoverId, Option<f64>)>,
    /// A leaver's record of the chain's path since the leave (where it was, then its
    /// leader's positions): it stops only once clear of it.
    leave_trail: Vec<(f64, f64)>,
    /// A leaver's old follower, and the side of that rover's line it pulls out to (+1
    /// right, -1 left, 0 not chosen yet).
    leave_behind: Option<RoverId>,
    leave_side: f64,
}

impl Supervisor {
    pub fn new(cfg: &Config, id: RoverId, writer: SlotWriter, recorder: Option<Recorder>) -> Self {
        let spec = cfg.topology.get(id);
        let leader = spec.follows.unwrap_or(RoverId::LEADER);
        Self {
            leader,
            board: Arc::clone(writer.board()),
            writer,
            controller: Controller::new(
                &slot_law(&cfg.control.law, spec.slot.is_some()),
                cfg.band.optimal(),
                cfg.control.period_s,
            ),
            rows: RowHeader {
                rover: spec.name.clone(),
                leader: cfg.topology.get(leader).name.clone(),
                period_s: cfg.control.period_s,
                gains: GainColumns::of(&cfg.control.law),
                band: cfg.band,
            },
            recorder,
            score: Score::default(),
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
            contacts_request: (cfg.simulator.mode == SimMode::Embedded || cfg.simulator.lockstep)
                .then(|| Request::call(spec.name.clone(), Action::Contacts)),
            contacts_seen: None,
            contacts_total: 0,
            tick_contacts: None,
            slot: spec.slot.map(|s| (s, PathHistory::new(s.behind))),
            trail: None,
            detour: None,
            optimal: cfg.band.optimal(),
            min_leader_distance: f64::INFINITY,
            latch: None,
            retune: None,
            safety: cfg.safety.enabled.then(|| {
                Filter::new(
                    cfg.safety,
                    cfg.simulator.rover.params(),
                    Footprint::UNITY,
                    cfg.control.period_s,
                )
            }),
            obstacles: Vec::new(),
            extra_bodies: Vec::new(),
            watched: None,
            sweep: cfg.safety.scan.then(|| {
                let fp = Footprint::UNITY;
                Sweep {
                    request: Request::call(spec.name.clone(), Action::Scan),
                    ranges: None,
                    last: None,
                    memory: ScanMemory::new(
                        cfg.simulator.scan_noise_sd,
                        fp.half_length.hypot(fp.half_width),
                        fp.centre_behind,
                    ),
                    answered: false,
                    refused: false,
                }
            }),
            avoid_ticks: 0,
            avoid_in_band_ticks: 0,
            ttc_ticks: [0; 3],
            predict_ns_per_s: None,
            relink: None,
            mode: Mode::Follow,
            orders: None,
            on_merged: None,
            making_room: None,
            leave_trail: Vec::new(),
            leave_behind: None,
            leave_side: 0.0,
        }
    }

    /// The follower's slot, if it has one.
    pub fn slot(&self) -> Option<Slot> {
        self.slot.as_ref().map(|(s, _)| *s)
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
        &self.rows.leader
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
        &self.rows.rover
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

    /// As [`GpsPoller::forget_motion`].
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
        let scan = self.sweep.as_mut().filter(|s| !s.refused).map(|s| {
            s.ranges = None;
            s.request.clone()
        });
        // Both (or all three) requests go out before any reply is read: one round trip.
        let (gps, compass) = match &scan {
            Some(scan) => request_pose_and_scan(link, &self.gps, &self.compass, scan)?,
            None => link.request_two(&self.gps, &self.compass)?,
        };
        let [x, z] = values::<2>(&gps.values, "GPS()")?;
        let [heading] = values::<1>(&compass.values, "getCompass()")?;
        self.feed(x, z, heading, now);
        if let Some(scan) = scan {
            self.read_scan(link, &scan);
        }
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
            speed: self.controller.published_speed(self.motion.speed),
            sampled_ns: now.ns,
            intent_accel: self.published_intent(),
        };
        self.sampled = Some((pose, now.sim_s));
        pose
    }

    /// Phase 2: read the leader from the board, decide, command the wheels (if there is a
    /// link), record. The command goes out before the row is written.
    pub fn act(&mut self, link: Option<&mut Link>, clock: &dyn Clock) -> Result<(), TickError> {
        self.take_retune();
        self.take_orders();
        let hold = self.latch.as_mut().map_or(Hold::Drive, Latch::check);
        if hold == Hold::Released {
            info!(rover = %self.rows.rover, "e-stop released: law reset, resuming");
            self.controller.reset();
        }
        self.take_relink(clock.now());
        let leader = self.board.read(self.leader);
        let decision = self.decide(leader, clock.now());
        let decision = match hold {
            Hold::Stop => decision.held(),
            Hold::Drive | Hold::Released => decision,
        };
        let mut link = link;
        let sent = match link.as_deref_mut() {
            Some(l) => l
                .send(&set_power(&self.rows.rover, decision.command))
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
            if let Some(t) = decision.tick.as_ref() {
                m.on_avoid(t.avoid.as_str());
            }
            // Whom it follows and its part in a join or a leave, for whoever shows the
            // convoy: as this tick left them (a re-link taken, a maneuver ended).
            let role = match (&self.orders, self.mode) {
                (_, Mode::Done) => Role::Left,
                (Some(o), _) => o.role(),
                (None, _) => Role::Following,
            };
            m.on_link(&self.rows.leader, role);
        }
        // The contact count is asked after the command has gone out, so that neither the
        // command nor the pose the rover behind waits for pays for its round trip.
        self.tick_contacts = None;
        if let Some(l) = link {
            self.read_contacts(l);
        }
        let tick_contacts = self.tick_contacts.take();
        if self.recorder.is_some() {
            let row = self.row_of(&decision).map(|r| TickRow {
                contacts: tick_contacts,
                // A tick the law decided but the latch stopped says so.
                watchdog: match hold {
                    Hold::Stop if r.watchdog.is_empty() => "estop",
                    _ => r.watchdog,
                },
                ..r
            });
            let slot_columns = self.slot.is_some().then(|| slot_columns(&decision));
            let scan_column = self
                .sweep
                .as_ref()
                .map(|s| ScanColumn::of(s.last.as_ref().map(|r| r.as_slice())));
            if let (Some(row), Some(r)) = (row, self.recorder.as_mut()) {
                r.write_full(&row, slot_columns.as_ref(), scan_column.as_ref())?;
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

    /// Stops the follower: `setLRPower(0,0)`.
    pub fn stop(&mut self, link: &mut Link) -> Result<(), LinkError> {
        link.send(&set_power(&self.rows.rover, Command::STOP))
    }
}

/// The law a follower runs: the config's, without the predictive law's time gap for a
/// follower in a slot. The gap moves the spacing kept by up to `headway_max` with speed
/// (docs/control.md, "String stability"); a slot is a place, and the gap would hold the
/// follower that far off it whenever the formation is fast or slow.
fn slot_law(law: &LawConfig, slotted: bool) -> LawConfig {
    match law {
        LawConfig::Predictive(g) if slotted => LawConfig::Predictive(PredictiveGains {
            headway_s: 0.0,
            ..*g
        }),
        other => *other,
    }
}
