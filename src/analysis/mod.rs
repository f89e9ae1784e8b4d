//! Post-run analysis: a run directory read back (`run`), the browser replay (`replay`), static
//! SVG plots (`plots`), statistics across runs (`report`) the `convoy referee` command
//! (the referee itself, a live client, is `crate::referee`).
//!
//! - [`table`]: CSV files read by column name, so extra or reordered columns do no harm.
//! - [`run`]: `summary.csv` and `records/<rover>.csv` of one run, with every rover's track.
//! - [`replay`]: `replay.html`, one self-contained page (data, script and style inline).
//! - [`plots`]: `paths.svg` and `deviation.svg`.
//! - [`report`]: the in-band / too-far / too-close statistics and spacing-error RMS per chain position.
//! - [`command`]: the `convoy replay`, `report` and `referee` commands, called by `cli`.
pub mod command;
pub mod plots;
pub mod replay;
pub mod report;
pub mod run;
pub mod table;

use std::io;
use std::path::PathBuf;

use crate::config::ConfigError;
use crate::link::LinkError;
use crate::record::RecordError;

/// Causes are in the messages, not `source`s, so that `{:#}` prints each once.
#[derive(Debug, thiserror::Error)]
pub enum AnalysisError {
    #[error("cannot read {path}: {cause}")]
    Read { path: PathBuf, cause: io::Error },
    #[error("{path}: {cause}")]
    Csv { path: PathBuf, cause: csv::Error },
    #[error("{path}: no column `{column}`")]
    MissingColumn { path: PathBuf, column: String },
    #[error("{path}, line {line}: `{column}` = {value:?}: {reason}")]
    BadValue {
        path: PathBuf,
        line: u64,
        column: String,
        value: String,
        reason: &'static str,
    },
    #[error("{path}: {message}")]
    Invalid { path: PathBuf, message: String },
    #[error("{0}")]
    Usage(String),
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error("cannot write {path}: {cause}")]
    Write { path: PathBuf, cause: io::Error },
    #[error("cannot draw {path}: {message}")]
    Plot { path: PathBuf, message: String },
    #[error(transparent)]
    Link(#[from] LinkError),
    #[error("{0}")]
    Runtime(String),
    #[error(transparent)]
    Record(#[from] RecordError),
    #[error(transparent)]
    Referee(#[from] crate::referee::RefereeError),
}

impl AnalysisError {
    /// Whether the error comes from what the user gave (exit 2) rather than from running (exit 1).
    pub fn is_bad_input(&self) -> bool {
        match self {
            AnalysisError::Read { .. }
            | AnalysisError::Csv { .. }
            | AnalysisError::MissingColumn { .. }
            | AnalysisError::BadValue { .. }
            | AnalysisError::Invalid { .. }
            | AnalysisError::Usage(_)
            | AnalysisError::Config(_) => true,
            AnalysisError::Write { .. }
            | AnalysisError::Plot { .. }
            | AnalysisError::Link(_)
            | AnalysisError::Runtime(_) => false,
            AnalysisError::Referee(e) => matches!(e, crate::referee::RefereeError::Usage(_)),
            AnalysisError::Record(e) => {
                !matches!(e, RecordError::Create { .. } | RecordError::Write { .. })
            }
        }
    }
}

/// Writes a whole file, naming it in the error.
pub(crate) fn write_file(path: &std::path::Path, bytes: &[u8]) -> Result<(), AnalysisError> {
    std::fs::write(path, bytes).map_err(|cause| AnalysisError::Write {
        path: path.to_path_buf(),
        cause,
    })
}
