//! Each follower's own plant: the calibrated rover model with its constants drawn within
//! `[simulator]`'s spreads, seeded from the run's seed and the rover.
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::config::WorldSpread;
use crate::plant::RoverParams;

/// Keeps the plants' generator apart from the Leader drive's and the sensors' (which are
/// seeded from the same `run.seed`).
const PLANT_SALT: u64 = 0xbb67_ae85_84ca_a73b;

/// The plant of rover `rover` (its index in the topology) in a run seeded `seed`: `base`
/// with every spread constant scaled by 1 + U(-f, f) and the dead time drawn from its
/// range. Each rover draws from a ChaCha stream of its own, and every constant is drawn
/// whether its spread is on or not, so one key changes one constant and adding rovers
/// changes no other rover's plant. All spreads off gives `base` exactly.
pub fn rover_plant(
    base: &RoverParams,
    spread: &WorldSpread,
    seed: u64,
    rover: usize,
) -> RoverParams {
    if spread.plants_are_calibrated() {
        return *base;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ PLANT_SALT);
    rng.set_stream(rover as u64);
    let mut scaled = |x: f64, f: f64| -> f64 {
        let u: f64 = rng.gen();
        x * (1.0 + f * (2.0 * u - 1.0))
    };
    let mut p = *base;
    p.tau_up_s = scaled(base.tau_up_s, spread.lag_spread);
    p.tau_down_s = scaled(base.tau_down_s, spread.lag_spread);
    p.top_speed = scaled(base.top_speed, spread.top_speed_spread);
    p.yaw_gain_dps = scaled(base.yaw_gain_dps, spread.yaw_gain_spread);
    p.power_deadband = scaled(base.power_deadband, spread.deadband_spread);
    let u: f64 = rng.gen();
    if let Some((lo, hi)) = spread.dead_time_s {
        p.dead_time_s = lo + (hi - lo) * u;
    }
    p
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plants_stay_in_range_differ_per_rover_and_are_seeded() {
        let base = RoverParams::UNITY;
        let s = WorldSpread::PERTURBED;
        let ratio = |a: f64, b: f64| (a / b - 1.0).abs();
        for seed in 0..100 {
            for rover in 1..6 {
                let p = rover_plant(&base, &s, seed, rover);
                assert!(ratio(p.tau_up_s, base.tau_up_s) <= 0.2 + 1e-12);
                assert!(ratio(p.tau_down_s, base.tau_down_s) <= 0.2 + 1e-12);
                assert!(ratio(p.top_speed, base.top_speed) <= 0.05 + 1e-12);
                assert!(ratio(p.yaw_gain_dps, base.yaw_gain_dps) <= 0.15 + 1e-12);
                assert!(ratio(p.power_deadband, base.power_deadband) <= 0.25 + 1e-12);
                assert!((0.1..=0.2).contains(&p.dead_time_s));
                assert_eq!(p.max_yaw_dps, base.max_yaw_dps);
            }
        }
        assert_eq!(rover_plant(&base, &s, 5, 1), rover_plant(&base, &s, 5, 1));
        assert_ne!(rover_plant(&base, &s, 5, 1), rover_plant(&base, &s, 6, 1));
        assert_ne!(rover_plant(&base, &s, 5, 1), rover_plant(&base, &s, 5, 2));
        assert_eq!(rover_plant(&base, &WorldSpread::CALIBRATED, 5, 1), base);
    }

    #[test]
    fn one_key_changes_one_constant() {
        let base = RoverParams::UNITY;
        let only_yaw = WorldSpread {
            yaw_gain_spread: 0.15,
            ..WorldSpread::CALIBRATED
        };
        let p = rover_plant(&base, &only_yaw, 9, 3);
        assert_ne!(p.yaw_gain_dps, base.yaw_gain_dps);
        assert_eq!(
            RoverParams {
                yaw_gain_dps: base.yaw_gain_dps,
                ..p
            },
            base
        );
        // The same draw as in the full preset: turning other keys on does not move it.
        let full = rover_plant(&base, &WorldSpread::PERTURBED, 9, 3);
        assert_eq!(p.yaw_gain_dps, full.yaw_gain_dps);
    }
}
