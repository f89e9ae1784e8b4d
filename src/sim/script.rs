//! Scripted Leaders: a list of segments (speed target, turn rate, duration, how fast the
//! speed changes, an optional sinusoidal swing), optionally repeated, with a small seeded
//! jitter so gains are not tuned to exact values.
use std::f64::consts::TAU;

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::leader::LeaderMotion;
use crate::config::{LeaderConfig, Scenario, SpeedRate};
use crate::plant::RoverParams;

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
    /// The current segment's rate of speed change, units/s^2.
    accel: f64,
    /// The current segment's swing: amplitude, units/s, and angular frequency, rad/s.
    swing: Option<(f64, f64)>,
    /// Since the scenario started, s: the swing's phase.
    time_s: f64,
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
            accel: 0.0,
            swing: None,
            time_s: 0.0,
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
        let speed = self.jittered(seg.speed.resolve(&self.limits));
        self.target_speed = speed.clamp(0.0, self.limits.max_speed);
        let max_turn = self.limits.max_turn_rate_dps;
        self.turn_rate_dps = self.jittered(seg.turn_rate_dps).clamp(-max_turn, max_turn);
        self.accel = match seg.accel {
            SpeedRate::LeaderMax => self.limits.max_accel,
            // The model our simulator's rovers run on brakes at this rate at break(100).
            SpeedRate::RoverBrake => RoverParams::UNITY.brake_decel,
            SpeedRate::Units(a) => a,
        };
        // A sine of amplitude A at angular frequency w changes at most A w a second.
        self.swing = seg.swing_hz.map(|f| (self.accel / (TAU * f), TAU * f));
    }

    /// Advances by `dt` seconds: the speed moves toward the segment's target at the
    /// segment's rate; the turn rate is the segment's.
    pub fn step(&mut self, dt: f64) -> LeaderMotion {
        self.time_s += dt;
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
        let target = match self.swing {
            None => self.target_speed,
            Some((amplitude, w)) => (self.target_speed + amplitude * (w * self.time_s).sin())
                .clamp(self.limits.min_speed, self.limits.max_speed),
        };
        let dv = self.accel * dt;
        self.speed += (target - self.speed).clamp(-dv, dv);
        LeaderMotion {
            speed: self.speed,
            turn_rate_dps: self.turn_rate_dps,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Segment, SpeedTarget};
    use rand::SeedableRng;

    fn scenario(jitter: f64, repeat: bool) -> Scenario {
        Scenario {
            name: "t".into(),
            repeat,
            jitter,
            segments: vec![
                Segment::steady(3.0, 5.0, 10.0),
                Segment::steady(2.0, -5.0, 10.0),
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
    fn a_swing_is_as_hard_as_the_leader_can_follow() {
        let limits = LeaderConfig::default();
        let s = Scenario {
            name: "swing".into(),
            repeat: true,
            jitter: 0.0,
            segments: vec![Segment {
                speed: SpeedTarget::Median,
                swing_hz: Some(0.1),
                ..Segment::steady(0.0, 0.0, 600.0)
            }],
        };
        let m = run(s, 60.0, 1);
        let median = 0.5 * (limits.min_speed + limits.max_speed);
        let amplitude = limits.max_accel / (TAU * 0.1);
        // After the ramp (about 8 s) the speed is the target itself.
        for (k, x) in m.iter().enumerate().skip(1500) {
            let t = (k + 1) as f64 * 0.02;
            let want = median + amplitude * (TAU * 0.1 * t).sin();
            assert!((x.speed - want).abs() < 0.01, "{t}: {} vs {want}", x.speed);
        }
        let tail = &m[1500..];
        let top = tail.iter().map(|x| x.speed).fold(0.0, f64::max);
        assert!((top - (median + amplitude)).abs() < 0.01, "{top}");
    }

    #[test]
    fn a_brake_segment_stops_at_the_rover_brake_rate() {
        let s = Scenario {
            name: "stop".into(),
            repeat: false,
            jitter: 0.0,
            segments: vec![
                Segment {
                    speed: SpeedTarget::Max,
                    ..Segment::steady(0.0, 0.0, 20.0)
                },
                Segment {
                    accel: SpeedRate::RoverBrake,
                    ..Segment::steady(0.0, 0.0, 10.0)
                },
            ],
        };
        let m = run(s, 30.0, 1);
        let max = LeaderConfig::default().max_speed;
        assert!((m[999].speed - max).abs() < 1e-9, "{:?}", m[999]);
        let brake = RoverParams::UNITY.brake_decel;
        assert!((m[1002].speed - m[1003].speed - brake * 0.02).abs() < 1e-9);
        let stop_s = max / brake;
        let stopped = m.iter().position(|x| x.speed == 0.0).unwrap();
        assert!(((stopped as f64 + 1.0) * 0.02 - 20.0 - stop_s).abs() <= 0.03);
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
