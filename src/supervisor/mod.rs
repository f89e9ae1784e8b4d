//! One Leader/Follower pair: each tick reads its follower, reads its leader from the board,
//! steps the controller and commands the wheels. Also the Leader's observer, which feeds the board.
//!
//! The watchdog lives here: a tick without a fresh pose of the leader, or without the
//! follower's own pose, commands `setLRPower(0,0)` instead of the controller's output, and
//! the first tick with fresh data again starts from a reset controller.
mod estop;
mod exchange;
pub mod lineup;
pub mod maneuver;
mod observer;
pub mod predict;
mod relink;
mod watchdog;
pub mod watcher;

use std::sync::Arc;

use tracing::{debug, info, warn};

pub use estop::{EstopFlag, Retune};
use estop::{Hold, Latch};
use exchange::{count, request_pose_and_scan, values};
pub use exchange::{set_power, TickError};
use maneuver::{Mode, Order, Orders, Shaped};
pub use observer::LeaderObserver;
pub use relink::Liveness;
use relink::Relink;
pub use watchdog::StopCause;
use watchdog::{stale_after_ns, stamp_ns_per_sim_s, Episode};

use crate::band::{BandState, Score, Tally};
use crate::board::{Board, Pose, SlotWriter};
use crate::clock::{Clock, Stamp};
use crate::config::{Config, RoverId, SimMode};
use crate::control::detour::{Rock, SlotPlan};
use crate::control::trail::Trail;
use crate::control::{
    leader_in_follower_frame, Command, Controller, Diagnostics, LawConfig, Observation,
    PathHistory, PredictiveGains, Seen, Slot, SlotError, SlotPoint,
};
use crate::link::{Link, LinkError};
use crate::metrics::{CommandTiming, FollowerMetrics};
use crate::motion::MotionEstimate;
use crate::record::{
    Controlled, GainColumns, Health, RecordError, Recorder, RowHeader, ScanColumn, SlotColumns,
    SummaryRow, TickRow,
};
use crate::role::Role;
use crate::safety::scan::ScanMemory;
use crate::safety::{AvoidState, Body, Filter, Obstacle};
use crate::sim::contact::Footprint;
use crate::sim::scene::SCAN_RAYS;
use crate::wire::{Action, Request};

/// Records are flushed at least this often, so a crash or a kill loses little.
const FLUSH_EVERY_ROWS: u32 = 10;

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
    /// Where the follower's slot was and how far it was from it, for a follower in a slot
    /// (whose band state is then that of the slot error).
    pub slot: Option<SlotTick>,
    /// What the safety filter did to the law's command (`command` is what it sent).
    pub avoid: AvoidState,
    /// The filter's least time to collision, s.
    pub ttc_s: Option<f64>,
}

/// A slot at one tick and the follower's error from it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlotTick {
    pub point: SlotPoint,
    pub error: SlotError,
}

/// Time-to-collision bins of the figures: ticks with a time to collision at most this, s.
pub const TTC_BINS_S: [f64; 3] = [0.5, 1.0, 1.5];

/// A follower's figures over the ticks so far.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Figures {
    pub tally: Tally,
    /// Infinite before the first tick.
    pub min_distance: f64,
    pub spacing_rms: f64,
    /// Largest |distance - optimal|, 0 before the first tick.
    pub max_spacing_error: f64,
    /// The follower has a slot: the spacing figures are then those of the slot error
    /// (`min_distance` stays the distance to the leader).
    pub slotted: bool,
    /// Controlled ticks on which the safety filter changed the law's command.
    pub avoid_ticks: u64,
    /// Of those, the ticks in band (the rest of the in-band ticks are outside avoidance).
    pub avoid_in_band_ticks: u64,
    /// Controlled ticks with a time to collision within each of [`TTC_BINS_S`].
    pub ttc_ticks: [u64; 3],
}

/// A pose on the board as the safety filter sees a rover.
fn body_of(p: &Pose) -> Body {
    Body {
        x: p.x,
        z: p.z,
        heading_deg: p.heading_deg,
        speed: p.speed,
    }
}

/// A follower's sweep (`[safety] scan`): what it asks, this tick's reading, and the hits
/// its filter remembers.
struct Sweep {
    request: Request,
    /// This tick's ranges, from the sample phase (or an episode's World), until `decide`.
    ranges: Option<[f64; SCAN_RAYS]>,
    /// The ranges the last decided tick had, for its row.
    last: Option<[f64; SCAN_RAYS]>,
    memory: ScanMemory,
    /// The simulator has answered `scan()` at least once.
    answered: bool,
    /// It failed to answer before it ever had: it has no such action (real SimGen), and
    /// is not asked again.
    refused: bool,
}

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

/// A leaver moving slower than this (units/s) has stopped: the rover behind passes it.
const LEAVER_STOPPED_MPS: f64 = 0.2;
/// Sine of the angle between the leader's heading and the line to it from the rover behind a
/// leaver above which the chain is on a bend (3 degrees): the leaver pulls out to its outside.
const BEND_SIN: f64 = 0.052;
/// A joiner keeps this many ticks of its leader's path while it waits to hand over.
const JOINER_TRAIL: usize = 200;
/// A joiner is in line once this near its leader's path, units.
const IN_LINE: f64 = 1.0;
/// ... and at least this much more than `too_close` ahead of the rover that made room.
const HAND_OVER_MARGIN: f64 = 1.5;
/// The longest a joiner waits, shown in line, to hand over, simulated s.
const HAND_OVER_MAX_S: f64 = 20.0;

/// Distance from (x, z) to the polyline `path` (infinite for an empty one).
fn distance_to_path(path: &[(f64, f64)], x: f64, z: f64) -> f64 {
    let point = |&(px, pz): &(f64, f64)| (px - x).hypot(pz - z);
    let mut best = path.first().map_or(f64::INFINITY, point);
    for w in path.windows(2) {
        let ((ax, az), (bx, bz)) = (w[0], w[1]);
        let (dx, dz) = (bx - ax, bz - az);
        let len2 = dx * dx + dz * dz;
        let u = if len2 > 0.0 {
            (((x - ax) * dx + (z - az) * dz) / len2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        best = best.min((ax + u * dx - x).hypot(az + u * dz - z));
    }
    best
}

/// Every rock of `cfg`'s scene (written and drawn from its seed), as the safety filter
/// takes them: what a follower knows of the ground before it starts. Against an external
/// simulator the drawn field is the one of the daemon's own seed, so give both one seed.
/// None with `[safety] known_rocks = false`.
pub fn known_obstacles(cfg: &Config) -> Vec<Obstacle> {
    if !cfg.safety.known_rocks {
        return Vec::new();
    }
    crate::sim::scene::obstacles(cfg)
        .iter()
        .map(|c| Obstacle {
            x: c.x,
            z: c.z,
            radius: c.radius,
        })
        .collect()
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

    /// From now on, while its leader's liveliness token is gone, the follower follows the
    /// next live rover ahead with its band moved out (`[zenoh] relink`). Not for a follower
    /// in a slot: a formation's places are not a chain's.
    pub fn attach_relink(&mut self, cfg: &Config, liveness: Arc<dyn Liveness>) {
        if self.slot.is_none() {
            let law = slot_law(&cfg.control.law, false);
            self.relink = Some((Relink::new(cfg, self.id(), liveness), law));
        }
    }

    /// A change of the rover followed, if the liveliness tokens call for one: a new law
    /// (from rest, as after a watchdog stop) on the band of the new gap.
    fn take_relink(&mut self, now: Stamp) {
        let Some((relink, law)) = &mut self.relink else {
            return;
        };
        let (board, stale) = (&self.board, self.stale_after_ns);
        let fresh = |id: RoverId| {
            board
                .read(id)
                .is_some_and(|p| p.sampled_ns > 0 && now.ns.saturating_sub(p.sampled_ns) <= stale)
        };
        let Some(switch) = relink.choose(fresh) else {
            return;
        };
        warn!(
            rover = %self.rows.rover,
            from = %self.rows.leader,
            to = %switch.name,
            skipped = switch.skipped,
            too_close = switch.band.too_close,
            too_far = switch.band.too_far,
            "relink: following another rover"
        );
        self.leader = switch.leader;
        self.rows.leader = switch.name;
        self.rows.band = switch.band;
        self.optimal = switch.band.optimal();
        self.controller = Controller::new(law, self.optimal, self.rows.period_s);
        self.forget_trail();
    }

    /// A new leader: the path among rocks it steers by is that leader's from now on, not
    /// the old one's.
    fn forget_trail(&mut self) {
        if let Some(t) = self.trail.as_mut() {
            *t = Trail::new();
        }
    }

    /// From now on the law sees its leader's pose carried forward by the pose's age, at
    /// its speed along its heading ([`predict::to_now`]): a pose from another host is a
    /// network's delay old, or more when a segment was retransmitted.
    pub fn predict_to_now(&mut self, cfg: &Config) {
        self.predict_ns_per_s = Some(stamp_ns_per_sim_s(cfg));
    }

    /// From now on it takes join and leave orders from `orders`.
    pub fn attach_orders(&mut self, orders: Arc<Orders>) {
        self.orders = Some(orders);
    }

    /// Once merged from the side lane, `order` goes to `to` (the rover that made room).
    pub fn on_merged(&mut self, to: Arc<Orders>, order: Order) {
        self.on_merged = Some((to, order));
    }

    /// What it is doing besides following.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// Takes the service's orders, if any (at the start of `act`; an in-process episode
    /// calls it before `decide`).
    pub fn take_orders(&mut self) {
        let Some(orders) = &self.orders else {
            return;
        };
        for order in orders.take() {
            let gap_now = self.gap_to(self.leader);
            match order {
                Order::Relink {
                    leader,
                    name,
                    lateral,
                    merge_when,
                    after_leave,
                } => {
                    info!(rover = %self.rows.rover, from = %self.rows.leader, to = %name, "re-linked: closing the gap");
                    self.leader = leader;
                    self.forget_trail();
                    self.rows.leader = name;
                    self.making_room = merge_when.map(|m| (m.making_room, None));
                    self.leave_trail.clear();
                    let gap = self.gap_to(leader).unwrap_or(self.optimal);
                    self.mode = Mode::Gap {
                        gap_ref: gap.max(self.optimal),
                        target: self.optimal,
                        lateral,
                        merge_when,
                        blocker: after_leave,
                    };
                }
                Order::FallBack { extra } => {
                    info!(rover = %self.rows.rover, extra, "making room behind its leader");
                    let gap = gap_now.unwrap_or(self.optimal);
                    self.mode = Mode::Gap {
                        gap_ref: gap.max(self.optimal),
                        target: self.optimal + extra,
                        lateral: 0.0,
                        merge_when: None,
                        blocker: None,
                    };
                }
                Order::Leave { behind } => {
                    self.leave_behind = behind;
                    self.leave_side = 0.0;
                    info!(rover = %self.rows.rover, "leaving: pulling out to the side, then STOP");
                    self.mode = Mode::Leaving {
                        since_s: self.sampled.map_or(0.0, |(_, t)| t),
                    };
                    self.leave_trail.clear();
                }
            }
        }
    }

    /// Distance from its latest sample to `to`'s pose on the board.
    fn gap_to(&self, to: RoverId) -> Option<f64> {
        let (own, _) = self.sampled?;
        let p = self.board.read(to)?;
        Some((p.x - own.x).hypot(p.z - own.z))
    }

    /// The follower's slot, if it has one.
    pub fn slot(&self) -> Option<Slot> {
        self.slot.as_ref().map(|(s, _)| *s)
    }

    /// From now on every command is STOP while `flag` is set (the service's e-stop).
    pub fn attach_estop(&mut self, flag: EstopFlag) {
        self.latch = Some(Latch::new(flag));
    }

    /// From now on gains and band published on `retune` are taken at the next tick.
    pub fn attach_retune(&mut self, retune: Arc<Retune>) {
        self.retune = Some((retune, 0));
    }

    /// New gains and band, if a reload published them: a new law (from rest, as after a
    /// watchdog stop) and the band its rows are scored and recorded against.
    fn take_retune(&mut self) {
        let Some((retune, seen)) = &mut self.retune else {
            return;
        };
        let Some((generation, law, band)) = retune.newer_than(*seen) else {
            return;
        };
        *seen = generation;
        self.controller = Controller::new(&law, band.optimal(), self.rows.period_s);
        self.rows.gains = GainColumns::of(&law);
        self.rows.band = band;
        self.optimal = band.optimal();
        info!(rover = %self.rows.rover, law = law.name(), too_close = band.too_close, too_far = band.too_far, "reload: new gains and band in effect");
    }

    /// The static obstacles the safety filter keeps this follower clear of. Among rocks, a
    /// follower without a slot steers along the path its leader drove ([`Trail`]) rather
    /// than at its leader, so it passes each rock where its leader did; without any, it
    /// steers as it always has.
    pub fn set_obstacles(&mut self, obstacles: Vec<Obstacle>) {
        if self.slot.is_none() && !obstacles.is_empty() {
            self.trail.get_or_insert_with(Trail::new);
        }
        // A slotted follower plans its slot's offset round the rocks instead.
        self.detour = match &self.slot {
            Some((slot, _)) if !obstacles.is_empty() => Some(SlotPlan::new(
                *slot,
                obstacles
                    .iter()
                    .map(|o| Rock {
                        x: o.x,
                        z: o.z,
                        radius: o.radius,
                    })
                    .collect(),
            )),
            _ => None,
        };
        self.obstacles = obstacles;
    }

    /// Bodies not on the board that the safety filter keeps clear of from this tick on
    /// (an episode's intruders, seen as their observers would see them).
    pub fn set_extra_bodies(&mut self, bodies: &[Body]) {
        self.extra_bodies.clear();
        self.extra_bodies.extend_from_slice(bodies);
    }

    /// The watched rovers ([`watcher::Watched`]) the safety filter keeps clear of too.
    pub fn attach_watched(&mut self, watched: watcher::Watched) {
        self.watched = Some(watched);
    }

    /// This tick's `scan()` ranges, read by whoever drives the Supervisor without a link (an
    /// in-process episode, from its World); ignored with `[safety] scan` off.
    pub fn set_scan(&mut self, ranges: [f64; SCAN_RAYS]) {
        if let Some(sweep) = self.sweep.as_mut() {
            sweep.ranges = Some(ranges);
        }
    }

    /// The safety filter on the law's `command`: every other rover on the board, the
    /// obstacles, and the scan's hits that neither explains. When it sends something else,
    /// the law is told, so that its integrals stay where they were and its model of the
    /// wheels takes what was really sent.
    fn guard(
        &mut self,
        own: &Pose,
        t: f64,
        ranges: Option<[f64; SCAN_RAYS]>,
        command: Command,
    ) -> (Command, AvoidState, Option<f64>) {
        let Some(filter) = self.safety.as_mut() else {
            return (command, AvoidState::None, None);
        };
        let me = self.writer.id();
        let others: Vec<Body> = (0..self.board.len())
            .map(RoverId)
            .filter(|&id| id != me)
            .filter_map(|id| self.board.read(id))
            .map(|p| body_of(&p))
            .chain(self.extra_bodies.iter().copied())
            .chain(self.watched.iter().flat_map(|w| w.bodies(own.sampled_ns)))
            .collect();
        // Taken on every tick the law drove, braking or not, so that the memory is the
        // same whatever the law did.
        let scanned: Option<Vec<Obstacle>> = self.sweep.as_mut().map(|sweep| {
            if let Some(r) = ranges {
                sweep
                    .memory
                    .add(t, &body_of(own), &r, &others, &self.obstacles);
            }
            self.obstacles
                .iter()
                .copied()
                .chain(sweep.memory.obstacles())
                .collect()
        });
        // A law that brakes (`break(x)`) is left to: nothing the filter would send instead
        // slows the rover harder.
        if command.brake.is_some() {
            // Its prediction next tick starts from what the wheels were told.
            filter.sent(command);
            return (command, AvoidState::None, None);
        }
        let obstacles = scanned.as_deref().unwrap_or(&self.obstacles);
        let v = filter.filter(&body_of(own), command, &others, obstacles);
        if v.command != command {
            self.controller.overridden(v.command);
        }
        if v.state.is_active() {
            self.avoid_ticks += 1;
        }
        if let Some(t) = v.ttc_s {
            for (n, bin) in self.ttc_ticks.iter_mut().zip(TTC_BINS_S) {
                *n += u64::from(t <= bin);
            }
        }
        (v.command, v.state, v.ttc_s)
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

    /// Reads the reply to this tick's `scan()`, already asked. A failure costs this tick's
    /// scan (and is counted), never the tick; one before any answer at all means the
    /// simulator has no such action (real SimGen leaves it unanswered): it is said once,
    /// and the follower carries on without the scan, on the board's poses alone.
    fn read_scan(&mut self, link: &mut Link, scan: &Request) {
        let read = link
            .reply(scan)
            .map_err(TickError::from)
            .and_then(|r| values::<SCAN_RAYS>(&r.values, "scan()"));
        let Some(sweep) = self.sweep.as_mut() else {
            return;
        };
        match read {
            Ok(ranges) => {
                sweep.ranges = Some(ranges);
                sweep.answered = true;
            }
            Err(e) if !sweep.answered => {
                sweep.refused = true;
                warn!(rover = %self.rows.rover, error = %e, "the simulator does not answer scan(): carrying on without it (poses and known obstacles only)");
                count(&mut self.health, link, &Err(e));
            }
            Err(e) => {
                debug!(rover = %self.rows.rover, error = %e, "no scan this tick");
                count(&mut self.health, link, &Err(e));
            }
        }
    }

    /// Reads the simulator's contact count, when it is ours. A failure costs this tick's
    /// `contacts` column (and is counted), never the tick: the pose is what control needs.
    fn read_contacts(&mut self, link: &mut Link) {
        self.tick_contacts = None;
        let Some(req) = &self.contacts_request else {
            return;
        };
        let read = link
            .request(req)
            .map_err(TickError::from)
            .and_then(|r| values::<1>(&r.values, "contacts()"));
        match read {
            Ok([n]) if n >= 0.0 => {
                let n = n as u64;
                // The first reading is the baseline (a simulator may have run before this
                // daemon); one restarted under us counts from 0 again.
                let last = self.contacts_seen.filter(|&l| l <= n).unwrap_or(n);
                let new = n - last;
                if new > 0 {
                    info!(rover = %self.rows.rover, contacts = new, so_far = self.contacts_total + new, "contact with another rover");
                }
                self.contacts_total += new;
                if let (true, Some(m)) = (new > 0, &self.metrics) {
                    m.on_contacts(new);
                }
                self.tick_contacts = Some(new);
                self.contacts_seen = Some(n);
            }
            Ok(_) => self.health.bad_replies += 1,
            Err(e) => {
                debug!(rover = %self.rows.rover, error = %e, "no contact count this tick");
                count(&mut self.health, link, &Err(e));
            }
        }
    }

    /// Phase 1 without a socket: observe a sample and publish it to the board.
    pub fn feed(&mut self, x: f64, z: f64, heading_deg: f64, now: Stamp) {
        let pose = self.observe(x, z, heading_deg, now);
        self.writer.publish(pose);
    }

    /// The acceleration it tells the rover behind it means to make. Closing a gap, making
    /// room or merging, the law is shown a moved leader and asks for more than the rover
    /// gives (2 to 3.8 units/s² published against some 0.3 made, while closing after a
    /// leave), and the rover behind, which takes it as feed-forward, came too close: then
    /// only a braking intent is passed on.
    fn published_intent(&self) -> f64 {
        let intent = self.controller.intent_accel();
        match self.mode {
            Mode::Gap { .. } => intent.min(0.0),
            _ => intent,
        }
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

    /// The pure part of phase 2: the command for this tick and what it was based on.
    ///
    /// The watchdog: without this tick's sample of the follower, or with a leader pose that
    /// is missing or older than `stale_after_ms`, the command is (0, 0) and the decision
    /// says why. The first tick with fresh data again resets the controller, so no integral
    /// wound up before the stop, and no derivative of the jump across it, reaches the wheels.
    pub fn decide(&mut self, leader: Option<Pose>, now: Stamp) -> Decision {
        let sampled = self.sampled.take();
        let unread = self.unread.take();
        let ranges = self.sweep.as_mut().and_then(|s| {
            s.last = s.ranges.take();
            s.last
        });
        // The leader's path grows whenever its pose is known, stopped tick or not.
        if let (Some((_, path)), Some(l)) = (self.slot.as_mut(), leader) {
            path.push(l.x, l.z, l.heading_deg);
            if let (Some(plan), Some((own, _))) = (self.detour.as_mut(), &sampled) {
                plan.update(path, own.x, own.z);
            }
        }
        if let (Some(trail), Some(l)) = (self.trail.as_mut(), leader) {
            trail.push(l.x, l.z, l.heading_deg);
        }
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
            if let Some(f) = self.safety.as_mut() {
                f.sent(Command::STOP);
            }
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
                rover = %self.rows.rover,
                leader = %self.rows.leader,
                stopped_ticks = ep.ticks,
                stopped_s = now.sim_s - ep.since_s,
                "watchdog: fresh data again; controller reset, resuming"
            );
            self.controller.reset();
        }
        let leader_age_ms = age_ns.unwrap_or(0) as f64 / 1e6;
        // A slotted follower's law is shown its slot moved `optimal` ahead as the leader
        // (docs/control.md, "Formations"); every other follower's, its leader.
        let slot = self
            .slot
            .as_ref()
            .and_then(|(slot, path)| match &self.detour {
                Some(plan) => plan.locate(path),
                None => slot.locate(path),
            })
            .map(|point| SlotTick {
                point,
                error: point.error_of(own.x, own.z),
            });
        let now_leader = match self.predict_ns_per_s {
            Some(per_s) => predict::to_now(&leader, age_ns.unwrap_or(0) as f64 / per_s),
            None => leader,
        };
        let seen_leader = match &slot {
            Some(st) => st.point.as_leader(now_leader.seen(), self.optimal),
            None => now_leader.seen(),
        };
        let shaped = (self.mode != Mode::Follow).then(|| self.shape(seen_leader, &own, &leader, t));
        let seen_leader = shaped.map_or(seen_leader, |s| s.leader);
        let mut obs = Observation::of(
            own.seen(),
            seen_leader,
            leader_age_ms / 1000.0,
            t,
            self.leader != RoverId::LEADER,
        );
        if slot.is_some() {
            obs.steer = self
                .slot
                .as_ref()
                .and_then(|(slot, path)| match &self.detour {
                    Some(plan) => plan.steer_point(path, own.x, own.z),
                    None => slot.steer_point(path),
                });
        } else if let Some(trail) = &self.trail {
            obs.steer = trail.steer_point(own.x, own.z);
        }
        let mut out = self.controller.step(&obs);
        if shaped.is_some_and(|s| s.stop) {
            // A leaver's last tick: STOP, whatever the law says.
            out.command = Command::STOP;
        }
        let (command, avoid, ttc_s) = self.guard(&own, t, ranges, out.command);
        let (band_distance, band_error) = match &slot {
            Some(st) => {
                // The records keep the leader itself: where it is and how far.
                let view =
                    leader_in_follower_frame(own.x, own.z, own.heading_deg, leader.x, leader.z);
                out.diag.leader_follower_x = view.x;
                out.diag.leader_follower_z = view.z;
                out.diag.distance = view.distance;
                out.diag.linear_error = st.error.signed;
                self.min_leader_distance = self.min_leader_distance.min(view.distance);
                (self.optimal + st.error.signed, st.error.signed)
            }
            None if shaped.is_some() => {
                // The law was shown a moved leader; the records and the band keep the real one.
                let view =
                    leader_in_follower_frame(own.x, own.z, own.heading_deg, leader.x, leader.z);
                out.diag.leader_follower_x = view.x;
                out.diag.leader_follower_z = view.z;
                out.diag.distance = view.distance;
                out.diag.linear_error = view.distance - self.optimal;
                (out.diag.distance, out.diag.linear_error)
            }
            None => (out.diag.distance, out.diag.linear_error),
        };
        let state = match self.score.add(&self.rows.band, band_distance, band_error) {
            (true, _) => BandState::TooClose,
            (_, true) => BandState::TooFar,
            _ => BandState::InBand,
        };
        if avoid.is_active() && state == BandState::InBand {
            self.avoid_in_band_ticks += 1;
        }
        Decision {
            command,
            tick: Some(TickBasis {
                time_s: t,
                own,
                leader,
                leader_age_ms,
                command,
                diag: out.diag,
                state,
                slot,
                avoid,
                ttc_s,
            }),
            stopped: None,
        }
    }

    /// One tick of a join or a leave: what the law is shown, and the mode it leads to.
    fn shape(&mut self, seen: Seen, own: &Pose, leader: &Pose, t: f64) -> Shaped {
        let gap = (leader.x - own.x).hypot(leader.z - own.z);
        let room_made = match self.mode {
            Mode::Gap {
                merge_when: Some(m),
                ..
            } => self
                .board
                .read(m.making_room)
                .is_some_and(|p| (p.x - leader.x).hypot(p.z - leader.z) >= m.room),
            _ => false,
        };
        let was_waiting = matches!(
            self.mode,
            Mode::Gap {
                merge_when: Some(_),
                ..
            }
        );
        // A leaver still ahead in this rover's lane and moving (once stopped, the safety
        // filter passes it wherever it is).
        let blocked_at = match self.mode {
            Mode::Gap {
                blocker: Some(b), ..
            } => self.board.read(b).map_or(f64::INFINITY, |p| {
                let v = leader_in_follower_frame(own.x, own.z, own.heading_deg, p.x, p.z);
                if v.z > 0.0 && v.x.abs() < maneuver::IN_LANE && p.speed.abs() > LEAVER_STOPPED_MPS
                {
                    v.distance
                } else {
                    f64::INFINITY
                }
            }),
            Mode::Leaving { .. } => {
                // At most a minute of the path at 10 Hz: a leaver is out long before.
                if self.leave_trail.len() < 600 {
                    self.leave_trail.push((leader.x, leader.z));
                }
                // Where the chain behind drives: the line from the rover that followed it
                // to its new leader (this leader), then the path this leader drove.
                let line: Vec<(f64, f64)> = self
                    .leave_behind
                    .and_then(|b| self.board.read(b))
                    .map(|p| vec![(p.x, p.z), (leader.x, leader.z)])
                    .unwrap_or_default();
                distance_to_path(&self.leave_trail, own.x, own.z)
                    .min(distance_to_path(&line, own.x, own.z))
            }
            _ => {
                if self.on_merged.is_some() {
                    // A joiner waiting to hand over: the path its leader drove lately
                    // (the stretch it is on, some 6 s behind its leader).
                    if self.leave_trail.len() >= JOINER_TRAIL {
                        self.leave_trail.remove(0);
                    }
                    self.leave_trail.push((leader.x, leader.z));
                }
                f64::INFINITY
            }
        };
        let away = match (
            self.mode,
            self.leave_behind.and_then(|b| self.board.read(b)),
        ) {
            (Mode::Leaving { .. }, Some(b)) => {
                // Across the line from the rover behind to the leader, on the outside of
                // the bend the leader is driving (the side its heading turns away from),
                // else on the side the leaver is already on (right when on the line).
                // Chosen once: changing sides would cross the chain's path. On the inside
                // of a bend, it pulled out toward where its old leader was going.
                let (dx, dz) = (leader.x - b.x, leader.z - b.z);
                let d = dx.hypot(dz).max(1e-6);
                let (nx, nz) = (dz / d, -dx / d);
                if self.leave_side == 0.0 {
                    let h = leader.heading_deg.to_radians();
                    let turn = h.sin() * nx + h.cos() * nz;
                    let side = (own.x - b.x) * nx + (own.z - b.z) * nz;
                    self.leave_side = if turn > BEND_SIN {
                        -1.0
                    } else if turn < -BEND_SIN {
                        1.0
                    } else if side < 0.0 {
                        -1.0
                    } else {
                        1.0
                    };
                }
                (self.leave_side * nx, self.leave_side * nz)
            }
            _ => {
                let h = leader.heading_deg.to_radians();
                (h.cos(), -h.sin())
            }
        };
        let s = maneuver::shape(
            self.mode,
            seen,
            (own.x, own.z),
            away,
            gap,
            blocked_at,
            &self.rows.band,
            self.optimal,
            self.rows.period_s,
            t,
            room_made,
        );
        if was_waiting
            && !matches!(
                s.mode,
                Mode::Gap {
                    merge_when: Some(_),
                    ..
                }
            )
        {
            info!(rover = %self.rows.rover, "room made: moving over into the chain");
        }
        // The rover that made room re-links only once the joiner is in line in front of
        // it: re-linked while the joiner was still moving over, it turned hard toward a
        // leader a side lane off its line, slowed, and the rover behind came too close.
        let shown_in_line = match s.mode {
            Mode::Follow => true,
            Mode::Gap {
                lateral,
                merge_when: None,
                ..
            } => lateral == 0.0,
            _ => false,
        };
        let mut s = s;
        let in_line = shown_in_line && self.on_merged.is_some() && self.joiner_in_line(own, t);
        if shown_in_line && self.on_merged.is_some() && !in_line && s.mode == Mode::Follow {
            // Shown its leader itself already, but still off the line or too near the
            // rover that made room: it keeps following in gap mode (the same leader shown,
            // no closing) so the hand-over is looked at again next tick.
            s.mode = Mode::Gap {
                gap_ref: self.optimal,
                target: self.optimal,
                lateral: 0.0,
                merge_when: None,
                blocker: None,
            };
        }
        if in_line {
            if let Some((to, order)) = self.on_merged.take() {
                info!(rover = %self.rows.rover, "in line: the rover that made room follows it now");
                to.send(order);
            }
        }
        if s.mode != self.mode {
            match s.mode {
                Mode::Follow => {
                    info!(rover = %self.rows.rover, leader = %self.rows.leader, "in band: following normally");
                    if let Some(o) = &self.orders {
                        o.set_busy(false);
                    }
                }
                Mode::Done => {
                    info!(rover = %self.rows.rover, "left the convoy: STOP");
                }
                _ => {}
            }
        }
        self.mode = s.mode;
        s
    }

    /// Whether a joiner whose shown side lane is down to 0 is really in line in front of the
    /// rover that made room, so that this rover can re-link to it without turning hard
    /// (re-linked with the joiner still 4 units off its line, it turned and slowed, and the
    /// rover behind it came too close) nor start too near it. The joiner trails its shown
    /// lane by seconds; after `HAND_OVER_MAX_S` it is handed over whatever.
    fn joiner_in_line(&mut self, own: &Pose, t: f64) -> bool {
        let Some((behind, since)) = self.making_room else {
            return true;
        };
        let since = since.unwrap_or(t);
        self.making_room = Some((behind, Some(since)));
        if t - since >= HAND_OVER_MAX_S {
            return true;
        }
        let off_path = distance_to_path(&self.leave_trail, own.x, own.z);
        // (`gap_to` has no sample here: `decide` took it.)
        let apart = self
            .board
            .read(behind)
            .map_or(0.0, |p| (p.x - own.x).hypot(p.z - own.z));
        off_path <= IN_LINE && apart >= self.rows.band.too_close + HAND_OVER_MARGIN
    }

    /// Whether it has left the convoy (its unit ends); the service hears of it.
    pub fn left(&self) -> bool {
        let left = self.mode == Mode::Done;
        if let (true, Some(o)) = (left, &self.orders) {
            o.set_gone();
        }
        left
    }

    /// The record of a decided tick, controlled or stopped.
    pub fn row_of(&self, decision: &Decision) -> Option<TickRow> {
        let h = &self.rows;
        match (&decision.tick, &decision.stopped) {
            (Some(d), _) => Some(h.controlled(&Controlled {
                time_s: d.time_s,
                own: &d.own,
                leader: &d.leader,
                leader_age_ms: d.leader_age_ms,
                command: d.command,
                diag: &d.diag,
                state: d.state,
                avoid: d.avoid,
                ttc_s: d.ttc_s,
            })),
            (None, Some(st)) => Some(h.stopped(
                st.own,
                st.leader.as_ref(),
                st.now.sim_s,
                st.age_ns,
                st.cause.as_str(),
            )),
            (None, None) => None,
        }
    }

    /// The figures so far, without flushing anything.
    pub fn figures(&self) -> Figures {
        Figures {
            tally: self.score.tally(0),
            min_distance: self.min_distance(),
            spacing_rms: self.score.spacing_rms(0),
            max_spacing_error: self.score.max_spacing_error,
            slotted: self.slot.is_some(),
            avoid_ticks: self.avoid_ticks,
            avoid_in_band_ticks: self.avoid_in_band_ticks,
            ttc_ticks: self.ttc_ticks,
        }
    }

    /// Closest distance to the leader over the ticks the law drove; infinite before one.
    fn min_distance(&self) -> f64 {
        if self.slot.is_some() {
            self.min_leader_distance
        } else {
            self.score.min_distance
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
                    debug!(rover = %self.rows.rover, from = ep.cause.as_str(), to = cause.as_str(), "watchdog: still stopped, for another reason");
                    ep.cause = cause;
                }
            }
            None => {
                self.health.watchdog_stops += 1;
                warn!(
                    rover = %self.rows.rover,
                    leader = %self.rows.leader,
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

    /// Stops the follower: `setLRPower(0,0)`.
    pub fn stop(&mut self, link: &mut Link) -> Result<(), LinkError> {
        link.send(&set_power(&self.rows.rover, Command::STOP))
    }

    /// Flushes the records and returns the run's figures.
    pub fn finish(mut self) -> (SummaryRow, Result<(), RecordError>) {
        let flushed = self.recorder.as_mut().map_or(Ok(()), Recorder::flush);
        let min = if self.min_distance().is_finite() {
            self.min_distance()
        } else {
            0.0
        };
        let row = SummaryRow::new(
            &self.rows.rover,
            &self.rows.leader,
            &self.score.tally(0),
            min,
            self.score.spacing_rms(0),
            self.rows.gains,
        )
        .with_health(self.health);
        let row = SummaryRow {
            contacts: self.contacts_total,
            ..row
        };
        let row = match &self.metrics {
            Some(m) => row.with_timing(&m.snapshot()),
            None => row,
        };
        (row, flushed)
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

/// A slotted follower's slot columns: where the slot was and the error from it, NaN on a
/// tick the watchdog stopped.
fn slot_columns(decision: &Decision) -> SlotColumns {
    match decision.tick.and_then(|t| t.slot) {
        Some(st) => SlotColumns {
            slot_x: st.point.x,
            slot_z: st.point.z,
            slot_heading: st.point.heading_deg,
            slot_error: st.error.signed,
            slot_along: st.error.along,
            slot_lateral: st.error.lateral,
        },
        None => SlotColumns::NONE,
    }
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
        assert_eq!(s.figures().tally.ticks(), 1);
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
            // The board's speed: a tracker started afresh starts from it.
            leader_speed: 2.0,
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
