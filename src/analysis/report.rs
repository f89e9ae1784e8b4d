//! Statistics across runs: per position in the chain (1 = first follower), the count, mean,
//! std, min, quartiles and max of the in-band / too-far / too-close shares (the original
//! report's Figures 3 and 4), and the spacing-error RMS with its ratio from position i to
//! i+1 (string stability: ratios <= 1 mean disturbances do not grow down the chain).
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Serialize;

use super::run::{depths, read_records};
use super::AnalysisError;
use crate::record::read_summary;
use crate::stats::{cell, Describe};

/// One follower of one run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FollowerFigures {
    pub rover: String,
    pub leader: String,
    pub depth: usize,
    pub in_band_pct: f64,
    pub too_far_pct: f64,
    pub too_close_pct: f64,
    /// sqrt(mean((distance - optimal)^2)) over its records; `None` without records.
    pub spacing_rms: Option<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunFigures {
    pub source: PathBuf,
    pub followers: Vec<FollowerFigures>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Position {
    pub depth: usize,
    /// The followers seen at this position, over all runs.
    pub followers: Vec<String>,
    pub in_band_pct: Describe,
    pub too_far_pct: Describe,
    pub too_close_pct: Describe,
    pub spacing_rms: Option<Describe>,
}

/// Spacing-error RMS from one position to the next.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Stability {
    pub from_depth: usize,
    pub to_depth: usize,
    pub mean_rms_from: f64,
    pub mean_rms_to: f64,
    /// `mean_rms_to / mean_rms_from`.
    pub ratio: f64,
    /// Each follower's RMS over its own leader's, per run.
    pub per_run_ratio: Describe,
    pub stable: bool,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    pub runs: usize,
    pub positions: Vec<Position>,
    pub string_stability: Vec<Stability>,
    /// Every ratio of means <= 1; `None` when there is no pair of positions with records.
    pub string_stable: Option<bool>,
    pub per_run: Vec<RunFigures>,
}

/// Where a summary and its records are, for a run directory or a summary file.
fn locate(input: &Path) -> (PathBuf, PathBuf) {
    if input.is_dir() {
        (input.join("summary.csv"), input.join("records"))
    } else {
        let dir = input.parent().unwrap_or(Path::new("."));
        (input.to_path_buf(), dir.join("records"))
    }
}

/// Spacing-error RMS of one follower's records.
pub fn spacing_rms(path: &Path) -> Result<Option<f64>, AnalysisError> {
    let ticks = read_records(path)?;
    if ticks.is_empty() {
        return Ok(None);
    }
    let mean_sq = ticks.iter().map(|t| t.deviation().powi(2)).sum::<f64>() / ticks.len() as f64;
    Ok(Some(mean_sq.sqrt()))
}

/// The figures of one run; a missing records directory only leaves the RMS out.
pub fn read_run(input: &Path) -> Result<RunFigures, AnalysisError> {
    let (summary_path, records) = locate(input);
    let summary = read_summary(&summary_path)?;
    let pairs: Vec<(String, String)> = summary
        .iter()
        .map(|s| (s.rover.clone(), s.leader.clone()))
        .collect();
    let (_, depth) = depths(&pairs, &summary_path)?;
    let mut followers = Vec::with_capacity(summary.len());
    for s in summary {
        let file = records.join(format!("{}.csv", s.rover));
        let spacing_rms = if file.exists() {
            spacing_rms(&file)?
        } else {
            None
        };
        followers.push(FollowerFigures {
            depth: depth.get(&s.rover).copied().unwrap_or(1),
            rover: s.rover,
            leader: s.leader,
            in_band_pct: s.in_band_pct,
            too_far_pct: s.too_far_pct,
            too_close_pct: s.too_close_pct,
            spacing_rms,
        });
    }
    Ok(RunFigures {
        source: input.to_path_buf(),
        followers,
    })
}

/// Builds the report over runs already read.
pub fn build(runs: Vec<RunFigures>) -> Report {
    let mut by_depth: BTreeMap<usize, Vec<&FollowerFigures>> = BTreeMap::new();
    for f in runs.iter().flat_map(|r| r.followers.iter()) {
        by_depth.entry(f.depth).or_default().push(f);
    }
    let describe = |fs: &[&FollowerFigures], get: fn(&FollowerFigures) -> f64| {
        let v: Vec<f64> = fs.iter().map(|f| get(f)).collect();
        Describe::of(&v)
    };
    let mut positions = Vec::new();
    for (depth, fs) in &by_depth {
        let mut names: Vec<String> = fs.iter().map(|f| f.rover.clone()).collect();
        names.sort();
        names.dedup();
        let rms: Vec<f64> = fs.iter().filter_map(|f| f.spacing_rms).collect();
        // Every group has at least one follower, so these are Some.
        let (Some(in_band_pct), Some(too_far_pct), Some(too_close_pct)) = (
            describe(fs, |f| f.in_band_pct),
            describe(fs, |f| f.too_far_pct),
            describe(fs, |f| f.too_close_pct),
        ) else {
            continue;
        };
        positions.push(Position {
            depth: *depth,
            followers: names,
            in_band_pct,
            too_far_pct,
            too_close_pct,
            spacing_rms: Describe::of(&rms),
        });
    }

    let mut string_stability = Vec::new();
    for pair in positions.windows(2) {
        let (a, b) = (&pair[0], &pair[1]);
        let (Some(ra), Some(rb)) = (a.spacing_rms, b.spacing_rms) else {
            continue;
        };
        if b.depth != a.depth + 1 || ra.mean <= 0.0 {
            continue;
        }
        let mut ratios = Vec::new();
        for run in &runs {
            for f in run.followers.iter().filter(|f| f.depth == b.depth) {
                let parent = run.followers.iter().find(|p| p.rover == f.leader);
                if let (Some(rf), Some(rp)) = (f.spacing_rms, parent.and_then(|p| p.spacing_rms)) {
                    if rp > 0.0 {
                        ratios.push(rf / rp);
                    }
                }
            }
        }
        let Some(per_run_ratio) = Describe::of(&ratios) else {
            continue;
        };
        let ratio = rb.mean / ra.mean;
        string_stability.push(Stability {
            from_depth: a.depth,
            to_depth: b.depth,
            mean_rms_from: ra.mean,
            mean_rms_to: rb.mean,
            ratio,
            per_run_ratio,
            stable: ratio <= 1.0,
        });
    }
    let string_stable =
        (!string_stability.is_empty()).then(|| string_stability.iter().all(|s| s.stable));
    Report {
        runs: runs.len(),
        positions,
        string_stability,
        string_stable,
        per_run: runs,
    }
}

/// Reads every input (a run directory or a summary file) and builds the report.
pub fn from_inputs(inputs: &[PathBuf]) -> Result<Report, AnalysisError> {
    if inputs.is_empty() {
        return Err(AnalysisError::Usage(
            "report: give at least one run directory or summary.csv".into(),
        ));
    }
    let runs = inputs
        .iter()
        .map(|p| read_run(p))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(build(runs))
}

fn describe_row(label: &str, d: &Describe) -> String {
    format!(
        "  {label:<16} {:>5} {:>8.2} {} {:>8.2} {:>8.2} {:>8.2} {:>8.2} {:>8.2}\n",
        d.count,
        d.mean,
        cell(d.std, 8, 2),
        d.min,
        d.p25,
        d.p50,
        d.p75,
        d.max
    )
}

/// The report as a printed table.
pub fn table(r: &Report) -> String {
    let mut s = format!("{} run(s)\n", r.runs);
    for p in &r.positions {
        s.push_str(&format!(
            "\nposition {} in the chain ({})\n",
            p.depth,
            p.followers.join(", ")
        ));
        s.push_str(&format!(
            "  {:<16} {:>5} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8}\n",
            "", "count", "mean", "std", "min", "25%", "50%", "75%", "max"
        ));
        s.push_str(&describe_row("in band %", &p.in_band_pct));
        s.push_str(&describe_row("too far %", &p.too_far_pct));
        s.push_str(&describe_row("too close %", &p.too_close_pct));
        match &p.spacing_rms {
            Some(d) => s.push_str(&describe_row("spacing RMS", d)),
            None => s.push_str("  spacing RMS      (no records)\n"),
        }
    }
    if !r.string_stability.is_empty() {
        s.push_str(
            "\nstring stability: spacing-error RMS of position i+1 over position i (<= 1: disturbances do not grow)\n",
        );
        s.push_str(&format!(
            "  {:>4} {:>4} {:>9} {:>9} {:>7}   {:>9} {:>7} {:>7}\n",
            "from", "to", "RMS from", "RMS to", "ratio", "per run: mean", "min", "max"
        ));
        for st in &r.string_stability {
            s.push_str(&format!(
                "  {:>4} {:>4} {:>9.3} {:>9.3} {:>7.3}   {:>13.3} {:>7.3} {:>7.3}\n",
                st.from_depth,
                st.to_depth,
                st.mean_rms_from,
                st.mean_rms_to,
                st.ratio,
                st.per_run_ratio.mean,
                st.per_run_ratio.min,
                st.per_run_ratio.max
            ));
        }
    }
    match r.string_stable {
        Some(true) => s.push_str("string stable: yes (every ratio <= 1)\n"),
        Some(false) => s.push_str("string stable: no (some ratio > 1)\n"),
        None => {}
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn f(rover: &str, leader: &str, depth: usize, rms: f64) -> FollowerFigures {
        FollowerFigures {
            rover: rover.into(),
            leader: leader.into(),
            depth,
            in_band_pct: 50.0 + rms,
            too_far_pct: 50.0 - rms,
            too_close_pct: 0.0,
            spacing_rms: Some(rms),
        }
    }

    #[test]
    fn ratios_follow_each_follower_to_its_leader() {
        let runs = vec![
            RunFigures {
                source: "a".into(),
                followers: vec![f("Rover", "Leader", 1, 1.0), f("F2", "Rover", 2, 2.0)],
            },
            RunFigures {
                source: "b".into(),
                followers: vec![f("Rover", "Leader", 1, 2.0), f("F2", "Rover", 2, 1.0)],
            },
        ];
        let r = build(runs);
        assert_eq!(r.positions.len(), 2);
        assert_eq!(r.positions[0].in_band_pct.count, 2);
        let st = &r.string_stability[0];
        assert_eq!((st.from_depth, st.to_depth), (1, 2));
        assert!((st.ratio - 1.0).abs() < 1e-12);
        assert!((st.per_run_ratio.mean - 1.25).abs() < 1e-12);
        assert_eq!(r.string_stable, Some(true));
        let text = table(&r);
        assert!(text.contains("position 2 in the chain (F2)"), "{text}");
    }
}
