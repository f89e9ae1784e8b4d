//! `convoy calibrate`: broken records are skipped with a warning, the JSON parses, a real
//! record replays within the targets, and our Leader's statistics match the records'.
mod common;

use std::path::{Path, PathBuf};

use common::*;
use convoy::calibrate::{self, leader_stats, replay, report};
use convoy::config::LeaderConfig;
use convoy::plant::RoverParams;

const FIXTURES: &str = "tests/fixtures/calibrate";

/// The shared Unity records, beside the repository (CI lays `shared/` next to the clone).
fn shared_records() -> PathBuf {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/unity-records/master");
    assert!(
        p.is_dir(),
        "the Unity records are missing: expected {} (shared/ beside the repository)",
        p.display()
    );
    p
}

#[test]
fn broken_records_are_skipped_with_a_warning_naming_the_file() {
    let out = convoy()
        .args(["calibrate", FIXTURES, "--json"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let err = String::from_utf8_lossy(&out.stderr);
    for name in [
        "empty.csv",
        "leader-gps-stuck.csv",
        "follower-gps-stuck.csv",
    ] {
        assert!(
            err.lines()
                .any(|l| l.contains(name) && l.contains("broken")),
            "no warning for {name}: {err}"
        );
    }
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("--json is JSON");
    let skipped: Vec<&str> = v["skipped"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["file"].as_str().unwrap())
        .collect();
    assert_eq!(skipped.len(), 3, "{skipped:?}");
    assert!(skipped.iter().any(|f| f.ends_with("leader-gps-stuck.csv")));
    assert!(skipped
        .iter()
        .any(|f| f.ends_with("follower-gps-stuck.csv")));
    let files: Vec<&str> = v["files"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["file"].as_str().unwrap())
        .collect();
    assert_eq!(
        files,
        [
            "simulation-record-3-105-bad-row.csv",
            "simulation-record-3-107-head.csv"
        ]
    );
    // The bad row of 3-105 was skipped, not fatal; every figure is a number.
    assert_eq!(v["files"][0]["rows"], 119);
    assert!(v["fast"]["position_1s_median"].as_f64().unwrap() > 0.0);
    assert!(v["targets"].as_array().unwrap().len() == 3);
    assert!(v["leader"].as_array().is_some());
}

#[test]
fn text_report_and_unreadable_paths() {
    let out = convoy().args(["calibrate", FIXTURES]).output().unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("position_1s_median"), "{text}");
    assert!(text.contains("speed_median"), "{text}");
    let out = convoy()
        .args(["calibrate", "/nonexistent/records"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("/nonexistent/records"), "{err}");
    let dir = tempfile::tempdir().unwrap();
    let out = convoy().arg("calibrate").arg(dir.path()).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no usable record"));
}

/// Regression for the real tick times: one real record, replayed through the fitted model,
/// meets the median targets.
#[test]
fn a_real_record_replays_within_the_targets() {
    let path = shared_records().join("simulation-record-3-107.csv");
    let rec = calibrate::Record::load(&path).unwrap();
    let prepared = calibrate::Prepared::new(rec);
    let errs = replay::replay(&prepared, &RoverParams::UNITY, 1);
    let s = replay::ErrorSummary::of(&errs);
    assert!(s.starts > 400, "{s:?}");
    assert!(s.position_1s_median <= 0.15, "{s:?}");
    assert!(s.heading_1s_median_deg <= 2.0, "{s:?}");
    assert!(s.position_5s_median <= 1.0, "{s:?}");
}

#[test]
fn our_leader_matches_the_records_within_ten_percent() {
    let (prepared, skipped) = calibrate::load_all(&[shared_records()]).unwrap();
    assert!(skipped.len() >= 4, "the broken runs must be skipped");
    let (records, period) = report::record_leader_stats(&prepared);
    let records = records.expect("records with delta_time <= 0.1");
    let ours = leader_stats::simulated(
        &LeaderConfig::default(),
        report::LEADER_RUNS,
        report::LEADER_RUN_S,
        period,
    )
    .unwrap();
    let rows = report::compare_leaders(&records, &ours);
    let outside: Vec<_> = rows.iter().filter(|r| !r.within_tolerance).collect();
    assert!(outside.is_empty(), "{outside:#?}");
}
