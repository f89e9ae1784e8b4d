//! `convoy bench fleet` as a real process: one convoy alone, then several in one service,
//! JSON out, the figures from the convoys' own summaries, the targets judged on them.
mod common;

use common::*;

#[test]
fn bench_fleet_runs_one_convoy_then_many_and_reports_the_ratio() {
    let out = convoy()
        .args([
            "bench",
            "fleet",
            "--convoys",
            "3",
            "--followers",
            "2",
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
    for (phase, convoys) in [("one", 1), ("many", 3)] {
        let p = &v[phase];
        assert_eq!(p["convoys"], convoys, "{p}");
        // One second at 100 ms: about ten commands to each follower of each convoy.
        let commands = p["commands"].as_u64().unwrap();
        assert!(commands >= 2 * convoys * 8, "{p}");
        let ages = p["last_age_p99_ms"].as_array().unwrap();
        assert_eq!(ages.len() as u64, convoys, "{p}");
        assert!(ages.iter().all(|a| a.as_f64().unwrap() > 0.0), "{p}");
        assert!(p["threads"].as_u64().unwrap() > 3 * convoys, "{p}");
    }
    let worst = |p: &str| {
        v[p]["last_age_p99_ms"]
            .as_array()
            .unwrap()
            .iter()
            .map(|a| a.as_f64().unwrap())
            .fold(0.0, f64::max)
    };
    let ratio = v["age_ratio"].as_f64().unwrap();
    assert!((ratio - worst("many") / worst("one")).abs() < 1e-9, "{v}");
    let targets: Vec<&str> = v["targets"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["target"].as_str().unwrap())
        .collect();
    assert_eq!(targets.len(), 2, "{targets:?}");
    assert!(
        targets[0].contains("under 1 % deadline misses"),
        "{targets:?}"
    );
}

#[test]
fn bench_fleet_refuses_bad_counts() {
    for (flag, value, says) in [
        ("--convoys", "0", "--convoys 0: must be from 1 to 64"),
        (
            "--followers",
            "300",
            "--followers 300: must be from 1 to 256",
        ),
        ("--duration", "-1", "--duration must be > 0"),
    ] {
        let o = convoy()
            .args(["bench", "fleet", flag, value])
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(2), "{flag} {value}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(says), "{flag} {value}: {err}");
    }
}
