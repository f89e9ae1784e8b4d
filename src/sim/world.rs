//! The simulated world: rovers on a flat plane, stepped by the caller; no I/O, no clocks.
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use super::leader::LeaderDrive;
use super::plants;
use super::rover::{DiffDrive, RoverState, Wheels};
use super::script::ScriptDrive;
use crate::config::{Config, RoverId, WorldSpread};
use crate::plant::RoverParams;
use crate::real::{Mask, Real, MAX_LANES};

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
        let rovers: Vec<DiffDrive<R>> = topo
            .rovers
            .iter()
            .enumerate()
            .map(|(k, r)| {
                let start = RoverState {
                    x: r.start.x,
                    z: r.start.z,
                    heading_deg: r.start.heading_deg,
                    ..RoverState::default()
                };
                // The Leader is driven kinematically: its plant is never used.
                let lane_params: Vec<RoverParams> = (0..R::LANES)
                    .map(|i| match k {
                        0 => base(i),
                        _ => plants::rover_plant(&base(i), spread, lane_cfg(i).run.seed, k),
                    })
                    .collect();
                DiffDrive::with_lanes(&lane_params, RoverState::lanes(&[start]))
            })
            .collect();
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
        World {
            time_s: 0.0,
            names: topo.rovers.iter().map(|r| r.name.clone()).collect(),
            parent: topo.rovers.iter().map(|r| r.follows).collect(),
            rovers,
            leader,
            leader_started: false,
            leader_gps: (lead.x, lead.z),
            gps_period_s,
            next_gps_s: gps_period_s,
            sensors,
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
        if id.0 == 0 {
            return;
        }
        let t = self.time_s;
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
        if id.0 == 0 {
            return;
        }
        let w = self.rovers[id.0].last_commanded();
        self.set_power(id, w.left + delta, w.right + delta);
    }

    /// `break(x)`: cut power and brake with strength x (0..100); NaN brakes not at all.
    pub fn brake(&mut self, id: RoverId, strength: R) {
        if id.0 == 0 {
            return;
        }
        let t = self.time_s;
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

    /// Advances the world by one physics step of `dt` seconds.
    #[inline(always)]
    pub fn step(&mut self, dt: f64) {
        if self.leader_started {
            let (speed, turn) = self.leader.step(dt);
            self.rovers[0].drive_kinematic(speed, turn, dt);
        }
        let t = self.time_s;
        for r in self.rovers.iter_mut().skip(1) {
            r.step(t, dt);
        }
        self.time_s += dt;
        self.sense();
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config;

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
            for _ in 0..500 {
                w.step(PHYSICS_STEP_S);
            }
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
}
