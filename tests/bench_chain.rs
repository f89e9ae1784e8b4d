//! `convoy bench chain` as a real process: both modes side by side, JSON out, figures from real runs.
mod common;

use common::*;

#[test]
fn bench_chain_runs_both_modes_and_reports_ratios() {
    let out = convoy()
        .args([
            "bench",
            "chain",
            "--followers",
            "2",
            "--gap-ms",
            "0",
            "--duration",
            "1",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let cases = v["cases"].as_array().unwrap();
    let modes: Vec<&str> = cases.iter().map(|c| c["mode"].as_str().unwrap()).collect();
    assert_eq!(modes, ["threaded", "sequential"]);
    for c in cases {
        assert_eq!(c["followers"], 2);
        // One second at 100 ms: about ten commands to each of the two followers.
        let commands = c["commands"].as_u64().unwrap();
        assert!((10..=30).contains(&commands), "{c}");
        assert!(c["command_interval_p50_ms"].as_f64().unwrap() > 0.0, "{c}");
        assert!(c["peak_rss_mb"].as_f64().unwrap() > 1.0, "{c}");
        assert!(c["cpu_s"].as_f64().unwrap() > 0.0, "{c}");
    }
    let ratios = v["ratios"].as_array().unwrap();
    assert_eq!(ratios.len(), 1);
    assert!(ratios[0]["command_interval_p99"].as_f64().unwrap() > 0.0);
}

#[test]
fn bench_chain_rejects_bad_flags() {
    for args in [
        &["--followers", "0"][..],
        &["--gap-ms", "-1"],
        &["--modes", "fibers"],
        &["--duration", "nan"],
    ] {
        let out = convoy()
            .args(["bench", "chain"])
            .args(args)
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{args:?}");
    }
}
