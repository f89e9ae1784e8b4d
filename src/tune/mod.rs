//! Tuning: in-process episodes, evaluation over many seeds, benchmarks, and the gain search.
pub mod bench;
pub mod episode;
pub mod eval;
pub mod perturb;
pub mod search;

pub use episode::{run_episode, EpisodeResult, FollowerResult, Plant};
