//! Tuning: in-process episodes, evaluation over many seeds, benchmarks, and the gain search.
pub mod bench;
pub mod episode;
pub mod eval;
pub mod maneuvers;
pub mod perturb;
pub mod report;
pub mod search;

pub use episode::{
    lanes_can_share, run_batch, run_episode, run_episodes, EpisodeResult, FollowerResult, LANES,
};
pub use report::TuneReport;
