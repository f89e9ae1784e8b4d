//! Scripted Leaders: a list of segments (speed target, turn rate, duration), optionally
//! repeated, with a small seeded jitter so gains are not tuned to exact values.
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::leader::LeaderMotion;
use crate::config::{LeaderConfig, Scenario};

#[derive(Debug, Clone)]
pub struct ScriptDrive {
    scenario: Scenario,
    limits: LeaderConfig,
    rng: ChaCha8Rng,
    /// Index of the current segment; `None` once a non-repeating script has ended.
    index: Option<usize>,
    left_s: f64,
    target_speed: f64,
    turn_rate_dps: f64,
    speed: f64,
}

impl ScriptDrive {
    pub fn new(scenario: Scenario, limits: LeaderConfig, rng: ChaCha8Rng) -> Self {
        let mut d = Self {
            scenario,
            limits,
            rng,
            index: None,
            left_s: 0.0,
            target_speed: 0.0,
            turn_rate_dps: 0.0,
            speed: 0.0,
        };
        d.enter(0);
        d
    }

    fn jittered(&mut self, x: f64) -> f64 {
        let j = self.scenario.jitter;
        if j > 0.0 {
            x * (1.0 + self.rng.gen_range(-j..=j))
        } else {
            x
        }
    }

    fn enter(&mut self, i: usize) {
        let Some(seg) = self.scenario.segments.get(i).copied() else {
            self.index = None;
            return;
        };
        self.index = Some(i);
        self.left_s = self.jittered(seg.duration_s);
        let speed = self.jittered(seg.speed);
        self.target_speed = speed.clamp(0.0, self.limits.max_speed);
        let max_turn = self.limits.max_turn_rate_dps;
        self.turn_rate_dps = self.jittered(seg.turn_rate_dps).clamp(-max_turn, max_turn);
    }

    /// Advances by `dt` seconds: the speed moves toward the segment's target as fast as the
    /// Leader can accelerate; the turn rate is the segment's.
    pub fn step(&mut self, dt: f64) -> LeaderMotion {
        if self.index.is_some() {
            self.left_s -= dt;
            if self.left_s <= 0.0 {
                let next = self.index.map_or(0, |i| i + 1);
                if next < self.scenario.segments.len() {
                    self.enter(next);
                } else if self.scenario.repeat {
                    self.enter(0);
                } else {
                    // The script is over: hold the last segment.
                    self.index = None;
                }
            }
        }
        let dv = self.limits.max_accel * dt;
        self.speed += (self.target_speed - self.speed).clamp(-dv, dv);
        LeaderMotion {
            speed: self.speed,
            turn_rate_dps: self.turn_rate_dps,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Segment;
    use rand::SeedableRng;

    fn scenario(jitter: f64, repeat: bool) -> Scenario {
        Scenario {
            name: "t".into(),
            repeat,
            jitter,
            segments: vec![
                Segment {
                    speed: 3.0,
                    turn_rate_dps: 5.0,
                    duration_s: 10.0,
                },
                Segment {
                    speed: 2.0,
                    turn_rate_dps: -5.0,
                    duration_s: 10.0,
                },
            ],
        }
    }

    fn run(s: Scenario, seconds: f64, seed: u64) -> Vec<LeaderMotion> {
        let mut d = ScriptDrive::new(s, LeaderConfig::default(), ChaCha8Rng::seed_from_u64(seed));
        (0..(seconds / 0.02) as usize)
            .map(|_| d.step(0.02))
            .collect()
    }

    #[test]
    fn follows_segments_and_repeats() {
        let m = run(scenario(0.0, true), 45.0, 1);
        let a = LeaderConfig::default().max_accel;
        // 9.5 s in: still the first segment, still ramping (3.0 at about 0.3 u/s^2 takes ~10 s).
        assert_eq!(m[474].turn_rate_dps, 5.0);
        assert!(
            (m[474].speed - (a * 9.5).min(3.0)).abs() < 0.05,
            "{:?}",
            m[474]
        );
        assert_eq!(m[600].turn_rate_dps, -5.0);
        // Third segment is the first again.
        assert_eq!(m[1100].turn_rate_dps, 5.0);
        // Speed changes at most max_accel per second.
        for w in m.windows(2) {
            assert!((w[1].speed - w[0].speed).abs() <= a * 0.02 + 1e-12);
        }
    }

    #[test]
    fn holds_the_last_segment_without_repeat() {
        let m = run(scenario(0.0, false), 40.0, 1);
        assert_eq!(m.last().unwrap().turn_rate_dps, -5.0);
        assert!((m.last().unwrap().speed - 2.0).abs() < 1e-9);
    }

    #[test]
    fn jitter_is_seeded_and_small() {
        let a = run(scenario(0.05, true), 30.0, 1);
        assert_eq!(a, run(scenario(0.05, true), 30.0, 1));
        assert_ne!(a, run(scenario(0.05, true), 30.0, 2));
        let turn = a[100].turn_rate_dps;
        assert!(turn != 5.0 && (turn - 5.0).abs() <= 0.25 + 1e-12, "{turn}");
    }
}
