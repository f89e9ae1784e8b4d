//! The Leader's seeded random drive: speeds up, slows down, turns left, right or goes straight.
use rand::distributions::{Bernoulli, Distribution};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::config::LeaderConfig;

/// Speed and turn rate the drive asks of the Leader at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LeaderMotion {
    pub speed: f64,
    pub turn_rate_dps: f64,
}

#[derive(Debug, Clone)]
pub struct LeaderDrive {
    cfg: LeaderConfig,
    rng: ChaCha8Rng,
    motion: LeaderMotion,
    /// Signed acceleration of the current speed trend, units/s^2.
    accel: f64,
    /// Seconds left in the current turning/straight segment.
    segment_left_s: f64,
    /// Until the Leader first reaches its minimum speed it only ramps up.
    ramping: bool,
    /// The trend-flip draw of one step, for the step length it was made for.
    flip: Option<(f64, Bernoulli)>,
}

impl LeaderDrive {
    pub fn new(cfg: LeaderConfig, rng: ChaCha8Rng) -> Self {
        Self {
            cfg,
            rng,
            motion: LeaderMotion::default(),
            accel: 0.0,
            segment_left_s: 0.0,
            ramping: true,
            flip: None,
        }
    }

    pub fn motion(&self) -> LeaderMotion {
        self.motion
    }

    fn new_trend(&mut self, up: bool) {
        let a = self.rng.gen_range(self.cfg.min_accel..=self.cfg.max_accel);
        self.accel = if up { a } else { -a };
    }

    fn new_segment(&mut self) {
        let c = &self.cfg;
        self.segment_left_s = self.rng.gen_range(c.segment_min_s..=c.segment_max_s);
        let straight = self.rng.gen_bool(c.straight_share);
        self.motion.turn_rate_dps = if straight {
            0.0
        } else {
            // Gentle turns are common and hard turns rare, as in the Unity records.
            let u: f64 = self.rng.gen();
            let rate = c.min_turn_rate_dps + (c.max_turn_rate_dps - c.min_turn_rate_dps) * u * u;
            if self.rng.gen_bool(0.5) {
                rate
            } else {
                -rate
            }
        };
    }

    /// Advances the drive by `dt` seconds and returns the motion to apply.
    pub fn step(&mut self, dt: f64) -> LeaderMotion {
        let c = &self.cfg;
        if self.ramping {
            self.motion.speed += c.ramp_accel * dt;
            if self.motion.speed >= c.min_speed {
                self.ramping = false;
                self.new_trend(true);
                self.new_segment();
            }
            return self.motion;
        }
        // The same draw as `gen_bool`, with its threshold worked out once per step length.
        let flip = match self.flip {
            Some((for_dt, b)) if for_dt == dt => b,
            _ => {
                let p = c.trend_flips_per_min / 60.0 * dt;
                let p = if p.is_nan() { 0.0 } else { p.clamp(0.0, 1.0) };
                let b = Bernoulli::new(p).unwrap_or_else(|_| unreachable!("p is in [0, 1]"));
                self.flip = Some((dt, b));
                b
            }
        };
        let (min_speed, max_speed) = (c.min_speed, c.max_speed);
        if flip.sample(&mut self.rng) {
            let up = self.accel < 0.0;
            self.new_trend(up);
        }
        self.motion.speed += self.accel * dt;
        if self.motion.speed >= max_speed {
            self.motion.speed = max_speed;
            self.new_trend(false);
        } else if self.motion.speed <= min_speed {
            self.motion.speed = min_speed;
            self.new_trend(true);
        }
        self.segment_left_s -= dt;
        if self.segment_left_s <= 0.0 {
            self.new_segment();
        }
        self.motion
    }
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
    fn same_seed_same_drive() {
        assert_eq!(drive(3), drive(3));
        assert_ne!(drive(3), drive(4));
    }
}
