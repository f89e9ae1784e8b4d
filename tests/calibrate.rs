//! `convoy calibrate`: broken records are skipped with a warning, the JSON parses, a real
//! record replays within the targets, each scene's rover model beats the other's on the
//! records it was not fitted on, and our Leader's statistics match the records'.
mod common;

use std::path::{Path, PathBuf};

use common::*;
use convoy::calibrate::{self, leader_stats, replay, report};
use convoy::config::LeaderConfig;
use convoy::plant::RoverParams;

const FIXTURES: &str = "tests/fixtures/calibrate";

/// The shared Unity records of the pair scene, beside the repository (CI lays `shared/`
/// next to the clone).
fn shared_records() -> PathBuf {
    shared("master")
}

/// One folder of the shared Unity records (`master`: the pair scene; `convoy`: the
/// 4-follower one).
fn shared(folder: &str) -> PathBuf {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/unity-records")
        .join(folder);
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
    // Given as PATHS, the records are one set on the pair's rover. The fixtures' names end
    // in no run number, so no fit trains on them: held out, with the three targets on them
    // (and none on a second check: no record with 0.1 < delta_time <= 0.25).
    assert_eq!(v["sets"][0]["name"], "records");
    assert_eq!(v["sets"][0]["rover"], "unity");
    assert_eq!(v["files"][0]["role"], "held_out");
    let targets = v["targets"].as_array().unwrap();
    assert_eq!(targets.len(), 3, "{targets:?}");
    assert!(targets.iter().all(|t| t["records"] == "held_out"));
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

/// The replay errors of `convoy calibrate PATH --rover NAME --json` on a scene's held-out
/// (even-numbered, delta_time <= 0.1) records: 1-s position, 1-s heading, 5-s position.
fn held_out(folder: &str, rover: &str) -> [f64; 3] {
    let out = convoy()
        .arg("calibrate")
        .arg(shared(folder))
        .args(["--rover", rover, "--json"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let e = &v["sets"][0]["held_out"];
    assert!(e["starts"].as_u64().unwrap() > 1000, "{e}");
    [
        "position_1s_median",
        "heading_1s_median_deg",
        "position_5s_median",
    ]
    .map(|k| e[k].as_f64().unwrap())
}

/// Each scene's rovers are their own: on the records neither preset was fitted on, the
/// convoy scene's preset predicts the convoy follower better than the pair's rover does
/// on all three medians, and the pair's rover the pair follower better than the convoy's.
#[test]
fn each_scene_is_predicted_best_by_its_own_rover_preset() {
    let convoy_own = held_out("convoy", "unity-convoy");
    let convoy_other = held_out("convoy", "unity");
    let pair_own = held_out("master", "unity");
    let pair_other = held_out("master", "unity-convoy");
    for i in 0..3 {
        assert!(
            convoy_own[i] < convoy_other[i],
            "convoy: {convoy_own:?} vs {convoy_other:?}"
        );
        assert!(
            pair_own[i] < pair_other[i],
            "pair: {pair_own:?} vs {pair_other:?}"
        );
    }
    // The pair scene's preset meets the targets on its held-out records.
    assert!(
        pair_own[0] <= report::TARGET_POSITION_1S
            && pair_own[1] <= report::TARGET_HEADING_1S_DEG
            && pair_own[2] <= report::TARGET_POSITION_5S,
        "{pair_own:?}"
    );
}

/// With no PATHS, both scenes' sets are reported, each with its own rover and targets.
#[test]
fn both_scenes_by_default_each_alone_with_set() {
    let out = convoy().args(["calibrate", "--json"]).output().unwrap();
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let sets: Vec<(&str, &str)> = v["sets"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| (s["name"].as_str().unwrap(), s["rover"].as_str().unwrap()))
        .collect();
    assert_eq!(sets, [("pair", "unity"), ("convoy", "unity-convoy")]);
    // Held out and check for the convoy, three targets each.
    let convoy_targets = v["targets"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|t| t["set"] == "convoy")
        .count();
    assert_eq!(convoy_targets, 6);
    let out = convoy()
        .args(["calibrate", "--set", "convoy", "--json"])
        .output()
        .unwrap();
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["sets"].as_array().unwrap().len(), 1);
    assert!(v["files"]
        .as_array()
        .unwrap()
        .iter()
        .all(|f| f["set"] == "convoy"));
    for (args, says) in [
        (&["calibrate", "--set", "moon"][..], "--set \"moon\""),
        (&["calibrate", "--set", "pair", "x.csv"][..], "not both"),
        (
            &["calibrate", "x.csv", "--rover", "fast"][..],
            "--rover \"fast\"",
        ),
        (
            &["calibrate", "--fit", "--from", "slow"][..],
            "--from \"slow\"",
        ),
    ] {
        let out = convoy().args(args).output().unwrap();
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(says), "{args:?}: {err}");
    }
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
