//! Calibration of the simulator against Unity's records: replay the recorded wheel commands
//! through the rover model, compare poses, measure the Leader's behaviour, and fit constants.
//!
//! - [`record`]: a record file, columns by header name, broken files detected.
//! - [`timing`]: the real tick times behind the nominal `time` column.
//! - [`replay`]: predicted against recorded follower poses 1 s and 5 s ahead.
//! - [`leader_stats`]: the Leader's speed, turning and trend statistics.
//! - [`fit`]: Nelder-Mead over the rover constants, trained on odd runs, checked on even ones.
//! - [`leader_fit`]: the `[leader]` settings that match the records' Leader statistics.
//! - [`report`]: per-file and overall figures, as text or JSON.
pub mod fit;
pub mod leader_fit;
pub mod leader_stats;
pub mod record;
pub mod replay;
pub mod report;
pub mod timing;

use std::path::PathBuf;

use tracing::warn;

pub use record::{Record, RecordError};
pub use replay::{ErrorSummary, Prepared};
pub use report::Report;

/// Where `calibrate` looks when given no paths (relative to the working directory).
pub const DEFAULT_RECORDS: &str = "../shared/unity-records/master";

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
