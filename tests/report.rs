//! `convoy report` over real run directories made by `convoy run` (three seeds), checked
//! against figures computed here from the same summary and record files.
mod common;

use std::path::{Path, PathBuf};

use common::*;

fn run(dir: &Path, seed: u64) -> PathBuf {
    let cfg = write(
        dir,
        &format!("chain{seed}.toml"),
        &format!(
            "[simulator]\nbase_port = 0\ntime_scale = 40\n[run]\nduration_s = 20\nseed = {seed}\n{}",
            chain_rovers(3, None)
        ),
    );
    let out = dir.join(format!("run{seed}"));
    let o = convoy()
        .arg("run")
        .arg(&cfg)
        .arg("--out")
        .arg(&out)
        .arg("--no-replay")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    out
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

/// sqrt(mean((distance - optimal)^2)) of one follower's records.
fn rms(dir: &Path, rover: &str) -> f64 {
    let (h, rows) = read_csv(&dir.join("records").join(format!("{rover}.csv")));
    let (d, o) = (col(&h, "distance"), col(&h, "optimal_follower_distance"));
    let w = col(&h, "watchdog");
    // Ticks the watchdog stopped have no distance; the report leaves them out.
    let sq: Vec<f64> = rows
        .iter()
        .filter(|r| r[w].is_empty())
        .map(|r| (r[d].parse::<f64>().unwrap() - r[o].parse::<f64>().unwrap()).powi(2))
        .collect();
    mean(&sq).sqrt()
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * a.abs().max(1.0)
}

#[test]
fn report_over_three_runs_matches_the_files() {
    let dir = tempfile::tempdir().unwrap();
    let runs: Vec<PathBuf> = (1..=3).map(|s| run(dir.path(), s)).collect();
    let o = convoy()
        .arg("report")
        .args(&runs)
        .arg("--json")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(r["runs"], 3);
    let positions = r["positions"].as_array().unwrap();
    assert_eq!(positions.len(), 3, "{r}");
    let names = ["Rover", "Follower2", "Follower3"];
    let mut mean_rms = Vec::new();
    for (depth, (p, name)) in positions.iter().zip(names).enumerate() {
        assert_eq!(p["depth"], depth + 1);
        assert_eq!(p["followers"][0], name);
        for metric in ["in_band_pct", "too_far_pct", "too_close_pct"] {
            let values: Vec<f64> = runs
                .iter()
                .map(|d| {
                    let (h, rows) = read_csv(&d.join("summary.csv"));
                    let row = rows.iter().find(|r| r[col(&h, "rover")] == name).unwrap();
                    row[col(&h, metric)].parse().unwrap()
                })
                .collect();
            let d = &p[metric];
            assert_eq!(d["count"], 3);
            assert!(
                close(d["mean"].as_f64().unwrap(), mean(&values)),
                "{name} {metric}: {d}"
            );
            let lo = values.iter().copied().fold(f64::MAX, f64::min);
            let hi = values.iter().copied().fold(f64::MIN, f64::max);
            // serde_json parses floats to within one ulp, hence close() rather than ==.
            assert!(
                close(d["min"].as_f64().unwrap(), lo),
                "{name} {metric}: {d}"
            );
            assert!(
                close(d["max"].as_f64().unwrap(), hi),
                "{name} {metric}: {d}"
            );
        }
        let rmss: Vec<f64> = runs.iter().map(|d| rms(d, name)).collect();
        let got = p["spacing_rms"]["mean"].as_f64().unwrap();
        assert!(
            close(got, mean(&rmss)),
            "{name}: RMS {got} vs {}",
            mean(&rmss)
        );
        mean_rms.push(mean(&rmss));
    }
    let st = r["string_stability"].as_array().unwrap();
    assert_eq!(st.len(), 2);
    for (i, s) in st.iter().enumerate() {
        let ratio = s["ratio"].as_f64().unwrap();
        assert!(close(ratio, mean_rms[i + 1] / mean_rms[i]), "{s}");
        assert_eq!(s["stable"].as_bool(), Some(ratio <= 1.0));
    }

    // convoy replay on a directory written with --no-replay.
    assert!(!runs[1].join("replay.html").exists());
    let o = convoy().arg("replay").arg(&runs[1]).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in ["replay.html", "paths.svg", "deviation.svg"] {
        assert!(runs[1].join(f).is_file(), "convoy replay wrote no {f}");
    }

    // The printed table, and a summary file given instead of its directory.
    let o = convoy()
        .arg("report")
        .arg(runs[0].join("summary.csv"))
        .output()
        .unwrap();
    assert!(o.status.success());
    let text = String::from_utf8_lossy(&o.stdout);
    for want in [
        "1 run(s)",
        "position 3 in the chain (Follower3)",
        "spacing RMS",
        "string stability",
    ] {
        assert!(text.contains(want), "no {want:?} in:\n{text}");
    }
}

#[test]
fn report_and_replay_refuse_bad_input_with_exit_two() {
    let dir = tempfile::tempdir().unwrap();
    let o = convoy()
        .args(["report", "/nonexistent/run"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("/nonexistent/run"));
    let bad = write(dir.path(), "summary.csv", "rover,leader\nRover,Leader\n");
    let o = convoy().arg("report").arg(&bad).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("no column `in_band_pct`"));
    let o = convoy().arg("replay").arg(dir.path()).output().unwrap();
    assert_eq!(
        o.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let o = convoy().args(["report"]).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
}

/// A run stopped before its followers recorded anything is still a successful run.
#[test]
fn a_run_too_short_to_record_still_exits_zero() {
    let dir = tempfile::tempdir().unwrap();
    let (out, o) = run_to_end(
        dir.path(),
        "short.toml",
        &format!(
            "[simulator]\nbase_port = 0\ntime_scale = 20\n[run]\nduration_s = 0.05\n{}",
            chain_rovers(2, None)
        ),
    );
    assert!(out.join("summary.csv").is_file());
    // With any tick recorded the views are there; with none, the warning says why.
    let views = out.join("replay.html").is_file();
    let warned = String::from_utf8_lossy(&o.stderr).contains("no replay or plots");
    assert!(views || warned, "{}", String::from_utf8_lossy(&o.stderr));
}
