//! The Leader's seeded random drive: speeds up, slows down, turns left, right or goes straight.
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Geometric};

use crate::config::LeaderConfig;
use crate::real::{Mask, Real};

/// Smallest chance of a trend flip in one step that is not taken as none.
const MIN_FLIP_CHANCE: f64 = 1e-12;

/// Speed and turn rate the drive asks of the Leader at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LeaderMotion {
    pub speed: f64,
    pub turn_rate_dps: f64,
}

/// The drive of one Leader, or of four episodes' Leaders side by side (one seeded generator
/// each). Between events a step is a few lane-wise operations; an event (a trend flip, a
/// speed limit, the end of a segment or of the start-up ramp) is handled lane by lane, in
/// the order the drive defines, so each lane draws from its generator exactly as it would
/// alone.
#[derive(Debug, Clone)]
pub struct LeaderDrive<R: Real = f64> {
    /// One per lane (the lanes' episodes may draw their drives apart, `spread_drive`).
    cfgs: Vec<LeaderConfig>,
    rngs: Vec<ChaCha8Rng>,
    /// The lanes' speed limits and ramp, as lanes.
    min_speed: R,
    max_speed: R,
    ramp_accel: R,
    speed: R,
    turn_rate_dps: R,
    /// Signed acceleration of the current speed trend, units/s^2.
    accel: R,
    /// Seconds left in the current turning/straight segment.
    segment_left_s: R,
    /// Until the Leader first reaches its minimum speed it only ramps up.
    ramping: R::Mask,
    /// Steps left until the next trend flip (a flip happens in each step with probability
    /// `trend_flips_per_min * dt / 60`, so the wait is geometric and drawn once per flip).
    flip_in: R,
    /// The step length the waiting-time laws of flips were made for (`None`: not yet).
    flips_for_dt: Option<f64>,
    /// Each lane's waiting-time law of flips (`None`: never).
    flips: Vec<Option<Geometric>>,
}

impl LeaderDrive {
    pub fn new(cfg: LeaderConfig, rng: ChaCha8Rng) -> Self {
        LeaderDrive::lanes(cfg, vec![rng])
    }

    pub fn motion(&self) -> LeaderMotion {
        LeaderMotion {
            speed: self.speed,
            turn_rate_dps: self.turn_rate_dps,
        }
    }

    /// Advances the drive by `dt` seconds and returns the motion to apply.
    pub fn step(&mut self, dt: f64) -> LeaderMotion {
        let (speed, turn_rate_dps) = self.step_lanes(dt);
        LeaderMotion {
            speed,
            turn_rate_dps,
        }
    }
}

impl<R: Real> LeaderDrive<R> {
    /// Lane i driven by `rngs[i]` (the last one's seed repeated if there are fewer).
    pub fn lanes(cfg: LeaderConfig, rngs: Vec<ChaCha8Rng>) -> Self {
        Self::lanes_of(vec![cfg], rngs)
    }

    /// Lane i on the drive `cfgs[i]`, driven by `rngs[i]` (the last of either repeated if
    /// there are fewer).
    pub fn lanes_of(mut cfgs: Vec<LeaderConfig>, mut rngs: Vec<ChaCha8Rng>) -> Self {
        while rngs.len() < R::LANES {
            let last = rngs[rngs.len() - 1].clone();
            rngs.push(last);
        }
        rngs.truncate(R::LANES);
        while cfgs.len() < R::LANES {
            let last = cfgs[cfgs.len() - 1].clone();
            cfgs.push(last);
        }
        cfgs.truncate(R::LANES);
        let zero = R::splat(0.0);
        let lanes = |f: fn(&LeaderConfig) -> f64| R::from_fn(|i| f(&cfgs[i]));
        Self {
            min_speed: lanes(|c| c.min_speed),
            max_speed: lanes(|c| c.max_speed),
            ramp_accel: lanes(|c| c.ramp_accel),
            cfgs,
            rngs,
            speed: zero,
            turn_rate_dps: zero,
            accel: zero,
            segment_left_s: zero,
            ramping: zero.eq(zero),
            flip_in: zero,
            flips_for_dt: None,
            flips: vec![None; R::LANES],
        }
    }

    fn new_trend(cfg: &LeaderConfig, rng: &mut ChaCha8Rng, up: bool) -> f64 {
        let a = rng.gen_range(cfg.min_accel..=cfg.max_accel);
        if up {
            a
        } else {
            -a
        }
    }

    /// A new segment's length and turn rate.
    fn new_segment(cfg: &LeaderConfig, rng: &mut ChaCha8Rng) -> (f64, f64) {
        let left = rng.gen_range(cfg.segment_min_s..=cfg.segment_max_s);
        let straight = rng.gen_bool(cfg.straight_share);
        let rate = if straight {
            0.0
        } else {
            // Gentle turns are common and hard turns rare, as in the Unity records.
            let u: f64 = rng.gen();
            let rate =
                cfg.min_turn_rate_dps + (cfg.max_turn_rate_dps - cfg.min_turn_rate_dps) * u * u;
            if rng.gen_bool(0.5) {
                rate
            } else {
                -rate
            }
        };
        (left, rate)
    }

    /// Steps until the next flip, at least 1.
    fn flip_wait(law: Option<Geometric>, rng: &mut ChaCha8Rng) -> f64 {
        match law {
            // Failures before the first success, plus the step of the success.
            Some(g) => g.sample(rng) as f64 + 1.0,
            None => f64::INFINITY,
        }
    }

    /// Advances every lane by `dt` seconds; returns the speeds and turn rates to apply.
    #[inline(always)]
    pub fn step_lanes(&mut self, dt: f64) -> (R, R) {
        if self.flips_for_dt != Some(dt) {
            for (law, cfg) in self.flips.iter_mut().zip(&self.cfgs) {
                let p = cfg.trend_flips_per_min / 60.0 * dt;
                let p = if p.is_nan() { 0.0 } else { p.clamp(0.0, 1.0) };
                // Rarer than once in 1e12 steps is never (rand_distr's Geometric does not
                // end for a p whose 1 - p rounds to 1).
                *law = (p >= MIN_FLIP_CHANCE)
                    .then(|| Geometric::new(p).ok())
                    .flatten();
            }
            if self.flips_for_dt.is_some() {
                // A new step length: the waits drawn for the old one no longer hold.
                let mut wait = self.flip_in;
                for (i, rng) in self.rngs.iter_mut().enumerate() {
                    if !self.ramping.lane(i) {
                        wait = set_lane(wait, i, Self::flip_wait(self.flips[i], rng));
                    }
                }
                self.flip_in = wait;
            }
            self.flips_for_dt = Some(dt);
        }
        let c = R::splat;
        let dt_r = c(dt);
        if self.ramping.any() {
            // Ramping lanes speed up until the minimum speed; then their first trend and
            // segment, and their first wait for a flip.
            let ramped = self.speed + self.ramp_accel * dt_r;
            self.speed = R::select(self.ramping, ramped, self.speed);
            let done = self.ramping & self.speed.ge(self.min_speed);
            if done.any() {
                let (mut accel, mut left, mut turn, mut wait) = (
                    self.accel,
                    self.segment_left_s,
                    self.turn_rate_dps,
                    self.flip_in,
                );
                for (i, rng) in self.rngs.iter_mut().enumerate() {
                    if !done.lane(i) {
                        continue;
                    }
                    let cfg = &self.cfgs[i];
                    let a = Self::new_trend(cfg, rng, true);
                    let (l, t) = Self::new_segment(cfg, rng);
                    let w = Self::flip_wait(self.flips[i], rng);
                    accel = set_lane(accel, i, a);
                    left = set_lane(left, i, l);
                    turn = set_lane(turn, i, t);
                    wait = set_lane(wait, i, w);
                }
                (
                    self.accel,
                    self.segment_left_s,
                    self.turn_rate_dps,
                    self.flip_in,
                ) = (accel, left, turn, wait);
            }
            // Lanes that were ramping at the start of this step do nothing more in it.
            let was_ramping = self.ramping;
            self.ramping = was_ramping & !done;
            if was_ramping.all() {
                return (self.speed, self.turn_rate_dps);
            }
            return self.drive(dt_r, !was_ramping);
        }
        self.drive(dt_r, c(0.0).eq(c(0.0)))
    }

    /// One step of the lanes in `driving` past their ramp.
    #[inline(always)]
    fn drive(&mut self, dt: R, driving: R::Mask) -> (R, R) {
        let c = R::splat;
        if driving.all() {
            // Most steps of most lanes have no event: a flip, a speed limit, a segment's end.
            let wait = self.flip_in - c(1.0);
            let left = self.segment_left_s - dt;
            let moved = self.speed + self.accel * dt;
            let event = wait.le(c(0.0))
                | left.le(c(0.0))
                | moved.ge(self.max_speed)
                | moved.le(self.min_speed);
            if !event.any() {
                (self.flip_in, self.segment_left_s, self.speed) = (wait, left, moved);
                return (self.speed, self.turn_rate_dps);
            }
        }
        // A trend flip, first: it sets this step's acceleration.
        let wait = self.flip_in - c(1.0);
        self.flip_in = R::select(driving, wait, self.flip_in);
        let flip = driving & self.flip_in.le(c(0.0));
        if flip.any() {
            let (mut accel, mut wait) = (self.accel, self.flip_in);
            for (i, rng) in self.rngs.iter_mut().enumerate() {
                if flip.lane(i) {
                    let up = accel.lane(i) < 0.0;
                    wait = set_lane(wait, i, Self::flip_wait(self.flips[i], rng));
                    accel = set_lane(accel, i, Self::new_trend(&self.cfgs[i], rng, up));
                }
            }
            (self.accel, self.flip_in) = (accel, wait);
        }
        let moved = self.speed + self.accel * dt;
        let (min, max) = (self.min_speed, self.max_speed);
        let at_max = moved.ge(max);
        let at_min = !at_max & moved.le(min);
        let speed = R::select(at_max, max, R::select(at_min, min, moved));
        self.speed = R::select(driving, speed, self.speed);
        let limited = driving & (at_max | at_min);
        if limited.any() {
            let mut accel = self.accel;
            for (i, rng) in self.rngs.iter_mut().enumerate() {
                if limited.lane(i) {
                    let up = at_min.lane(i);
                    accel = set_lane(accel, i, Self::new_trend(&self.cfgs[i], rng, up));
                }
            }
            self.accel = accel;
        }
        let left = self.segment_left_s - dt;
        self.segment_left_s = R::select(driving, left, self.segment_left_s);
        let ended = driving & self.segment_left_s.le(c(0.0));
        if ended.any() {
            let (mut left, mut turn) = (self.segment_left_s, self.turn_rate_dps);
            for (i, rng) in self.rngs.iter_mut().enumerate() {
                if ended.lane(i) {
                    let (l, t) = Self::new_segment(&self.cfgs[i], rng);
                    left = set_lane(left, i, l);
                    turn = set_lane(turn, i, t);
                }
            }
            (self.segment_left_s, self.turn_rate_dps) = (left, turn);
        }
        (self.speed, self.turn_rate_dps)
    }
}

/// Keeps the drive-spread generator apart from the drive's own (seeded from the same seed).
const SPREAD_SALT: u64 = 0x3c6e_f372_fe94_f82b;

/// The Leader's drive of one episode: the fitted parameters of `cfg` (speeds,
/// accelerations, turn rates, straight share, segment lengths, trend flips; not `gps_hz`
/// or `ramp_accel`, which describe the simulator) each scaled by 1 + U(-f, f), seeded by
/// `seed`. Each range is kept in order (its ends swap if they cross) and the straight
/// share within 0..1. `f` is checked by the caller to be in 0..1; 0 gives `cfg`.
pub fn spread_drive(cfg: &LeaderConfig, f: f64, seed: u64) -> LeaderConfig {
    if f == 0.0 {
        return cfg.clone();
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ SPREAD_SALT);
    let mut scaled = |x: f64| -> f64 {
        let u: f64 = rng.gen();
        x * (1.0 + f * (2.0 * u - 1.0))
    };
    let ordered = |a: f64, b: f64| if a <= b { (a, b) } else { (b, a) };
    let (min_speed, max_speed) = ordered(scaled(cfg.min_speed), scaled(cfg.max_speed));
    let (min_accel, max_accel) = ordered(scaled(cfg.min_accel), scaled(cfg.max_accel));
    let (min_turn_rate_dps, max_turn_rate_dps) =
        ordered(scaled(cfg.min_turn_rate_dps), scaled(cfg.max_turn_rate_dps));
    let straight_share = scaled(cfg.straight_share).clamp(0.0, 1.0);
    let (segment_min_s, segment_max_s) =
        ordered(scaled(cfg.segment_min_s), scaled(cfg.segment_max_s));
    LeaderConfig {
        min_speed,
        max_speed,
        min_accel,
        max_accel,
        min_turn_rate_dps,
        max_turn_rate_dps,
        straight_share,
        segment_min_s,
        segment_max_s,
        trend_flips_per_min: scaled(cfg.trend_flips_per_min),
        ..cfg.clone()
    }
}

/// `v` with lane `i` set to `x`.
fn set_lane<R: Real>(v: R, i: usize, x: f64) -> R {
    R::from_fn(|k| if k == i { x } else { v.lane(k) })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn drive(seed: u64) -> Vec<LeaderMotion> {
        let mut d = LeaderDrive::new(LeaderConfig::default(), ChaCha8Rng::seed_from_u64(seed));
        (0..9000).map(|_| d.step(0.02)).collect()
    }

    #[test]
    fn stays_within_limits_after_ramp() {
        let c = LeaderConfig::default();
        let m = drive(7);
        let after: Vec<_> = m.iter().skip(1000).collect();
        assert!(after
            .iter()
            .all(|m| m.speed >= c.min_speed && m.speed <= c.max_speed));
        assert!(after
            .iter()
            .all(|m| m.turn_rate_dps.abs() <= c.max_turn_rate_dps));
        assert!(after.iter().any(|m| m.turn_rate_dps == 0.0));
        assert!(after.iter().any(|m| m.turn_rate_dps > 0.0));
        assert!(after.iter().any(|m| m.turn_rate_dps < 0.0));
    }

    #[test]
    fn a_tiny_flip_rate_is_no_flips_and_does_not_hang() {
        for rate in [1e-14, 1e-9, 0.0] {
            let cfg = LeaderConfig {
                trend_flips_per_min: rate,
                ..LeaderConfig::default()
            };
            let mut d = LeaderDrive::new(cfg, ChaCha8Rng::seed_from_u64(1));
            for _ in 0..3000 {
                d.step(0.02);
            }
            assert!(
                !d.ramping && d.flip_in.is_infinite(),
                "{rate}: {}",
                d.flip_in
            );
        }
    }

    #[test]
    fn a_spread_drive_stays_within_its_spread_and_in_order() {
        let c = LeaderConfig::default();
        assert_eq!(spread_drive(&c, 0.0, 3), c);
        let mut moved = 0;
        for seed in 0..500 {
            let s = spread_drive(&c, 0.6, seed);
            assert_eq!(s, spread_drive(&c, 0.6, seed));
            assert!(s.min_speed <= s.max_speed && s.min_accel <= s.max_accel);
            assert!(s.min_turn_rate_dps <= s.max_turn_rate_dps);
            assert!(s.segment_min_s <= s.segment_max_s);
            assert!((0.0..=1.0).contains(&s.straight_share));
            // Each end within +-60 % of a fitted end (the ends may have swapped).
            let near =
                |x: f64, a: f64, b: f64| [a, b].iter().any(|e| (x / e - 1.0).abs() <= 0.6 + 1e-12);
            assert!(near(s.min_speed, c.min_speed, c.max_speed));
            assert!(near(s.max_speed, c.min_speed, c.max_speed));
            assert!((s.trend_flips_per_min / c.trend_flips_per_min - 1.0).abs() <= 0.6 + 1e-12);
            assert_eq!((s.gps_hz, s.ramp_accel), (c.gps_hz, c.ramp_accel));
            moved += usize::from(s.max_speed > c.max_speed * 1.3);
        }
        assert!(moved > 10, "{moved}");
        // And the drive runs on it.
        let mut d = LeaderDrive::new(spread_drive(&c, 0.6, 9), ChaCha8Rng::seed_from_u64(9));
        for _ in 0..3000 {
            assert!(d.step(0.02).speed.is_finite());
        }
    }

    #[test]
    fn same_seed_same_drive() {
        assert_eq!(drive(3), drive(3));
        assert_ne!(drive(3), drive(4));
    }
}
