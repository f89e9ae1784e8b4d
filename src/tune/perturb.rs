//! The robustness check: an episode's config moved into the `perturbed` world, every
//! follower on a plant of its own and noisy sensors. It is the model `[simulator] world =
//! "perturbed"` gives `convoy sim` and `convoy run`, not a copy of it.
use crate::config::{Config, WorldSpread};

/// `cfg` in the `perturbed` preset, in place of whatever world its `[simulator]` keys set.
pub fn perturbed(cfg: &Config) -> Config {
    let mut c = cfg.clone();
    c.simulator.world = WorldSpread::PERTURBED;
    c
}
