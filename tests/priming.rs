//! Regression: the priming sample before the threads start must not eat the first ticks.
//!
//! It samples every worker one after the other on the main thread; with a 10 ms message
//! gap that takes 10 ms per follower. When the run's clock started before it, the ticks it
//! took were skipped: a 256-follower chain lost its first 26 ticks.
mod common;

use common::*;

#[test]
fn priming_sample_does_not_eat_the_first_ticks() {
    let dir = tempfile::tempdir().unwrap();
    // 20 followers at a 10 ms gap: priming takes about 200 ms, two periods.
    let (out, _) = run_to_end(
        dir.path(),
        "gap.toml",
        &format!(
            "[simulator]\nbase_port = 0\nmin_message_gap_ms = 10\n[run]\nduration_s = 1\n{}",
            chain_rovers(20, None)
        ),
    );
    for name in ["Rover", "Follower10", "Follower20"] {
        let (h, rows) = read_csv(&out.join("records").join(format!("{name}.csv")));
        let first: f64 = rows[0][col(&h, "time")].parse().unwrap();
        // The first tick is at 0; one period is 0.1 s.
        assert!(first < 0.1, "{name}: first tick at {first} s");
    }
}
