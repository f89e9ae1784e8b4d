//! The seed law: the original Python controller's logistic/tanh linear law and PID angular law.
use super::law::SeedGains;
use super::{frame, to_power, Command, Diagnostics, Observation, Output};

/// The original initialised its previous linear error to 1.0 (every Unity record's first
/// row shows it), so the first d_rate is (d - 1) / dt.
const INITIAL_PREV_ERROR: f64 = 1.0;

#[derive(Debug, Clone)]
pub struct SeedLaw {
    gains: SeedGains,
    optimal: f64,
    dt: f64,
    prev_error: f64,
    prev_theta: f64,
    theta_sum: f64,
}

impl SeedLaw {
    pub fn new(gains: SeedGains, optimal: f64, dt: f64) -> Self {
        Self {
            gains,
            optimal,
            dt,
            prev_error: INITIAL_PREV_ERROR,
            prev_theta: 0.0,
            theta_sum: 0.0,
        }
    }

    pub fn reset(&mut self) {
        self.prev_error = INITIAL_PREV_ERROR;
        self.prev_theta = 0.0;
        self.theta_sum = 0.0;
    }

    /// The safety filter sent other powers than this tick's: the bearing integral takes
    /// back this tick's bearing (`prev_theta`, just added), so it does not wind up while
    /// the law is overridden.
    pub fn overridden(&mut self) {
        self.theta_sum -= self.prev_theta;
    }

    pub fn gains(&self) -> &SeedGains {
        &self.gains
    }

    /// Linear speed before the angle correction.
    pub fn linear(&self, d: f64, d_rate: f64) -> f64 {
        let g = &self.gains;
        g.v_max / (1.0 + (-g.growth * (d - g.mid)).exp()) + g.coeff * d_rate.tanh() * d_rate.abs()
    }

    /// PID on the bearing; `theta_sum` already includes `theta`.
    pub fn angular(&self, theta: f64, theta_sum: f64, prev_theta: f64) -> f64 {
        let g = &self.gains;
        (g.k_p / self.dt) * theta
            + (g.k_i * self.dt) * theta_sum
            + (g.k_d / self.dt) * (theta - prev_theta)
    }

    pub fn step(&mut self, obs: &Observation) -> Output {
        let view = frame::leader_in_follower_frame(
            obs.follower_x,
            obs.follower_z,
            obs.follower_heading_deg,
            obs.leader_x,
            obs.leader_z,
        );
        let d = view.distance - self.optimal;
        let d_rate = (d - self.prev_error) / self.dt;
        let v_without_angle = self.linear(d, d_rate);
        let theta = view.theta_rad;
        self.theta_sum += theta;
        let omega = self.angular(theta, self.theta_sum, self.prev_theta);
        let v = v_without_angle / (omega.abs() + 1.0).sqrt();
        self.prev_error = d;
        self.prev_theta = theta;
        let command = unicycle_to_wheels(v, omega, self.gains.wheel_radius, self.gains.axle_length);
        Output {
            command,
            diag: Diagnostics {
                leader_follower_x: view.x,
                leader_follower_z: view.z,
                theta_rad: theta,
                distance: view.distance,
                linear_error: d,
                v_without_angle,
                v,
                omega,
            },
        }
    }
}

/// Unicycle (v, omega) to differential-drive wheel powers, as the original did:
/// left = 2v + omega L / 2R, right = 2v - omega L / 2R, clamped and rounded (Python's
/// `round` rounds half to even).
pub fn unicycle_to_wheels(v: f64, omega: f64, wheel_radius: f64, axle_length: f64) -> Command {
    let turn = omega * axle_length / (2.0 * wheel_radius);
    Command::power(to_power(2.0 * v + turn), to_power(2.0 * v - turn))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn law() -> SeedLaw {
        SeedLaw::new(SeedGains::default(), 13.5, 0.1)
    }

    #[test]
    fn logistic_is_half_at_mid() {
        let l = law();
        assert!((l.linear(1.0, 0.0) - 50.0).abs() < 1e-12);
        assert!(l.linear(-5.0, 0.0) < 1e-20);
        assert!((l.linear(10.0, 0.0) - 100.0).abs() < 1e-9);
    }

    #[test]
    fn rate_term_is_signed_square_like() {
        let l = law();
        let base = l.linear(0.0, 0.0);
        let up = l.linear(0.0, 2.0) - base;
        let down = l.linear(0.0, -2.0) - base;
        assert!((up - 3.0 * 2.0f64.tanh() * 2.0).abs() < 1e-12);
        assert!((up + down).abs() < 1e-12);
    }

    #[test]
    fn pid_terms() {
        let l = law();
        // kp/dt * theta + ki*dt * sum + kd/dt * (theta - prev)
        let w = l.angular(0.2, 0.5, 0.1);
        let expect = 300.0 * 0.2 + 0.05 * 0.5 + 1.0 * 0.1;
        assert!((w - expect).abs() < 1e-12);
    }

    #[test]
    fn wheels_mix_and_clamp() {
        assert_eq!(
            unicycle_to_wheels(10.0, 0.0, 0.5, 2.8),
            Command::power(20, 20)
        );
        // omega 5 -> turn 14: left 34, right 6.
        assert_eq!(
            unicycle_to_wheels(10.0, 5.0, 0.5, 2.8),
            Command::power(34, 6)
        );
        assert_eq!(
            unicycle_to_wheels(80.0, 0.0, 0.5, 2.8),
            Command::power(100, 100)
        );
        assert_eq!(
            unicycle_to_wheels(0.0, -1000.0, 0.5, 2.8),
            Command::power(-100, 100)
        );
        assert_eq!(to_power(2.5), 2);
        assert_eq!(to_power(3.5), 4);
        assert_eq!(to_power(f64::NAN), 0);
    }

    #[test]
    fn leader_dead_ahead_at_optimal_goes_straight() {
        let mut l = law();
        let out = l.step(&Observation {
            follower_x: 0.0,
            follower_z: 0.0,
            follower_heading_deg: 0.0,
            leader_x: 0.0,
            leader_z: 13.5,
            ..Default::default()
        });
        assert_eq!(out.command.left, out.command.right);
        assert!(out.diag.omega.abs() < 1e-12);
    }

    #[test]
    fn reset_forgets_memory() {
        let mut l = law();
        let obs = Observation {
            follower_x: 0.0,
            follower_z: 0.0,
            follower_heading_deg: 0.0,
            leader_x: 3.0,
            leader_z: 13.0,
            ..Default::default()
        };
        let first = l.step(&obs);
        let second = l.step(&obs);
        assert_ne!(first.diag.omega, second.diag.omega);
        l.reset();
        assert_eq!(l.step(&obs), first);
    }

    /// The law must reproduce the original controller: replay the first rows of a Unity
    /// record (3-107: k_p 30, k_i 0.5, k_d 0.1, growth 10, mid 1, coeff 3, dt 0.1) through
    /// it and compare every intermediate value the original recorded.
    #[test]
    fn reproduces_the_original_python_controller() {
        let text = include_str!("../../tests/fixtures/unity-3-107-head.csv");
        let mut rdr = csv::Reader::from_reader(text.as_bytes());
        let headers = rdr.headers().unwrap().clone();
        let col = |name: &str| headers.iter().position(|h| h == name).unwrap();
        let (fx, fz, fh, lx, lz) = (
            col("follower_world_cs_x"),
            col("follower_world_cs_z"),
            col("follower_compass_heading"),
            col("leader_world_cs_x"),
            col("leader_world_cs_z"),
        );
        let (om, vw, vv, lw, rw) = (
            col("omega"),
            col("v_without_angle_error"),
            col("v"),
            col("left_wheel_velocity"),
            col("right_wheel_velocity"),
        );
        let gains = SeedGains {
            coeff: 3.0,
            ..SeedGains::default()
        };
        let mut l = SeedLaw::new(gains, 13.5, 0.1);
        let mut rows = 0;
        for rec in rdr.records() {
            let rec = rec.unwrap();
            let f = |i: usize| rec[i].parse::<f64>().unwrap();
            let out = l.step(&Observation {
                follower_x: f(fx),
                follower_z: f(fz),
                follower_heading_deg: f(fh),
                leader_x: f(lx),
                leader_z: f(lz),
                ..Default::default()
            });
            let rel = |a: f64, b: f64| (a - b).abs() <= 1e-6 * (1.0 + b.abs());
            assert!(
                rel(out.diag.omega, f(om)),
                "row {rows}: omega {} vs {}",
                out.diag.omega,
                f(om)
            );
            assert!(
                rel(out.diag.v_without_angle, f(vw)),
                "row {rows}: v_w {} vs {}",
                out.diag.v_without_angle,
                f(vw)
            );
            assert!(
                rel(out.diag.v, f(vv)),
                "row {rows}: v {} vs {}",
                out.diag.v,
                f(vv)
            );
            // The recorder wrote the clamped powers before rounding.
            assert_eq!(out.command.left, to_power(f(lw)), "row {rows}: left");
            assert_eq!(out.command.right, to_power(f(rw)), "row {rows}: right");
            rows += 1;
        }
        assert!(rows >= 100, "fixture too short: {rows}");
    }
}
