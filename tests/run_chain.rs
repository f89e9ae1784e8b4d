//! `convoy run` as a real process over real sockets: a chain of 3 for 60 s simulated at time scale 20.
mod common;

use common::*;

fn run_chain(threading: &str, seconds: u32) -> (tempfile::TempDir, String) {
    let dir = tempfile::tempdir().unwrap();
    let (_, output) = run_to_end(
        dir.path(),
        "chain.toml",
        &format!(
            "[simulator]\nbase_port = 0\ntime_scale = 20\n[daemon]\nthreading = \"{threading}\"\n[run]\nduration_s = {seconds}\nseed = 7\n{}",
            chain_rovers(3, None)
        ),
    );
    let stdout = String::from_utf8_lossy(&output.stdout).to_string();
    (dir, stdout)
}

#[test]
fn chain_of_three_for_sixty_seconds() {
    let (dir, stdout) = run_chain("threaded", 60);
    let out = dir.path().join("out");
    let expected_rows = 600.0;
    for name in ["Rover", "Follower2", "Follower3"] {
        let (h, rows) = read_csv(&out.join("records").join(format!("{name}.csv")));
        let n = rows.len() as f64;
        assert!(
            (n - expected_rows).abs() <= 0.05 * expected_rows,
            "{name}: {n} rows, expected {expected_rows} within 5 %"
        );
        // Every numeric column parses as a finite number, except what a tick stopped by
        // the watchdog could not know (NaN); such a tick commands (0, 0).
        let t = col(&h, "time");
        let d = col(&h, "distance");
        let l = col(&h, "left_wheel_velocity");
        let w = col(&h, "watchdog");
        for r in &rows {
            assert!(r[t].parse::<f64>().unwrap().is_finite());
            let left: i32 = r[l].parse().unwrap();
            assert!((-100..=100).contains(&left));
            if r[w].is_empty() {
                assert!(r[d].parse::<f64>().unwrap().is_finite());
            } else {
                assert_eq!(left, 0, "{r:?}");
            }
        }
        assert!(
            stdout.contains(name),
            "summary table lacks {name}:\n{stdout}"
        );
    }
    let (h, rows) = read_csv(&out.join("summary.csv"));
    assert_eq!(rows.len(), 3);
    let rover = &rows[0];
    assert_eq!(rover[col(&h, "rover")], "Rover");
    assert_eq!(rover[col(&h, "leader")], "Leader");
    let in_band: f64 = rover[col(&h, "in_band_pct")].parse().unwrap();
    assert!(
        in_band >= 50.0,
        "first follower in band {in_band} %:\n{stdout}"
    );
    for r in &rows {
        let sum: f64 = ["in_band_pct", "too_far_pct", "too_close_pct"]
            .iter()
            .map(|c| r[col(&h, c)].parse::<f64>().unwrap())
            .sum();
        assert!((sum - 100.0).abs() < 1e-6, "{r:?}");
    }
}

#[test]
fn sequential_baseline_runs_on_one_thread() {
    let (dir, _) = run_chain("sequential", 10);
    let (_, rows) = read_csv(&dir.path().join("out/summary.csv"));
    assert_eq!(rows.len(), 3);
    let (_, ticks) = read_csv(&dir.path().join("out/records/Follower3.csv"));
    assert!((95..=105).contains(&ticks.len()), "{} rows", ticks.len());
}
