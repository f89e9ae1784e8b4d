//! `convoy bench episodes --json`: both laws of the built-in pair, one core and all cores,
//! in lanes where the law has them, with figures that are consistent with each other (the speed itself is for the bench to
//! print, not for a test to judge).
mod common;

use common::*;

#[test]
fn bench_episodes_reports_both_laws_on_one_and_all_cores() {
    let o = convoy()
        .args(["bench", "episodes", "--seconds", "0.3", "--json"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rows: Vec<serde_json::Value> = serde_json::from_slice(&o.stdout).unwrap();
    let laws: Vec<&str> = rows.iter().map(|r| r["law"].as_str().unwrap()).collect();
    assert_eq!(laws, ["predictive", "predictive", "seed", "seed"]);
    for r in &rows {
        let f = |k: &str| r[k].as_f64().unwrap();
        assert!(f("episodes") >= 1.0, "{r}");
        assert_eq!(f("followers"), 1.0);
        // 60 s episodes: the real-time factor is 60 episodes a second, the time per
        // episode its inverse.
        let eps = f("episodes") / f("wall_s");
        assert!((f("episodes_per_s") - eps).abs() < 1e-6 * eps, "{r}");
        assert!(
            (f("real_time_factor") - 60.0 * eps).abs() < 1e-6 * eps,
            "{r}"
        );
        assert!((f("us_per_episode") * eps - 1e6).abs() < 1e-3, "{r}");
    }
    // One core, then all of them, for each law.
    assert_eq!(rows[0]["threads"], 1);
    assert_eq!(rows[2]["threads"], 1);
    let all = rows[1]["threads"].as_u64().unwrap();
    assert!(all >= 1);
    assert_eq!(rows[3]["threads"].as_u64(), Some(all));
    // The predictive law runs in SIMD lanes, the seed law one episode at a time; the
    // episodes counted are whole batches.
    let lanes = rows[0]["lanes"].as_u64().unwrap();
    assert!(lanes >= 2, "{}", rows[0]);
    assert_eq!(rows[0]["episodes"].as_u64().unwrap() % lanes, 0);
    assert_eq!(rows[2]["lanes"].as_u64(), Some(1));
    // Every row says what it ran on: the speed of the lanes depends on the SIMD level.
    for r in &rows {
        let m = &r["machine"];
        assert!(!m["cpu_model"].as_str().unwrap().is_empty(), "{r}");
        assert!(
            m["simd_built"].as_str().unwrap().starts_with("x86-64"),
            "{r}"
        );
        let built = m["simd_built_features"].as_array().unwrap();
        let cpu = m["simd_cpu_features"].as_array().unwrap();
        assert!(built.iter().all(|f| cpu.contains(f)), "{r}");
    }
    // And the table says it in its first line.
    let o = convoy()
        .args(["bench", "episodes", "--seconds", "0.05"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let table = String::from_utf8_lossy(&o.stdout);
    let first = table.lines().next().unwrap_or("");
    assert!(
        first.starts_with("CPU: ") && first.contains("built for x86-64"),
        "{table}"
    );
}
