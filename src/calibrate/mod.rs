//! Calibration of the simulator against Unity's records: replay the recorded wheel commands
//! through the rover model, compare poses, measure the Leader's behaviour, and fit constants.
//!
//! - [`record`]: a record file, columns by header name, broken files detected.
//! - [`timing`]: the real tick times behind the nominal `time` column.
//! - [`replay`]: predicted against recorded follower poses 1 s and 5 s ahead.
//! - [`leader_stats`]: the Leader's speed, turning and trend statistics.
//! - [`fit`]: Nelder-Mead over the rover constants, trained on odd runs, checked on even ones.
//! - [`leader_fit`]: the `[leader]` settings that match the records' Leader statistics.
//! - [`report`]: per-file, per-set and overall figures, as text or JSON.
//!
//! Records come in sets, one per Unity scene ([`SCENES`]: the pair's and the 4-follower
//! convoy's), each replayed with its own rover model.
pub mod fit;
pub mod leader_fit;
pub mod leader_stats;
pub mod record;
pub mod replay;
pub mod report;
pub mod timing;

use std::path::PathBuf;

use tracing::warn;

use crate::plant::{RoverParams, RoverPreset};

pub use record::{Record, RecordError};
pub use replay::{CommandDelay, ErrorSummary, Prepared};
pub use report::Report;

/// A Unity scene whose records `calibrate` reads when given no paths: the folder (relative
/// to the working directory) and the rover model fitted to it.
#[derive(Debug, Clone, Copy)]
pub struct Scene {
    pub name: &'static str,
    pub dir: &'static str,
    pub rover: RoverPreset,
    /// When the scene's control loop really sent each row's command (see [`CommandDelay`]).
    pub delay: CommandDelay,
    /// Replay with the yaw rate warm-started from the model (see [`Prepared::warm_yaw`]).
    pub warm_yaw: bool,
}

/// The pair scene (one Leader, one follower) and the 4-follower convoy scene.
pub const SCENES: [Scene; 2] = [
    Scene {
        name: "pair",
        dir: "../shared/unity-records/master",
        rover: RoverPreset::Unity,
        delay: CommandDelay::NONE,
        warm_yaw: false,
    },
    Scene {
        name: "convoy",
        dir: "../shared/unity-records/convoy",
        rover: RoverPreset::UnityConvoy,
        delay: CommandDelay::NONE,
        warm_yaw: false,
    },
];

/// Records of one scene and the rover model they are replayed with.
#[derive(Debug, Clone)]
pub struct RecordSet {
    pub name: String,
    /// The model's name (a [`RoverPreset`]'s, or `first-guess`).
    pub rover_name: String,
    pub rover: RoverParams,
    pub records: Vec<Prepared>,
}

/// A file that was not used, and why.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Skipped {
    pub file: String,
    pub reason: String,
}

/// The usable records under `paths`, and the files skipped with a warning each.
/// A path that cannot be read at all is an error.
pub fn load_all(paths: &[PathBuf]) -> Result<(Vec<Prepared>, Vec<Skipped>), RecordError> {
    let files = record::expand(paths)?;
    let mut ok = Vec::new();
    let mut skipped = Vec::new();
    for f in files {
        match Record::load(&f) {
            Ok(r) => ok.push(Prepared::new(r)),
            Err(e @ RecordError::Read { .. }) if paths.contains(&f) => return Err(e),
            Err(e) => {
                warn!("{e}");
                skipped.push(Skipped {
                    file: f.display().to_string(),
                    reason: e.to_string(),
                });
            }
        }
    }
    Ok((ok, skipped))
}
