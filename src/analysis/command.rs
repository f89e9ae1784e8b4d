//! The analysis commands as the CLI runs them: `convoy replay`, `convoy report`,
//! `convoy referee`, and the views `convoy run` writes at the end of a run.
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use tracing::warn;

use super::run::RunData;
use super::{plots, replay, report, write_file, AnalysisError};
use crate::config;
use crate::referee::{self, RefereeOptions};

/// Writes `replay.html`, `paths.svg` and `deviation.svg` into a run directory; returns their paths.
pub fn write_views(dir: &Path) -> Result<Vec<PathBuf>, AnalysisError> {
    let run = RunData::load(dir)?;
    let mut written = vec![replay::write(&run)?];
    written.extend(plots::write(&run)?);
    Ok(written)
}

/// What `convoy run` calls at the end: the views, unless the run left nothing to show (a run
/// stopped before its first recorded tick), which is logged rather than failing the run.
pub fn write_views_after_run(dir: &Path) -> Result<Vec<PathBuf>, AnalysisError> {
    match write_views(dir) {
        Err(e) if e.is_bad_input() => {
            warn!(error = %e, "no replay or plots for this run");
            Ok(Vec::new())
        }
        other => other,
    }
}

/// `convoy replay DIR`.
pub fn replay(dir: &Path) -> Result<(), AnalysisError> {
    if !dir.is_dir() {
        return Err(AnalysisError::Usage(format!(
            "{}: not a run directory (expected the --out directory of `convoy run`)",
            dir.display()
        )));
    }
    for p in write_views(dir)? {
        println!("wrote {}", p.display());
    }
    Ok(())
}

/// `convoy report DIR... [--json]`.
pub fn report(inputs: &[PathBuf], json: bool) -> Result<(), AnalysisError> {
    let r = report::from_inputs(inputs)?;
    if json {
        let text = serde_json::to_string_pretty(&r)
            .map_err(|e| AnalysisError::Runtime(format!("cannot encode the report: {e}")))?;
        println!("{text}");
    } else {
        print!("{}", report::table(&r));
    }
    Ok(())
}

/// `convoy referee CONFIG [--out FILE] [--rate HZ] [--samples FILE]`.
pub fn referee(
    config_path: &Path,
    out: Option<PathBuf>,
    rate_hz: f64,
    samples: Option<PathBuf>,
    shutdown: &AtomicBool,
) -> Result<(), AnalysisError> {
    let cfg = config::load(config_path)?;
    let out = out.unwrap_or_else(|| referee::default_out(&cfg));
    let opts = RefereeOptions {
        rate_hz,
        keep_samples: samples.is_some(),
        wait_for_start: Duration::from_secs(60),
    };
    let (verdict, board) = referee::run(&cfg, &opts, shutdown)?;
    if let Some(path) = &samples {
        board.write_samples(path)?;
    }
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|cause| AnalysisError::Write {
            path: dir.to_path_buf(),
            cause,
        })?;
    }
    let text = serde_json::to_string_pretty(&verdict)
        .map_err(|e| AnalysisError::Runtime(format!("cannot encode the verdict: {e}")))?;
    write_file(&out, text.as_bytes())?;
    print!("{}", verdict.table());
    println!("verdict in {}", out.display());
    Ok(())
}
