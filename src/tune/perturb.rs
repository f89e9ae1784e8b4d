//! The robustness check's plant: the rover model perturbed per episode, and noisy GPS.
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::episode::Plant;
use crate::plant::RoverParams;

/// Standard deviation of the GPS noise of a perturbed episode, units.
pub const GPS_NOISE_SD: f64 = 0.1;

/// A seeded perturbation of the calibrated plant: speed lags +-20 %, top speed +-5 %,
/// yaw gain +-15 %, dead time 0.1-0.2 s; GPS noise of 0.1 units.
pub fn plant(seed: u64) -> Plant {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xbb67_ae85_84ca_a73b);
    let base = RoverParams::UNITY;
    let mut p = base;
    let lag = |rng: &mut ChaCha8Rng| rng.gen_range(0.8..=1.2);
    p.tau_up_s = base.tau_up_s * lag(&mut rng);
    p.tau_down_s = base.tau_down_s * lag(&mut rng);
    p.top_speed = base.top_speed * rng.gen_range(0.95..=1.05);
    let yaw = rng.gen_range(0.85..=1.15);
    p.yaw_gain_dps = base.yaw_gain_dps * yaw;
    p.dead_time_s = rng.gen_range(0.1..=0.2);
    Plant {
        params: Some(p),
        gps_noise_sd: GPS_NOISE_SD,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn perturbations_stay_in_range_and_are_seeded() {
        let base = RoverParams::UNITY;
        for seed in 0..200 {
            let p = plant(seed).params.unwrap();
            assert!((p.tau_up_s / base.tau_up_s - 1.0).abs() <= 0.2 + 1e-12);
            assert!((p.tau_down_s / base.tau_down_s - 1.0).abs() <= 0.2 + 1e-12);
            assert!((p.top_speed / base.top_speed - 1.0).abs() <= 0.05 + 1e-12);
            assert!((p.yaw_gain_dps / base.yaw_gain_dps - 1.0).abs() <= 0.15 + 1e-12);
            assert!((0.1..=0.2).contains(&p.dead_time_s));
        }
        assert_eq!(plant(5), plant(5));
        assert_ne!(plant(5), plant(6));
    }
}
