//! `[records]`: how long-lived runs keep their per-tick records bounded: rotation by size
//! (`max_mb`) and by simulated time (`max_age_s`), `keep` compressed rotations per
//! follower, or no per-tick records at all (`per_tick = false`). Absent, records are what
//! they always were: one file per follower, growing until the run ends.
use serde::Deserialize;

use super::check::{at_most, positive};
use super::Invalid;

/// As written.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawRecords {
    pub per_tick: Option<bool>,
    pub max_mb: Option<f64>,
    pub max_age_s: Option<f64>,
    pub keep: Option<i64>,
}

/// Validated.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RecordsConfig {
    /// Write `records/<rover>.csv` at all (the summary is written either way).
    pub per_tick: bool,
    /// Rotate a follower's file once it holds this many bytes.
    pub max_bytes: Option<u64>,
    /// Rotate once it spans this many simulated seconds.
    pub max_age_s: Option<f64>,
    /// Compressed rotations kept per follower; older ones are deleted.
    pub keep: usize,
}

impl RecordsConfig {
    /// One file per follower, never rotated (the default).
    pub const UNBOUNDED: RecordsConfig = RecordsConfig {
        per_tick: true,
        max_bytes: None,
        max_age_s: None,
        keep: DEFAULT_KEEP,
    };

    pub fn rotates(&self) -> bool {
        self.max_bytes.is_some() || self.max_age_s.is_some()
    }
}

impl Default for RecordsConfig {
    fn default() -> Self {
        Self::UNBOUNDED
    }
}

const DEFAULT_KEEP: usize = 10;
/// Larger is a typo: a follower's file at 120 MB per simulated hour would take weeks.
const MAX_MB: f64 = 1_000_000.0;
/// A year of simulated time.
const MAX_AGE_S: f64 = 31_536_000.0;
const MAX_KEEP: i64 = 100_000;

/// `[records]`.
pub(super) fn records(raw: Option<RawRecords>) -> Result<RecordsConfig, Invalid> {
    let r = raw.unwrap_or_default();
    let max_bytes = r
        .max_mb
        .map(|mb| {
            let mb = at_most(
                "records.max_mb",
                positive("records.max_mb", Some(mb), 1.0)?,
                MAX_MB,
                " (MB)",
            )?;
            Ok::<_, Invalid>((mb * 1e6).round().max(1.0) as u64)
        })
        .transpose()?;
    let max_age_s = r
        .max_age_s
        .map(|s| {
            at_most(
                "records.max_age_s",
                positive("records.max_age_s", Some(s), 1.0)?,
                MAX_AGE_S,
                " (simulated s)",
            )
        })
        .transpose()?;
    let keep = match r.keep {
        None => DEFAULT_KEEP,
        Some(k) if (0..=MAX_KEEP).contains(&k) => k as usize,
        Some(k) => {
            return Err(Invalid::new(
                "records.keep",
                k,
                format!(
                    "must be a whole number from 0 to {MAX_KEEP} (rotations kept per follower)"
                ),
            ))
        }
    };
    let per_tick = r.per_tick.unwrap_or(true);
    if !per_tick && (max_bytes.is_some() || max_age_s.is_some()) {
        return Err(Invalid::new(
            "records.per_tick",
            false,
            "turns the per-tick records off, so records.max_mb and records.max_age_s mean nothing: drop them or the per_tick = false",
        ));
    }
    Ok(RecordsConfig {
        per_tick,
        max_bytes,
        max_age_s,
        keep,
    })
}

#[cfg(test)]
mod tests {
    use crate::config::parse;

    fn err(text: &str) -> String {
        parse(text, "r.toml").unwrap_err().to_string()
    }

    #[test]
    fn absent_is_one_growing_file_and_keys_are_checked() {
        let c = parse("", "r").unwrap();
        assert_eq!(c.records, super::RecordsConfig::UNBOUNDED);
        assert!(!c.records.rotates());
        let c = parse("[records]\nmax_mb = 0.5\nkeep = 3\nmax_age_s = 600\n", "r").unwrap();
        assert_eq!(c.records.max_bytes, Some(500_000));
        assert_eq!((c.records.keep, c.records.max_age_s), (3, Some(600.0)));
        let off = parse("[records]\nper_tick = false\n", "r").unwrap();
        assert!(!off.records.per_tick);
        for (text, says) in [
            (
                "[records]\nmax_mb = 0\n",
                "r.toml: records.max_mb = 0: must be a finite number greater than 0",
            ),
            ("[records]\nmax_mb = nan\n", "records.max_mb = NaN: must be"),
            (
                "[records]\nkeep = -1\n",
                "r.toml: records.keep = -1: must be a whole number from 0",
            ),
            (
                "[records]\nmax_age_s = -5\n",
                "records.max_age_s = -5: must be",
            ),
            (
                "[records]\nper_tick = false\nmax_mb = 5\n",
                "records.per_tick = false: turns the per-tick records off",
            ),
            ("[records]\nmax_gb = 5\n", "records.max_gb: unknown key"),
        ] {
            let e = err(text);
            assert!(e.contains(says), "{text}: {e}");
        }
    }
}
