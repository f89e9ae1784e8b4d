//! The simulated world: rovers on a flat plane, stepped by the caller; no I/O, no clocks.
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use tracing::debug;

use super::contact::{self, Footprint};
use super::leader::LeaderDrive;
use super::plants;
use super::rover::{DiffDrive, RoverState, Wheels};
use super::scene::{self, Hazard, IntruderDrive, LeaderSteer, SCAN_RANGE, SCAN_RAYS};
use super::script::ScriptDrive;
use crate::config::{Circle, Config, RoverId, TerrainPatch, WorldSpread};
use crate::plant::RoverParams;
use crate::real::{Mask, Real, MAX_LANES};

/// The brake a command timeout applies: SimGen's strongest `break(x)`.
const TIMEOUT_BRAKE: f64 = 100.0;
/// Fixed physics step of the Unity simulation, s.
pub const PHYSICS_STEP_S: f64 = 0.02;

/// What moves the Leader (of each lane).
#[derive(Debug, Clone)]
enum Drive<R: Real> {
    Random(LeaderDrive<R>),
    Script(Vec<ScriptDrive>),
}

impl<R: Real> Drive<R> {
    #[inline(always)]
    fn step(&mut self, dt: f64) -> (R, R) {
        match self {
            Drive::Random(d) => d.step_lanes(dt),
            Drive::Script(lanes) => {
                let mut speed = [0.0; MAX_LANES];
                let mut turn = [0.0; MAX_LANES];
                for (i, d) in lanes.iter_mut().enumerate() {
                    let m = d.step(dt);
                    (speed[i], turn[i]) = (m.speed, m.turn_rate_dps);
                }
                (R::from_fn(|i| speed[i]), R::from_fn(|i| turn[i]))
            }
        }
    }
}

/// The simulated world. On [`crate::real::Lanes`] it is four worlds with one topology,
/// one clock and one command schedule, each with its own seed, plants and sensor noise:
/// four tuning episodes stepped at once.
#[derive(Debug, Clone)]
pub struct World<R: Real = f64> {
    time_s: f64,
    names: Vec<String>,
    parent: Vec<Option<RoverId>>,
    /// Index 0 is the Leader, driven kinematically by `leader`; the rest are followers,
    /// each on its own plant (`[simulator]` spreads, [`super::plants`]).
    rovers: Vec<DiffDrive<R>>,
    leader: Drive<R>,
    leader_started: bool,
    /// The Leader's GPS only refreshes at `gps_hz`, as in Unity.
    leader_gps: (R, R),
    gps_period_s: f64,
    next_gps_s: f64,
    /// Noisy sensors and the Leader's GPS jitter, when `[simulator]` asks for them; `None`
    /// is exact sensors and the Leader's GPS on its exact schedule.
    sensors: Option<Box<Sensors<R>>>,
    /// Every rover's collider and mass.
    footprint: Footprint,
    /// Who touches whom, and how often they have.
    contacts: ContactBook,
    /// Until this simulated time no two rovers can come near enough to touch, in any lane:
    /// the broad phase waits (see [`World::collide`]).
    quiet_until_s: f64,
    /// Bounds on any rover's acceleration (|dv/dt|, u/s^2) and on the Leader's speed, for
    /// that wait.
    accel_bound: f64,
    leader_speed_bound: f64,
    /// Bodies `0..convoy_len` are the convoy's rovers; the rest are intruders.
    convoy_len: usize,
    /// Rocks, terrain and intruders; `None` in the empty world, which leaves every step as
    /// it was before they existed.
    scene: Option<Box<SceneState>>,
    /// `scan()`: noise on each range, and each lane's seed it is drawn from.
    scan_noise_sd: f64,
    seeds: Vec<u64>,
    /// `[simulator] command_timeout_ms`, simulated seconds: a follower whose last command
    /// is older is stopped. `None`: never (SimGen's behaviour).
    command_timeout_s: Option<f64>,
    /// When each rover was last commanded; `None` once the timeout has stopped it (or
    /// before its first command, when it has no power to cut).
    last_command_s: Vec<Option<f64>>,
    /// The rovers the timeout stopped in the last step: (rover, its last command, the
    /// instant it was stopped), simulated s.
    timed_out: Vec<(RoverId, f64, f64)>,
}

/// What the World keeps of its scene (`src/sim/scene.rs`).
#[derive(Debug, Clone)]
struct SceneState {
    /// Each lane's rocks (a drawn field depends on the lane's seed).
    rocks: Vec<Vec<Circle>>,
    terrain: Vec<TerrainPatch>,
    /// The intruders' drives, bodies `convoy_len..` in order (their scripts ignore what
    /// happens to them, so one drive serves every lane).
    intruders: Vec<IntruderDrive>,
    /// Each lane's Leader steering around rocks and intruders, on its terrain.
    steer: Vec<LeaderSteer>,
    /// (lane, rover, rock) in contact after the last step.
    rock_touching: Vec<(usize, usize, usize)>,
    /// Rock contacts begun, per rover and lane (`rover * lanes + lane`).
    rock_per_rover: Vec<u64>,
    rock_begun: Vec<RockContactEvent>,
    /// Rocks whose edge each rover came within [`scene::MET_WITHIN`] of, per rover and lane.
    met: Vec<std::collections::BTreeSet<usize>>,
}

/// A rover that ran into a rock.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RockContactEvent {
    pub lane: usize,
    pub rover: RoverId,
    /// Index into [`World::obstacles`].
    pub rock: usize,
    pub time_s: f64,
    pub impulse: f64,
}

/// Keeps the scan's noise apart from every other generator.
const SCAN_SALT: u64 = 0x3c6e_f372_fe94_f82b;

/// SplitMix64's finaliser: a seed per (lane seed, rover, step) for the scan's noise, so a
/// sweep reads the same whoever asks and whenever within its step.
fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Contacts between rovers, per lane. A contact is one event from the step two boxes come
/// within [`contact::TOUCH_MARGIN`] to the step they part (Unity's collision enter).
#[derive(Debug, Clone)]
struct ContactBook {
    lanes: usize,
    /// Pairs in contact after the last step: (lane, a, b), a < b.
    touching: Vec<(usize, usize, usize)>,
    /// Contacts begun, per rover and lane: rover i, lane k at `i * lanes + k`.
    per_rover: Vec<u64>,
    /// Contacts begun, per pair (a < b) and lane; only pairs that ever touched.
    per_pair: std::collections::BTreeMap<(usize, usize), Vec<u64>>,
    /// The contacts begun in the last step.
    begun: Vec<ContactEvent>,
    /// Contacts left to log (debug) in this world: the first few, not thousands of a
    /// tuning run.
    log_left: u32,
}

/// How many contacts a world logs.
const CONTACTS_LOGGED: u32 = 5;

/// Two rovers that came into contact.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactEvent {
    pub lane: usize,
    pub a: RoverId,
    pub b: RoverId,
    /// Simulated time at the end of the step in which they met, s.
    pub time_s: f64,
    /// Normal impulse exchanged in that step, kg u/s.
    pub impulse: f64,
}

/// `v` with lane `k` set to `x`.
fn with_lane<R: Real>(v: R, k: usize, x: f64) -> R {
    R::from_fn(|i| if i == k { x } else { v.lane(i) })
}

/// What the sensors read when they are not exact. Noise is drawn once per physics step
/// (followers) or per refresh (the Leader's GPS), so repeated reads within a step agree and
/// what is read does not depend on who reads when.
#[derive(Debug, Clone)]
struct Sensors<R: Real> {
    /// One per lane, seeded from its run's seed; every draw of a lane comes from it, in an
    /// order fixed by the lane's own events, so a lane draws as its episode would alone.
    rngs: Vec<ChaCha8Rng>,
    gps: Option<Normal<f64>>,
    compass: Option<Normal<f64>>,
    jitter_s: f64,
    /// Per lane: the Leader's GPS slot on its `gps_hz` schedule, and when the lane's
    /// refresh of that slot comes (the slot, moved by the jitter).
    slot_s: R,
    due_s: R,
    /// What each rover's GPS reads (index 0: the Leader); used with `gps` noise.
    fixes: Vec<(R, R)>,
    /// What each follower's compass reads; used with `compass` noise.
    headings: Vec<R>,
}

/// Keeps the sensors' generator apart from the Leader drive's and the plants'.
const SENSOR_SALT: u64 = 0x6a09_e667_f3bc_c908;

impl<R: Real> Sensors<R> {
    /// Sensors of `spread` for a world whose rovers stand at `rovers` and whose Leader's
    /// GPS reads `leader_gps`; `None` when they are exact.
    fn new(
        spread: &WorldSpread,
        seeds: &[u64],
        period_s: f64,
        leader_gps: (R, R),
        rovers: &[DiffDrive<R>],
    ) -> Option<Box<Self>> {
        if spread.sensors_are_exact() {
            return None;
        }
        let normal = |sd: f64| (sd > 0.0).then(|| Normal::new(0.0, sd).ok()).flatten();
        let mut s = Sensors {
            rngs: (0..R::LANES)
                .map(|i| ChaCha8Rng::seed_from_u64(seeds[i.min(seeds.len() - 1)] ^ SENSOR_SALT))
                .collect(),
            gps: normal(spread.gps_noise_sd),
            compass: normal(spread.compass_noise_sd_deg),
            jitter_s: spread.leader_gps_jitter_s,
            slot_s: R::splat(period_s),
            due_s: R::splat(period_s),
            fixes: vec![leader_gps; rovers.len()],
            headings: rovers.iter().map(|r| r.state.heading_deg).collect(),
        };
        let all = R::splat(0.0).eq(R::splat(0.0));
        s.refresh_leader(all, leader_gps, 0.0);
        // The first refresh's jitter.
        s.due_s = s.slot_s + s.draw(all, |rng, j| rng.gen_range(-j..=j), s.jitter_s);
        s.sense_followers(rovers);
        Some(Box::new(s))
    }

    /// Lane-wise draws of `f` in the lanes of `mask` (zero elsewhere, and when `arg` is 0).
    fn draw(&mut self, mask: R::Mask, f: impl Fn(&mut ChaCha8Rng, f64) -> f64, arg: f64) -> R {
        if arg == 0.0 {
            return R::splat(0.0);
        }
        let mut v = [0.0; MAX_LANES];
        for (i, rng) in self.rngs.iter_mut().enumerate() {
            if mask.lane(i) {
                v[i] = f(rng, arg);
            }
        }
        R::from_fn(|i| v[i])
    }

    /// Lane-wise Gaussian draws from `n` in the lanes of `mask`.
    fn noise(&mut self, mask: R::Mask, n: Normal<f64>) -> R {
        let mut v = [0.0; MAX_LANES];
        for (i, rng) in self.rngs.iter_mut().enumerate() {
            if mask.lane(i) {
                v[i] = n.sample(rng);
            }
        }
        R::from_fn(|i| v[i])
    }

    /// A new fix of the Leader's GPS, `gps`, in the lanes of `mask`, and those lanes' next
    /// slot `period_s` on.
    fn refresh_leader(&mut self, mask: R::Mask, gps: (R, R), period_s: f64) {
        if let Some(n) = self.gps {
            let (dx, dz) = (self.noise(mask, n), self.noise(mask, n));
            let (x, z) = self.fixes[0];
            self.fixes[0] = (
                R::select(mask, gps.0 + dx, x),
                R::select(mask, gps.1 + dz, z),
            );
        }
        if period_s > 0.0 {
            self.slot_s = R::select(mask, self.slot_s + R::splat(period_s), self.slot_s);
            let jitter = self.draw(mask, |rng, j| rng.gen_range(-j..=j), self.jitter_s);
            self.due_s = R::select(mask, self.slot_s + jitter, self.due_s);
        }
    }

    /// This step's fixes and headings of every follower.
    fn sense_followers(&mut self, rovers: &[DiffDrive<R>]) {
        let all = R::splat(0.0).eq(R::splat(0.0));
        for (i, r) in rovers.iter().enumerate().skip(1) {
            if let Some(n) = self.gps {
                self.fixes[i] = (
                    r.state.x + self.noise(all, n),
                    r.state.z + self.noise(all, n),
                );
            }
            if let Some(n) = self.compass {
                self.headings[i] = (r.state.heading_deg + self.noise(all, n)).wrap_degrees();
            }
        }
    }
}

impl World {
    /// The world of `cfg`, its rovers the `[simulator] rover` preset's.
    pub fn new(cfg: &Config) -> World {
        Self::with_params(cfg, cfg.simulator.rover.params())
    }

    /// The world with `params` as the calibrated plant every follower's is drawn around.
    pub fn with_params(cfg: &Config, params: RoverParams) -> World {
        World::lanes(&[cfg], &[params])
    }
}

impl<R: Real> World<R> {
    /// Lane i from `cfgs[i]` around the plant `params[i]` (the last of either repeated if
    /// there are fewer than lanes). The configs must share a topology, a scenario,
    /// `[simulator]` and `leader.gps_hz`, as configs that differ only in `run.seed` and the
    /// Leader's drive do; each lane's Leader drives on its own `[leader]`, and its drive,
    /// followers' plants and sensor noise are seeded from its config.
    pub fn lanes(cfgs: &[&Config], params: &[RoverParams]) -> World<R> {
        const { assert!(R::LANES <= MAX_LANES) };
        let cfg = cfgs[0];
        let topo = &cfg.topology;
        let spread = &cfg.simulator.world;
        let lane_cfg = |i: usize| cfgs[i.min(cfgs.len() - 1)];
        let base = |i: usize| params[i.min(params.len() - 1)];
        // Every rover's plant in every lane. The Leader is driven kinematically: its plant
        // is never used.
        let all_params: Vec<Vec<RoverParams>> = (0..topo.rovers.len())
            .map(|k| {
                (0..R::LANES)
                    .map(|i| match k {
                        0 => base(i),
                        _ => plants::rover_plant(&base(i), spread, lane_cfg(i).run.seed, k),
                    })
                    .collect()
            })
            .collect();
        let rovers: Vec<DiffDrive<R>> = topo
            .rovers
            .iter()
            .zip(&all_params)
            .map(|(r, lane_params)| {
                let start = RoverState {
                    x: r.start.x,
                    z: r.start.z,
                    heading_deg: r.start.heading_deg,
                    ..RoverState::default()
                };
                DiffDrive::with_lanes(lane_params, RoverState::lanes(&[start]))
            })
            .collect();
        let convoy_len = rovers.len();
        let mut rovers = rovers;
        for spec in &cfg.scene.intruders {
            let start = RoverState {
                x: spec.x,
                z: spec.z,
                heading_deg: spec.heading_deg,
                ..RoverState::default()
            };
            rovers.push(DiffDrive::with_lanes(
                &[base(0)],
                RoverState::lanes(&[start]),
            ));
        }
        let lead = rovers[0].state;
        let rng = |i: usize| ChaCha8Rng::seed_from_u64(lane_cfg(i).run.seed);
        let drive = |i: usize| lane_cfg(i).leader.clone();
        let leader = match &cfg.scenario {
            None => Drive::Random(LeaderDrive::lanes_of(
                (0..R::LANES).map(drive).collect(),
                (0..R::LANES).map(rng).collect(),
            )),
            // Every lane drives the first config's scenario (the lanes share one).
            Some(s) => Drive::Script(
                (0..R::LANES)
                    .map(|i| ScriptDrive::new(s.clone(), drive(i), rng(i)))
                    .collect(),
            ),
        };
        let gps_period_s = 1.0 / cfg.leader.gps_hz;
        let seeds: Vec<u64> = (0..R::LANES).map(|i| lane_cfg(i).run.seed).collect();
        let sensors = Sensors::new(spread, &seeds, gps_period_s, (lead.x, lead.z), &rovers);
        let bodies = rovers.len();
        let scene = (!cfg.scene.is_empty()).then(|| {
            Box::new(SceneState {
                rocks: (0..R::LANES)
                    .map(|i| scene::obstacles(lane_cfg(i)))
                    .collect(),
                terrain: cfg.scene.terrain.clone(),
                intruders: cfg
                    .scene
                    .intruders
                    .iter()
                    .cloned()
                    .map(IntruderDrive::new)
                    .collect(),
                steer: (0..R::LANES)
                    .map(|i| {
                        LeaderSteer::new(
                            &lane_cfg(i).leader,
                            cfg.scene.leader_margin,
                            scene::leader_plan(lane_cfg(i)),
                        )
                    })
                    .collect(),
                rock_touching: Vec::new(),
                rock_per_rover: vec![0; bodies * R::LANES],
                rock_begun: Vec::new(),
                met: vec![Default::default(); bodies * R::LANES],
            })
        });
        World {
            time_s: 0.0,
            names: topo
                .rovers
                .iter()
                .map(|r| r.name.clone())
                .chain(cfg.scene.intruders.iter().map(|i| i.name.clone()))
                .collect(),
            parent: topo
                .rovers
                .iter()
                .map(|r| r.follows)
                .chain(cfg.scene.intruders.iter().map(|_| None))
                .collect(),
            rovers,
            leader,
            leader_started: false,
            leader_gps: (lead.x, lead.z),
            gps_period_s,
            next_gps_s: gps_period_s,
            sensors,
            footprint: Footprint::UNITY,
            contacts: ContactBook {
                lanes: R::LANES,
                touching: Vec::new(),
                per_rover: vec![0; bodies * R::LANES],
                per_pair: Default::default(),
                begun: Vec::new(),
                log_left: CONTACTS_LOGGED,
            },
            quiet_until_s: 0.0,
            accel_bound: all_params
                .iter()
                .flatten()
                .map(|p| p.max_accel.max(p.max_decel))
                .fold(cfg.leader.max_accel.max(cfg.leader.ramp_accel), f64::max)
                .max(match cfg.scene.is_empty() {
                    true => 0.0,
                    // The Leader braking for a rock, and the intruders' scripts.
                    false => cfg
                        .scene
                        .intruders
                        .iter()
                        .map(|i| i.accel)
                        .fold(scene::AVOID_DECEL, f64::max),
                }),
            leader_speed_bound: cfg
                .scene
                .intruders
                .iter()
                .map(|i| i.speed)
                .fold(cfg.leader.max_speed, f64::max),
            convoy_len,
            scene,
            scan_noise_sd: cfg.simulator.scan_noise_sd,
            seeds,
            command_timeout_s: cfg.simulator.command_timeout_s,
            last_command_s: vec![None; topo.rovers.len()],
            timed_out: Vec::new(),
        }
    }

    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    pub fn len(&self) -> usize {
        self.rovers.len()
    }

    pub fn is_empty(&self) -> bool {
        self.rovers.is_empty()
    }

    pub fn id_of(&self, name: &str) -> Option<RoverId> {
        self.names.iter().position(|n| n == name).map(RoverId)
    }

    pub fn name(&self, id: RoverId) -> &str {
        &self.names[id.0]
    }

    /// Starts the Leader's random drive (the `ready` message).
    pub fn start_leader(&mut self) {
        self.leader_started = true;
    }

    pub fn leader_started(&self) -> bool {
        self.leader_started
    }

    /// True state of a rover (for tests and the referee's ground truth).
    pub fn state(&self, id: RoverId) -> RoverState<R> {
        self.rovers[id.0].state
    }

    /// GPS as the simulation reports it: the Leader's lags at its refresh rate.
    pub fn gps(&self, id: RoverId) -> (R, R) {
        if let Some(s) = self.sensors.as_deref().filter(|s| s.gps.is_some()) {
            return s.fixes[id.0];
        }
        if id.0 == 0 {
            self.leader_gps
        } else {
            let s = self.rovers[id.0].state;
            (s.x, s.z)
        }
    }

    /// The compass: a follower's with noise if `[simulator]` asks for it; the Leader's is
    /// always exact (nothing steers by it).
    pub fn compass(&self, id: RoverId) -> R {
        match self.sensors.as_deref().filter(|s| s.compass.is_some()) {
            Some(s) if id.0 > 0 => s.headings[id.0],
            _ => self.rovers[id.0].state.heading_deg,
        }
    }

    /// Distance from a rover to the one it follows; for the Leader, to its first follower.
    pub fn distance(&self, id: RoverId) -> Option<R> {
        let other = match self.parent[id.0] {
            Some(p) => p,
            None => RoverId(self.parent.iter().position(|p| *p == Some(id))?),
        };
        let a = self.rovers[id.0].state;
        let b = self.rovers[other.0].state;
        let (dx, dz) = (a.x - b.x, a.z - b.z);
        Some((dx * dx + dz * dz).sqrt())
    }

    /// Wheel powers for a follower; the Leader drives itself and ignores them.
    pub fn set_power(&mut self, id: RoverId, left: R, right: R) {
        if id.0 == 0 || id.0 >= self.convoy_len {
            return;
        }
        let t = self.time_s;
        self.last_command_s[id.0] = Some(t);
        self.rovers[id.0].command(
            t,
            Wheels {
                left,
                right,
                brake: R::splat(0.0),
            },
        );
    }

    /// `setForwardPower(p)`: both wheels at p.
    pub fn set_forward_power(&mut self, id: RoverId, power: R) {
        self.set_power(id, power, power);
    }

    /// `incrementPower(p)`: both wheels p more than last commanded.
    pub fn increment_power(&mut self, id: RoverId, delta: R) {
        if id.0 == 0 || id.0 >= self.convoy_len {
            return;
        }
        let w = self.rovers[id.0].last_commanded();
        self.set_power(id, w.left + delta, w.right + delta);
    }

    /// `break(x)`: cut power and brake with strength x (0..100); NaN brakes not at all.
    pub fn brake(&mut self, id: RoverId, strength: R) {
        if id.0 == 0 || id.0 >= self.convoy_len {
            return;
        }
        let t = self.time_s;
        self.last_command_s[id.0] = Some(t);
        let zero = R::splat(0.0);
        let finite = strength.is_finite();
        self.rovers[id.0].command(
            t,
            Wheels {
                left: zero,
                right: zero,
                brake: R::select(finite, strength, zero),
            },
        );
    }

    /// Wheel powers and a brake strength at once, lane by lane, for the tuner's lanes (one
    /// episode's follower may brake while another's drives): a lane with `brake` > 0 is
    /// `break(brake)` (its powers are 0 then), one with 0 is `setLRPower(left, right)`.
    pub fn set_wheels(&mut self, id: RoverId, left: R, right: R, brake: R) {
        if id.0 == 0 || id.0 >= self.convoy_len {
            return;
        }
        let t = self.time_s;
        self.last_command_s[id.0] = Some(t);
        let zero = R::splat(0.0);
        let brake = R::select(brake.is_finite(), brake, zero);
        let braking = brake.gt(zero);
        self.rovers[id.0].command(
            t,
            Wheels {
                left: R::select(braking, zero, left),
                right: R::select(braking, zero, right),
                brake,
            },
        );
    }

    /// Advances the world by one physics step of `dt` seconds.
    #[inline(always)]
    pub fn step(&mut self, dt: f64) {
        if self.scene.is_some() {
            return self.step_scene(dt);
        }
        if self.leader_started {
            let (speed, turn) = self.leader.step(dt);
            self.rovers[0].drive_kinematic(speed, turn, dt);
        }
        let t = self.time_s;
        self.time_out_commands(t);
        for r in self.rovers.iter_mut().skip(1) {
            r.step(t, dt);
        }
        self.time_s += dt;
        self.collide();
        self.sense();
    }

    /// [`World::step`] in a world with a scene: the Leader steers round rocks and
    /// intruders, the ground's friction holds rovers back, the intruders drive their
    /// scripts, and rocks take part in the contacts.
    #[inline(never)]
    fn step_scene(&mut self, dt: f64) {
        let t = self.time_s;
        self.time_out_commands(t);
        let Some(sc) = self.scene.as_deref_mut() else {
            return;
        };
        if self.leader_started {
            let (speed, turn) = self.leader.step(dt);
            let mut out = [(0.0, 0.0); MAX_LANES];
            for (k, steer) in sc.steer.iter_mut().enumerate() {
                let lead = self.rovers[0].state.lane(k);
                let mut hazards: Vec<Hazard> = sc.rocks[k]
                    .iter()
                    .map(|c| Hazard {
                        x: c.x,
                        z: c.z,
                        radius: c.radius,
                        velocity: (0.0, 0.0),
                    })
                    .collect();
                for r in &self.rovers[self.convoy_len..] {
                    let s = r.state.lane(k);
                    let (sin, cos) = s.heading_deg.to_radians().sin_cos();
                    // The circle that holds its box is about the box's centre.
                    let behind = Footprint::UNITY.centre_behind;
                    hazards.push(Hazard {
                        x: s.x - sin * behind,
                        z: s.z - cos * behind,
                        radius: scene::BODY_RADIUS,
                        velocity: (s.speed * sin, s.speed * cos),
                    });
                }
                let grip = scene::friction_at(&sc.terrain, lead.x, lead.z);
                out[k] = steer.step(&lead, (speed.lane(k), turn.lane(k)), &hazards, grip, dt);
            }
            let (speed, turn) = (R::from_fn(|k| out[k].0), R::from_fn(|k| out[k].1));
            self.rovers[0].drive_kinematic(speed, turn, dt);
        }
        for r in self.rovers[1..self.convoy_len].iter_mut() {
            if !sc.terrain.is_empty() {
                let s = r.state;
                r.set_grip(R::from_fn(|k| {
                    scene::friction_at(&sc.terrain, s.x.lane(k), s.z.lane(k))
                }));
            }
            r.step(t, dt);
        }
        for (drive, r) in sc
            .intruders
            .iter_mut()
            .zip(&mut self.rovers[self.convoy_len..])
        {
            let (speed, turn) = drive.step(t, dt);
            r.drive_kinematic(R::splat(speed), R::splat(turn), dt);
        }
        self.time_s += dt;
        self.collide();
        self.meet_rocks();
        self.sense();
    }

    /// Notes the rocks each convoy rover comes near (for the figures, not the physics).
    fn meet_rocks(&mut self) {
        let Some(sc) = self.scene.as_deref_mut() else {
            return;
        };
        for (k, rocks) in sc.rocks.iter().enumerate() {
            for i in 0..self.convoy_len {
                let s = self.rovers[i].state;
                let (x, z) = (s.x.lane(k), s.z.lane(k));
                for (j, c) in rocks.iter().enumerate() {
                    let (dx, dz) = (c.x - x, c.z - z);
                    let near = c.radius + scene::MET_WITHIN;
                    if dx * dx + dz * dz <= near * near {
                        sc.met[i * R::LANES + k].insert(j);
                    }
                }
            }
        }
    }

    /// `[simulator] command_timeout_ms`: a follower last commanded longer ago than the
    /// timeout is cut now, once, and braked as hard as SimGen's `break(x)` allows (100), so
    /// its power goes within the timeout plus one step and it comes to rest in its braking
    /// distance (powers 0 alone would let it coast: a rover sheds only `max_decel` then,
    /// about 7 units from 2.5 units/s).
    #[inline(always)]
    fn time_out_commands(&mut self, t: f64) {
        self.timed_out.clear();
        let Some(timeout) = self.command_timeout_s else {
            return;
        };
        for (i, last) in self.last_command_s.iter_mut().enumerate().skip(1) {
            if let Some(at) = *last {
                if t - at > timeout + 1e-9 {
                    let zero = R::splat(0.0);
                    self.rovers[i].command(
                        t,
                        Wheels {
                            left: zero,
                            right: zero,
                            brake: R::splat(TIMEOUT_BRAKE),
                        },
                    );
                    *last = None;
                    self.timed_out.push((RoverId(i), at, t));
                }
            }
        }
    }

    /// The followers the command timeout stopped in the last step: each with the simulated
    /// time of its last command and of the stop.
    pub fn timed_out(&self) -> &[(RoverId, f64, f64)] {
        &self.timed_out
    }

    /// The sensors after a step: the Leader's GPS if its refresh is due, and the noise.
    #[inline(always)]
    fn sense(&mut self) {
        let Some(s) = self.sensors.as_deref_mut() else {
            if self.time_s + 1e-9 >= self.next_gps_s {
                let l = self.rovers[0].state;
                self.leader_gps = (l.x, l.z);
                self.next_gps_s += self.gps_period_s;
            }
            return;
        };
        let due = R::splat(self.time_s + 1e-9).ge(s.due_s);
        if due.any() {
            let l = self.rovers[0].state;
            let (x, z) = self.leader_gps;
            self.leader_gps = (R::select(due, l.x, x), R::select(due, l.z, z));
            s.refresh_leader(due, self.leader_gps, self.gps_period_s);
        }
        s.sense_followers(&self.rovers);
    }
}

impl<R: Real> World<R> {
    /// The rovers' collider and mass.
    pub fn footprint(&self) -> &Footprint {
        &self.footprint
    }

    /// Contacts rover `id` has been in, in lane `lane` (0 on `f64`).
    pub fn contacts(&self, id: RoverId, lane: usize) -> u64 {
        self.contacts.per_rover[id.0 * self.contacts.lanes + lane]
    }

    /// Contacts in lane `lane`, per pair of rovers that ever touched.
    pub fn pair_contacts(&self, lane: usize) -> Vec<(RoverId, RoverId, u64)> {
        self.contacts
            .per_pair
            .iter()
            .filter(|(_, c)| c[lane] > 0)
            .map(|(&(a, b), c)| (RoverId(a), RoverId(b), c[lane]))
            .collect()
    }

    /// Every contact in lane `lane` so far.
    pub fn total_contacts(&self, lane: usize) -> u64 {
        self.pair_contacts(lane).iter().map(|p| p.2).sum()
    }

    /// The contacts that began in the last step.
    pub fn contacts_begun(&self) -> &[ContactEvent] {
        &self.contacts.begun
    }

    /// Contacts rover `id` has been in with rocks, in lane `lane` (also counted in
    /// [`World::contacts`]).
    pub fn rock_contacts(&self, id: RoverId, lane: usize) -> u64 {
        self.scene
            .as_deref()
            .map_or(0, |sc| sc.rock_per_rover[id.0 * R::LANES + lane])
    }

    /// Every rover-rock contact in lane `lane` so far.
    pub fn total_rock_contacts(&self, lane: usize) -> u64 {
        (0..self.rovers.len())
            .map(|i| self.rock_contacts(RoverId(i), lane))
            .sum()
    }

    /// The rover-rock contacts that began in the last step.
    pub fn rock_contacts_begun(&self) -> &[RockContactEvent] {
        self.scene.as_deref().map_or(&[], |sc| &sc.rock_begun)
    }

    /// The rocks of lane `lane` (written, then drawn; [`scene::obstacles`] of its config).
    pub fn obstacles(&self, lane: usize) -> &[Circle] {
        self.scene.as_deref().map_or(&[], |sc| &sc.rocks[lane])
    }

    /// How many rocks rover `id` has come within [`scene::MET_WITHIN`] of, in lane `lane`.
    pub fn rocks_met(&self, id: RoverId, lane: usize) -> usize {
        self.scene
            .as_deref()
            .map_or(0, |sc| sc.met[id.0 * R::LANES + lane].len())
    }

    /// Whether the Leader of lane `lane` steered or braked for something in the last step.
    pub fn leader_avoiding(&self, lane: usize) -> bool {
        self.scene
            .as_deref()
            .is_some_and(|sc| sc.steer[lane].avoiding())
    }

    /// The convoy's rovers are `0..convoy_len()`; intruders follow them.
    pub fn convoy_len(&self) -> usize {
        self.convoy_len
    }

    pub fn is_intruder(&self, id: RoverId) -> bool {
        id.0 >= self.convoy_len
    }

    /// `scan()`: [`SCAN_RAYS`] ranges around rover `id` in lane `lane`
    /// ([`scene::sweep`]), each hit with `[simulator] scan_noise_sd` of noise drawn for
    /// this rover and this step (so every read within a step agrees), clamped to
    /// [0, [`SCAN_RANGE`]].
    pub fn scan(&self, id: RoverId, lane: usize) -> [f64; SCAN_RAYS] {
        let me = self.rovers[id.0].state.lane(lane);
        let others: Vec<RoverState> = self
            .rovers
            .iter()
            .enumerate()
            .filter(|(i, _)| *i != id.0)
            .map(|(_, r)| r.state.lane(lane))
            .collect();
        let mut ranges = scene::sweep(&me, &others, self.obstacles(lane), &self.footprint);
        if self.scan_noise_sd > 0.0 {
            if let Ok(n) = Normal::new(0.0, self.scan_noise_sd) {
                let step = (self.time_s / PHYSICS_STEP_S).round() as u64;
                let seed = mix(self.seeds[lane] ^ SCAN_SALT) ^ mix((id.0 as u64) << 32 ^ step);
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                for r in ranges.iter_mut() {
                    let e = n.sample(&mut rng);
                    if *r < SCAN_RANGE {
                        *r = (*r + e).clamp(0.0, SCAN_RANGE);
                    }
                }
            }
        }
        ranges
    }

    /// Rigid-body contacts after the rovers moved. The broad phase runs on the lanes, one
    /// comparison per pair; a lane in which two rovers come near enough to touch is solved
    /// alone, on its own `f64` values, by [`contact::resolve`]: the same function the world
    /// run alone calls, so lanes stay bit-equal to it.
    ///
    /// When no pair is near, the gap to the nearest one and bounds on speed and acceleration
    /// say how long none can be: the broad phase skips that time (a physics step costs a
    /// few tens of ns, and one comparison per pair per step was a tenth of it). The wait is
    /// a bound, not a guess, so it skips only steps in which every lane's check would have
    /// found nothing: a lane's world alone, with its own wait, does the same contacts.
    #[inline(always)]
    fn collide(&mut self) {
        if self.time_s < self.quiet_until_s {
            return;
        }
        if self.scene.is_some() {
            return self.collide_scene();
        }
        self.contacts.begun.clear();
        let reach_sq = self.footprint.broad_phase_sq();
        let reach = R::splat(reach_sq);
        let n = self.rovers.len();
        let mut near_lanes = 0u64;
        let mut nearest_sq = R::splat(f64::INFINITY);
        for a in 0..n {
            let sa = self.rovers[a].state;
            for b in a + 1..n {
                let sb = self.rovers[b].state;
                let (dx, dz) = (sa.x - sb.x, sa.z - sb.z);
                let d2 = dx * dx + dz * dz;
                nearest_sq = nearest_sq.min(d2);
                let near = d2.lt(reach);
                if near.any() {
                    for k in 0..R::LANES {
                        if near.lane(k) {
                            near_lanes |= 1 << k;
                        }
                    }
                }
            }
        }
        if near_lanes == 0 {
            self.contacts.touching.clear();
            self.quiet_until_s = self.time_s + self.quiet_for(nearest_sq, reach_sq);
            return;
        }
        self.collide_lanes(near_lanes);
    }

    /// How long, s, no two rovers can come within the broad phase's reach, when the nearest
    /// two are `nearest_sq` apart (squared, per lane): each moves at most `v T + a T^2 / 2`
    /// in time T, with v the fastest speed now (or the Leader's limit) and a the largest
    /// acceleration any plant or the Leader's drive has; half of that time, to spare
    /// rounding, and at most a second.
    #[inline(never)]
    fn quiet_for(&self, nearest_sq: R, reach_sq: f64) -> f64 {
        let mut nearest = f64::INFINITY;
        let mut fastest = self.leader_speed_bound;
        for k in 0..R::LANES {
            nearest = nearest.min(nearest_sq.lane(k));
            for r in &self.rovers {
                fastest = fastest.max(r.state.speed.lane(k).abs());
            }
        }
        let gap = nearest.sqrt() - reach_sq.sqrt();
        self.quiet_for_gap(gap, fastest)
    }

    /// How long, s, no gap of `gap` can close with rovers no faster than `fastest` (see
    /// [`World::quiet_for`]).
    fn quiet_for_gap(&self, gap: f64, fastest: f64) -> f64 {
        if !(gap > 0.0 && fastest.is_finite()) {
            return 0.0;
        }
        // Two rovers closing: 2 (v T + a T^2 / 2) < gap.
        let (v, a) = (fastest + 0.5, self.accel_bound * 1.5 + 0.1);
        let t = ((v * v + a * gap).sqrt() - v) / a;
        (0.5 * t).min(1.0)
    }

    /// [`World::collide`] with rocks: the broad phase of each lane, scalar (worlds with a
    /// scene run on `f64`), over rover pairs and rovers against rocks; the quiet wait on
    /// the nearest of either gap.
    #[inline(never)]
    fn collide_scene(&mut self) {
        self.contacts.begun.clear();
        let Some(sc) = self.scene.as_deref_mut() else {
            return;
        };
        sc.rock_begun.clear();
        let pair_reach = self.footprint.broad_phase_sq().sqrt();
        let rock_reach = self.footprint.reach() + contact::TOUCH_MARGIN;
        let n = self.rovers.len();
        let mut near_lanes = 0u64;
        let mut gap = f64::INFINITY;
        let mut fastest = self.leader_speed_bound;
        for k in 0..R::LANES {
            let states: Vec<RoverState> = self.rovers.iter().map(|r| r.state.lane(k)).collect();
            let mut lane_gap = f64::INFINITY;
            for a in 0..n {
                fastest = fastest.max(states[a].speed.abs());
                for b in a + 1..n {
                    let d = (states[a].x - states[b].x).hypot(states[a].z - states[b].z);
                    lane_gap = lane_gap.min(d - pair_reach);
                }
                for c in &sc.rocks[k] {
                    let d = (states[a].x - c.x).hypot(states[a].z - c.z);
                    lane_gap = lane_gap.min(d - rock_reach - c.radius);
                }
            }
            if lane_gap < 0.0 {
                near_lanes |= 1 << k;
            }
            gap = gap.min(lane_gap);
        }
        if near_lanes == 0 {
            self.contacts.touching.clear();
            sc.rock_touching.clear();
            self.quiet_until_s = self.time_s + self.quiet_for_gap(gap, fastest);
            return;
        }
        self.collide_lanes(near_lanes);
    }

    #[cold]
    #[inline(never)]
    fn collide_lanes(&mut self, near_lanes: u64) {
        let fp = self.footprint;
        let mut scene = self.scene.as_deref_mut();
        let book = &mut self.contacts;
        for k in 0..R::LANES {
            let was: Vec<(usize, usize)> = book
                .touching
                .iter()
                .filter(|t| t.0 == k)
                .map(|t| (t.1, t.2))
                .collect();
            book.touching.retain(|t| t.0 != k);
            let rocks_were: Vec<(usize, usize)> = match scene.as_deref_mut() {
                Some(sc) => {
                    let was = sc
                        .rock_touching
                        .iter()
                        .filter(|t| t.0 == k)
                        .map(|t| (t.1, t.2))
                        .collect();
                    sc.rock_touching.retain(|t| t.0 != k);
                    was
                }
                None => Vec::new(),
            };
            if near_lanes & (1 << k) == 0 {
                continue;
            }
            let before: Vec<RoverState> = self.rovers.iter().map(|r| r.state.lane(k)).collect();
            let mut states = before.clone();
            let rocks = scene.as_deref().map_or(&[][..], |sc| &sc.rocks[k][..]);
            let (touches, rock_touches) = contact::resolve_with(&mut states, &fp, rocks);
            for (r, (s, b)) in self.rovers.iter_mut().zip(states.iter().zip(&before)) {
                if s != b {
                    let st = &mut r.state;
                    st.x = with_lane(st.x, k, s.x);
                    st.z = with_lane(st.z, k, s.z);
                    st.speed = with_lane(st.speed, k, s.speed);
                    st.yaw_rate_dps = with_lane(st.yaw_rate_dps, k, s.yaw_rate_dps);
                }
            }
            for t in touches {
                book.touching.push((k, t.a, t.b));
                if was.contains(&(t.a, t.b)) {
                    continue;
                }
                book.per_rover[t.a * book.lanes + k] += 1;
                book.per_rover[t.b * book.lanes + k] += 1;
                book.per_pair
                    .entry((t.a, t.b))
                    .or_insert_with(|| vec![0; book.lanes])[k] += 1;
                let event = ContactEvent {
                    lane: k,
                    a: RoverId(t.a),
                    b: RoverId(t.b),
                    time_s: self.time_s,
                    impulse: t.impulse,
                };
                if book.log_left > 0 {
                    book.log_left -= 1;
                    debug!(
                        a = %self.names[t.a],
                        b = %self.names[t.b],
                        lane = k,
                        time_s = self.time_s,
                        impulse = t.impulse,
                        "contact{}",
                        if book.log_left == 0 { " (further contacts of this world are not logged)" } else { "" }
                    );
                }
                book.begun.push(event);
            }
            let Some(sc) = scene.as_deref_mut() else {
                continue;
            };
            for t in rock_touches {
                sc.rock_touching.push((k, t.rover, t.rock));
                if rocks_were.contains(&(t.rover, t.rock)) {
                    continue;
                }
                book.per_rover[t.rover * book.lanes + k] += 1;
                sc.rock_per_rover[t.rover * book.lanes + k] += 1;
                if book.log_left > 0 {
                    book.log_left -= 1;
                    debug!(
                        rover = %self.names[t.rover],
                        rock = t.rock,
                        lane = k,
                        time_s = self.time_s,
                        impulse = t.impulse,
                        "rock contact"
                    );
                }
                sc.rock_begun.push(RockContactEvent {
                    lane: k,
                    rover: RoverId(t.rover),
                    rock: t.rock,
                    time_s: self.time_s,
                    impulse: t.impulse,
                });
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config;

    #[test]
    fn the_command_timeout_stops_a_silent_rover_within_a_step() {
        let cfg = config::parse("[simulator]\ncommand_timeout_ms = 300\n", "t.toml").unwrap();
        let mut w = World::new(&cfg);
        let rover = RoverId(1);
        w.set_power(rover, 80.0, 80.0);
        let mut stopped_at = None;
        for _ in 0..50 {
            w.step(PHYSICS_STEP_S);
            if let [(id, last, at)] = w.timed_out() {
                assert_eq!((*id, *last), (rover, 0.0));
                stopped_at.get_or_insert(*at);
            }
        }
        let at = stopped_at.expect("the timeout never stopped the rover");
        // Cut at the first step that began past the timeout: 0.3 s plus at most one step.
        assert!(at > 0.3 && at <= 0.3 + PHYSICS_STEP_S + 1e-9, "{at}");
        let wheels = w.rovers[1].last_commanded();
        assert_eq!((wheels.left, wheels.right, wheels.brake), (0.0, 0.0, 100.0));
        // Off (the default): the same rover keeps its power.
        let mut w = World::new(&config::default_config());
        w.set_power(rover, 80.0, 80.0);
        for _ in 0..50 {
            w.step(PHYSICS_STEP_S);
            assert!(w.timed_out().is_empty());
        }
        assert_eq!(w.rovers[1].last_commanded().left, 80.0);
    }

    #[test]
    fn a_timed_out_rover_at_speed_comes_to_rest_in_its_braking_distance() {
        let cfg = config::parse("[simulator]\ncommand_timeout_ms = 300\n", "t.toml").unwrap();
        let mut w = World::new(&cfg);
        let rover = RoverId(1);
        // Up to speed, commanded every 0.1 s, then silent.
        for step in 0..1000 {
            if step % 5 == 0 {
                w.set_power(rover, 100.0, 100.0);
            }
            w.step(PHYSICS_STEP_S);
        }
        let v0 = w.state(rover).speed;
        assert!(v0 > 2.5, "{v0}");
        let start = w.state(rover);
        for _ in 0..500 {
            w.step(PHYSICS_STEP_S);
        }
        let end = w.state(rover);
        assert!(end.speed.abs() < 1e-6, "still moving at {}", end.speed);
        // Braking at `brake_decel` after the timeout and the dead time: far short of the
        // coast (v0^2 / 2 max_decel, about 8 units from 2.9 units/s).
        let p = crate::plant::RoverParams::UNITY;
        let travelled = (end.x - start.x).hypot(end.z - start.z);
        let bound = v0 * (0.3 + PHYSICS_STEP_S + p.dead_time_s) + v0 * v0 / (2.0 * p.brake_decel);
        assert!(travelled <= bound + 0.1, "{travelled} > {bound}");
        assert!(
            travelled < v0 * v0 / (2.0 * p.max_decel) * 0.5,
            "{travelled}"
        );
    }

    #[test]
    fn a_timeout_no_longer_than_the_period_is_refused() {
        let e = config::parse("[simulator]\ncommand_timeout_ms = 100\n", "t.toml").unwrap_err();
        assert!(
            e.to_string().contains(
                "simulator.command_timeout_ms = 100: must be longer than control.period_ms (100)"
            ),
            "{e}"
        );
        let e = config::parse("[simulator]\ncommand_timeout_ms = -1\n", "t.toml").unwrap_err();
        assert!(
            e.to_string().contains("simulator.command_timeout_ms"),
            "{e}"
        );
        assert!(
            config::parse("[simulator]\ncommand_timeout_ms = 0\n", "t.toml")
                .unwrap()
                .simulator
                .command_timeout_s
                .is_none()
        );
    }

    #[test]
    fn leader_waits_for_ready_and_gps_lags() {
        let cfg = config::default_config();
        let mut w = World::new(&cfg);
        for _ in 0..50 {
            w.step(PHYSICS_STEP_S);
        }
        assert_eq!(w.state(RoverId::LEADER).speed, 0.0);
        w.start_leader();
        let mut changes = 0;
        let mut last = w.gps(RoverId::LEADER);
        for _ in 0..500 {
            w.step(PHYSICS_STEP_S);
            let g = w.gps(RoverId::LEADER);
            if g != last {
                changes += 1;
                last = g;
            }
        }
        // 10 s at 4 Hz.
        assert!((39..=41).contains(&changes), "{changes}");
        assert!(w.state(RoverId::LEADER).speed > 1.0);
    }

    #[test]
    fn distance_is_to_the_rover_followed() {
        let cfg = config::default_config();
        let w = World::new(&cfg);
        let d = w.distance(RoverId(1)).unwrap();
        assert!((d - 14.03).abs() < 1e-9);
        assert_eq!(w.distance(RoverId::LEADER), Some(d));
    }

    /// The default config with `[simulator]` keys added.
    fn with_simulator(keys: &str, seed: u64) -> Config {
        config::parse(&format!("[simulator]\n{keys}\n[run]\nseed = {seed}\n"), "t").unwrap()
    }

    #[test]
    fn gps_noise_is_seeded_and_stable_between_steps() {
        let cfg = with_simulator("gps_noise_sd = 0.1", 3);
        let mut w = World::new(&cfg);
        w.start_leader();
        w.step(PHYSICS_STEP_S);
        let a = w.gps(RoverId(1));
        assert_eq!(a, w.gps(RoverId(1)));
        let truth = w.state(RoverId(1));
        let err = (a.0 - truth.x).hypot(a.1 - truth.z);
        assert!(err > 0.0 && err < 1.0, "{err}");
        // The compass stays exact when only the GPS is noisy.
        assert_eq!(w.compass(RoverId(1)), truth.heading_deg);
        let mut errs = Vec::new();
        for _ in 0..2000 {
            w.step(PHYSICS_STEP_S);
            let g = w.gps(RoverId(1));
            errs.push(g.0 - w.state(RoverId(1)).x);
        }
        let sd = (errs.iter().map(|e| e * e).sum::<f64>() / errs.len() as f64).sqrt();
        assert!((sd - 0.1).abs() < 0.01, "{sd}");
        let mut again = World::new(&cfg);
        again.start_leader();
        again.step(PHYSICS_STEP_S);
        assert_eq!(again.gps(RoverId(1)), a);
    }

    #[test]
    fn compass_noise_has_its_size_and_wraps() {
        let cfg = with_simulator("compass_noise_sd_deg = 0.5", 4);
        let mut w = World::new(&cfg);
        // Heading 0: noise must wrap below 0 to just under 360.
        let mut errs = Vec::new();
        for _ in 0..3000 {
            w.step(PHYSICS_STEP_S);
            let c = w.compass(RoverId(1));
            assert!((0.0..360.0).contains(&c), "{c}");
            let truth = w.state(RoverId(1)).heading_deg;
            errs.push((c - truth + 180.0).rem_euclid(360.0) - 180.0);
            let g = w.gps(RoverId(1));
            assert_eq!(g, (w.state(RoverId(1)).x, w.state(RoverId(1)).z));
        }
        let sd = (errs.iter().map(|e| e * e).sum::<f64>() / errs.len() as f64).sqrt();
        assert!((sd - 0.5).abs() < 0.03, "{sd}");
        assert!(errs.iter().any(|e| *e < 0.0) && errs.iter().any(|e| *e > 0.0));
        assert_eq!(
            w.compass(RoverId::LEADER),
            w.state(RoverId::LEADER).heading_deg
        );
    }

    /// Times at which the Leader's GPS changed over `steps` steps.
    fn refreshes(cfg: &Config, steps: usize) -> Vec<f64> {
        let mut w = World::new(cfg);
        w.start_leader();
        let mut last = w.gps(RoverId::LEADER);
        let mut times = Vec::new();
        for _ in 0..steps {
            w.step(PHYSICS_STEP_S);
            let g = w.gps(RoverId::LEADER);
            if g != last {
                times.push(w.time_s());
                last = g;
            }
        }
        times
    }

    #[test]
    fn leader_gps_jitter_moves_refreshes_off_the_schedule_but_not_the_clock() {
        let exact = refreshes(&config::default_config(), 3000);
        let jittered = refreshes(&with_simulator("leader_gps_jitter_s = 0.04", 5), 3000);
        let gaps = |t: &[f64]| -> Vec<i64> {
            t.windows(2)
                .map(|w| ((w[1] - w[0]) / PHYSICS_STEP_S).round() as i64)
                .collect()
        };
        assert!(gaps(&exact)[1..].iter().all(|g| *g == 12 || *g == 13));
        let g = gaps(&jittered);
        // 0.25 s +- twice 0.04 s, in whole steps; and some of each.
        assert!(g.iter().all(|g| (8..=17).contains(g)), "{g:?}");
        assert!(
            g.iter().any(|g| *g <= 10) && g.iter().any(|g| *g >= 15),
            "{g:?}"
        );
        // The slots stay on the 4 Hz schedule: as many refreshes in a minute.
        assert!((exact.len() as i64 - jittered.len() as i64).abs() <= 1);
        for (k, t) in jittered.iter().enumerate().skip(1) {
            let slot = 0.25 * (k + 1) as f64;
            assert!((t - slot).abs() <= 0.04 + PHYSICS_STEP_S + 1e-9, "{k}: {t}");
        }
    }

    #[test]
    fn followers_drive_on_plants_of_their_own() {
        let speeds = |keys: &str, seed: u64| -> Vec<f64> {
            let cfg = config::parse(
                &format!("[simulator]\n{keys}\n[run]\nseed = {seed}\n[convoy]\nfollowers = 3\n"),
                "t",
            )
            .unwrap();
            let mut w = World::new(&cfg);
            for i in 1..4 {
                w.set_forward_power(RoverId(i), 60.0);
            }
            // 4 s: the first follower stops short of the Leader, which stands still, so no
            // contact takes a hand in the speeds.
            for _ in 0..200 {
                w.step(PHYSICS_STEP_S);
            }
            assert_eq!(w.contacts(RoverId(1), 0), 0);
            (1..4).map(|i| w.state(RoverId(i)).speed).collect()
        };
        let calibrated = speeds("", 1);
        assert!(
            calibrated.windows(2).all(|w| w[0] == w[1]),
            "{calibrated:?}"
        );
        let own = speeds("world = \"perturbed\"", 1);
        assert!(own.windows(2).all(|w| w[0] != w[1]), "{own:?}");
        assert_eq!(own, speeds("world = \"perturbed\"", 1));
        assert_ne!(own, speeds("world = \"perturbed\"", 2));
        // An explicit key overrides the preset: no spread of lags and top speed, and the
        // same dead band and dead time, is the calibrated speed again.
        let flat = speeds(
            "world = \"perturbed\"\nlag_spread = 0\ntop_speed_spread = 0\ndeadband_spread = 0\ndead_time_s = [0.14, 0.14]",
            1,
        );
        assert_eq!(flat, calibrated);
    }

    #[test]
    fn same_seed_same_world() {
        let cfg = config::default_config();
        let run = |seed: u64| {
            let mut c = cfg.clone();
            c.run.seed = seed;
            let mut w = World::new(&c);
            w.start_leader();
            w.set_power(RoverId(1), 60.0, 50.0);
            for _ in 0..3000 {
                w.step(PHYSICS_STEP_S);
            }
            (w.state(RoverId::LEADER), w.state(RoverId(1)))
        };
        assert_eq!(run(5), run(5));
        assert_ne!(run(5).0, run(6).0);
    }

    /// A world of the defaults' first two rovers, the Leader standing still, with rover 1
    /// put at `state` and driving at `power` on both wheels.
    fn two(state: RoverState) -> World {
        let cfg = config::default_config();
        let mut w = World::new(&cfg);
        w.rovers[1].state = state;
        w.rovers.truncate(2);
        w.names.truncate(2);
        w.parent.truncate(2);
        w.contacts.per_rover.truncate(2);
        w.set_power(RoverId(1), 100.0, 100.0);
        w
    }

    /// Steps `w` for `seconds`, checking that the boxes never overlap.
    fn run_apart(w: &mut World, seconds: f64) {
        for _ in 0..(seconds / PHYSICS_STEP_S).round() as usize {
            w.step(PHYSICS_STEP_S);
            let o = contact::overlap(&w.state(RoverId(0)), &w.state(RoverId(1)), &w.footprint);
            assert!(o <= 0.0, "overlap {o} at {}", w.time_s());
        }
    }

    /// Steps until the first contact begins: rover 1 just before and just after.
    fn until_contact(w: &mut World) -> (RoverState, RoverState) {
        for _ in 0..500 {
            let before = w.state(RoverId(1));
            run_apart(w, PHYSICS_STEP_S);
            if !w.contacts_begun().is_empty() {
                return (before, w.state(RoverId(1)));
            }
        }
        panic!("no contact: {:?}", w.state(RoverId(1)));
    }

    #[test]
    fn a_rear_end_slows_the_follower_in_line() {
        let lead = World::new(&config::default_config()).state(RoverId::LEADER);
        // 3.5 behind the Leader's GPS point, in line, at 3 u/s: 1 u of gap to close.
        let mut w = two(RoverState {
            z: lead.z - 3.5,
            speed: 3.0,
            ..lead
        });
        w.start_leader();
        let (before, after) = until_contact(&mut w);
        assert!(w.time_s() > 0.2, "{}", w.time_s());
        assert_eq!(w.contacts(RoverId(1), 0), 1);
        assert_eq!(w.contacts(RoverId::LEADER, 0), 1);
        assert_eq!(w.pair_contacts(0), vec![(RoverId(0), RoverId(1), 1)]);
        // The Leader barely moves yet: the two share the closing speed.
        assert!(after.speed < before.speed - 1.0, "{before:?} {after:?}");
        // Pushing on at full power, it stays one contact, in line.
        run_apart(&mut w, 2.0);
        assert_eq!(w.total_contacts(0), 1);
        let (f, l) = (w.state(RoverId(1)), w.state(RoverId::LEADER));
        let turned = (f.heading_deg - lead.heading_deg + 180.0).rem_euclid(360.0) - 180.0;
        assert!(turned.abs() < 1e-9, "{f:?}");
        assert!(l.z - f.z < 2.5 + 0.05, "still against it: {f:?} {l:?}");
    }

    #[test]
    fn a_head_on_off_centre_stops_and_turns_the_follower() {
        let lead = World::new(&config::default_config()).state(RoverId::LEADER);
        // Facing the Leader, half a width to its right, 3.0 nose to nose.
        let start = RoverState {
            x: lead.x + 0.8,
            z: lead.z + 2.1 + 3.0,
            heading_deg: 180.0,
            speed: 3.0,
            ..lead
        };
        let mut w = two(start);
        let (before, after) = until_contact(&mut w);
        assert!(after.speed < before.speed - 1.0, "{before:?} {after:?}");
        // Struck on its right front: it turns right, to a heading above 180.
        assert!(after.yaw_rate_dps > 1.0, "{after:?}");
        run_apart(&mut w, 0.5);
        assert!(
            w.state(RoverId(1)).heading_deg > 180.5,
            "{:?}",
            w.state(RoverId(1))
        );
        assert_eq!(w.total_contacts(0), 1);
    }

    /// The broad phase's wait skips only steps in which it would have found nothing: a
    /// world that checks every step does exactly the same, bit for bit, through contacts.
    #[test]
    fn the_quiet_wait_misses_no_contact() {
        use rand::Rng;
        let cfg = config::default_config();
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let mut waits = World::new(&cfg);
        let lead = waits.state(RoverId::LEADER);
        for i in 1..waits.len() {
            waits.rovers[i].state = RoverState {
                x: lead.x + rng.gen_range(-1.0..1.0),
                z: lead.z - 3.5 * i as f64,
                ..lead
            };
        }
        waits.start_leader();
        let mut checks = waits.clone();
        let mut skipped = 0;
        for step in 0..6000 {
            // In turns: every follower chases the Leader, give or take (a pile-up), then
            // they scatter at random powers (and wait in quiet).
            let chase = (step / 500) % 2 == 0;
            if !chase && step % 100 == 0 {
                for i in 1..waits.len() {
                    let (l, r) = (rng.gen_range(-100.0..100.0), rng.gen_range(-100.0..100.0));
                    waits.set_power(RoverId(i), l, r);
                    checks.set_power(RoverId(i), l, r);
                }
            }
            if chase && step % 5 == 0 {
                let aim = waits.state(RoverId::LEADER);
                for i in 1..waits.len() {
                    let me = waits.state(RoverId(i));
                    let bearing = (aim.x - me.x).atan2(aim.z - me.z).to_degrees();
                    let off = (bearing - me.heading_deg + 540.0).rem_euclid(360.0) - 180.0
                        + rng.gen_range(-30.0..30.0);
                    let turn = (2.0 * off).clamp(-60.0, 60.0);
                    let (l, r) = (70.0 + turn, 70.0 - turn);
                    waits.set_power(RoverId(i), l, r);
                    checks.set_power(RoverId(i), l, r);
                }
            }
            if waits.time_s < waits.quiet_until_s {
                skipped += 1;
            }
            waits.step(PHYSICS_STEP_S);
            checks.quiet_until_s = 0.0;
            checks.step(PHYSICS_STEP_S);
            for i in 0..waits.len() {
                let (a, b) = (waits.state(RoverId(i)), checks.state(RoverId(i)));
                assert_eq!(
                    [a.x, a.z, a.heading_deg, a.speed].map(f64::to_bits),
                    [b.x, b.z, b.heading_deg, b.speed].map(f64::to_bits),
                    "step {step} rover {i}"
                );
            }
        }
        assert_eq!(waits.pair_contacts(0), checks.pair_contacts(0));
        eprintln!("contacts {} skipped {skipped}", waits.total_contacts(0));
        assert!(waits.total_contacts(0) > 3, "{}", waits.total_contacts(0));
        assert!(skipped > 1000, "the wait never skipped: {skipped}");
    }
}
