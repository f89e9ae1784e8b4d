//! The follower rover's dynamics: differential drive with Unity's heavy momentum and dead time.
use std::collections::VecDeque;

/// Every constant of the rover model, in one place so calibration can replace them.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct RoverParams {
    /// Steady speed at full power, units/s: v_ss(p) = top_speed * sqrt(|p| / 100).
    pub top_speed: f64,
    /// First-order lag time constant while speeding up, s.
    pub tau_up_s: f64,
    /// First-order lag time constant while slowing down, s.
    pub tau_down_s: f64,
    /// Yaw rate per unit of (left - right) power at rest, deg/s.
    pub yaw_gain_dps: f64,
    /// Speed at which the yaw gain has fallen to half, units/s.
    pub yaw_half_speed: f64,
    /// Largest yaw rate while moving, deg/s.
    pub max_yaw_dps: f64,
    /// Yaw rate when spinning in place at full opposite powers, deg/s.
    pub spin_yaw_dps: f64,
    /// Time between a command arriving and the wheels responding, s.
    pub dead_time_s: f64,
    /// Deceleration of `break(100)`, units/s^2 (scaled by the argument).
    pub brake_decel: f64,
}

impl RoverParams {
    /// First constants from `../shared/unity-records/README.md`; the calibration issue fits them.
    pub const UNITY: RoverParams = RoverParams {
        top_speed: 4.4,
        tau_up_s: 4.5,
        tau_down_s: 7.0,
        yaw_gain_dps: 0.12,
        yaw_half_speed: 3.5,
        max_yaw_dps: 12.0,
        spin_yaw_dps: 7.0,
        dead_time_s: 0.1,
        brake_decel: 2.0,
    };
}

impl RoverParams {
    /// Every constant by name, in declaration order (for reports and `calibrate --fit`).
    pub fn fields(&self) -> Vec<(&'static str, f64)> {
        vec![
            ("top_speed", self.top_speed),
            ("tau_up_s", self.tau_up_s),
            ("tau_down_s", self.tau_down_s),
            ("yaw_gain_dps", self.yaw_gain_dps),
            ("yaw_half_speed", self.yaw_half_speed),
            ("max_yaw_dps", self.max_yaw_dps),
            ("spin_yaw_dps", self.spin_yaw_dps),
            ("dead_time_s", self.dead_time_s),
            ("brake_decel", self.brake_decel),
        ]
    }
}

impl Default for RoverParams {
    fn default() -> Self {
        Self::UNITY
    }
}

/// Kinematic state of a rover on the plane.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RoverState {
    pub x: f64,
    pub z: f64,
    /// Compass heading, degrees clockwise from +z, in [0, 360).
    pub heading_deg: f64,
    /// Signed speed along the heading, units/s.
    pub speed: f64,
    pub yaw_rate_dps: f64,
}

/// Wheel powers in effect after the dead time.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Wheels {
    pub left: f64,
    pub right: f64,
    /// `break` strength 0..100, cleared by the next power command.
    pub brake: f64,
}

/// A differential-drive rover: commands wait out the dead time, then drive the dynamics.
#[derive(Debug, Clone)]
pub struct DiffDrive {
    pub params: RoverParams,
    pub state: RoverState,
    pub wheels: Wheels,
    /// Commands in arrival order with the simulated time they take effect.
    pending: VecDeque<(f64, Wheels)>,
}

impl DiffDrive {
    pub fn new(params: RoverParams, state: RoverState) -> Self {
        Self {
            params,
            state,
            wheels: Wheels::default(),
            pending: VecDeque::new(),
        }
    }

    /// Queues wheel powers (clamped to [-100, 100]) that arrived at simulated time `now_s`.
    pub fn command(&mut self, now_s: f64, wheels: Wheels) {
        let w = Wheels {
            left: clamp_power(wheels.left),
            right: clamp_power(wheels.right),
            brake: wheels.brake.clamp(0.0, 100.0),
        };
        self.pending.push_back((now_s + self.params.dead_time_s, w));
    }

    /// The powers last commanded, including any not yet in effect.
    pub fn last_commanded(&self) -> Wheels {
        self.pending.back().map(|(_, w)| *w).unwrap_or(self.wheels)
    }

    /// Steady speed at equal power p.
    pub fn steady_speed(&self, power: f64) -> f64 {
        power.signum() * self.params.top_speed * (power.abs() / 100.0).sqrt()
    }

    /// Advances the rover from `now_s` by `dt` seconds.
    pub fn step(&mut self, now_s: f64, dt: f64) {
        while let Some(&(t, w)) = self.pending.front() {
            if t > now_s + 1e-9 {
                break;
            }
            self.wheels = w;
            self.pending.pop_front();
        }
        let p = &self.params;
        let s = &mut self.state;
        let power = (self.wheels.left + self.wheels.right) / 2.0;
        let target = power.signum() * p.top_speed * (power.abs() / 100.0).sqrt();
        let speeding_up = target.abs() > s.speed.abs() && target * s.speed >= 0.0;
        let tau = if speeding_up {
            p.tau_up_s
        } else {
            p.tau_down_s
        };
        s.speed += (target - s.speed) * (1.0 - (-dt / tau).exp());
        if self.wheels.brake > 0.0 {
            let dv = p.brake_decel * self.wheels.brake / 100.0 * dt;
            s.speed = if s.speed.abs() <= dv {
                0.0
            } else {
                s.speed - dv * s.speed.signum()
            };
        }
        let diff = self.wheels.left - self.wheels.right;
        let gain = p.yaw_gain_dps / (1.0 + s.speed.abs() / p.yaw_half_speed);
        // Spinning in place is weaker than turning while moving (skid steering).
        let moving = (s.speed.abs() / 1.0).min(1.0);
        let limit = p.spin_yaw_dps + (p.max_yaw_dps - p.spin_yaw_dps) * moving;
        s.yaw_rate_dps = limit * (gain * diff / limit).tanh();
        s.heading_deg = (s.heading_deg + s.yaw_rate_dps * dt).rem_euclid(360.0);
        let h = s.heading_deg.to_radians();
        s.x += s.speed * h.sin() * dt;
        s.z += s.speed * h.cos() * dt;
    }
}

fn clamp_power(p: f64) -> f64 {
    if p.is_finite() {
        p.clamp(-100.0, 100.0)
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(rover: &mut DiffDrive, from: f64, seconds: f64) -> f64 {
        let steps = (seconds / 0.02).round() as usize;
        let mut t = from;
        for _ in 0..steps {
            rover.step(t, 0.02);
            t += 0.02;
        }
        t
    }

    #[test]
    fn steady_speed_follows_sqrt_power() {
        let mut r = DiffDrive::new(RoverParams::UNITY, RoverState::default());
        r.command(
            0.0,
            Wheels {
                left: 50.0,
                right: 50.0,
                brake: 0.0,
            },
        );
        run(&mut r, 0.0, 60.0);
        assert!(
            (r.state.speed - 4.4 * 0.5f64.sqrt()).abs() < 0.01,
            "{:?}",
            r.state
        );
        assert!(r.state.heading_deg.abs() < 1e-9);
        assert!(r.state.z > 100.0);
    }

    #[test]
    fn heavy_momentum_from_rest() {
        let mut r = DiffDrive::new(RoverParams::UNITY, RoverState::default());
        r.command(
            0.0,
            Wheels {
                left: 100.0,
                right: 100.0,
                brake: 0.0,
            },
        );
        run(&mut r, 0.0, 1.0);
        // The README: full power from rest gains only about 0.5 u/s in 1 s.
        assert!(
            r.state.speed > 0.3 && r.state.speed < 0.9,
            "{}",
            r.state.speed
        );
    }

    #[test]
    fn dead_time_delays_the_response() {
        let mut r = DiffDrive::new(RoverParams::UNITY, RoverState::default());
        r.command(
            0.0,
            Wheels {
                left: 100.0,
                right: 100.0,
                brake: 0.0,
            },
        );
        run(&mut r, 0.0, 0.08);
        assert_eq!(r.state.speed, 0.0);
        run(&mut r, 0.08, 0.1);
        assert!(r.state.speed > 0.0);
    }

    #[test]
    fn left_above_right_turns_clockwise() {
        let mut r = DiffDrive::new(RoverParams::UNITY, RoverState::default());
        r.command(
            0.0,
            Wheels {
                left: 80.0,
                right: 40.0,
                brake: 0.0,
            },
        );
        run(&mut r, 0.0, 5.0);
        assert!(
            r.state.heading_deg > 1.0 && r.state.heading_deg < 90.0,
            "{:?}",
            r.state
        );
        assert!(r.state.x > 0.0);
    }

    #[test]
    fn spin_in_place_is_slow() {
        let mut r = DiffDrive::new(RoverParams::UNITY, RoverState::default());
        r.command(
            0.0,
            Wheels {
                left: 100.0,
                right: -100.0,
                brake: 0.0,
            },
        );
        run(&mut r, 0.0, 2.0);
        assert!((r.state.yaw_rate_dps - 7.0).abs() < 0.5, "{:?}", r.state);
    }

    #[test]
    fn non_finite_power_is_ignored() {
        let mut r = DiffDrive::new(RoverParams::UNITY, RoverState::default());
        r.command(
            0.0,
            Wheels {
                left: f64::NAN,
                right: f64::INFINITY,
                brake: 0.0,
            },
        );
        run(&mut r, 0.0, 1.0);
        assert!(r.state.x.is_finite() && r.state.speed == 0.0);
    }
}
