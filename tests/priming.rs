//! Regression: the priming sample before the threads start must not eat the first ticks.
//!
//! It samples every worker one after the other on the main thread; with a 10 ms message
//! gap that takes 10 ms per follower. When the run's clock started before it, the ticks it
//! took were skipped: a 256-follower chain lost its first 26 ticks. And the sample itself
//! must not feed a speed estimate: it is stamped 0, however long it took.
mod common;

use common::*;

#[test]
fn priming_sample_does_not_eat_the_first_ticks() {
    let dir = tempfile::tempdir().unwrap();
    // 48 followers at a 10 ms gap: priming takes about 0.5 s, five periods.
    let (out, _) = run_to_end(
        dir.path(),
        "gap.toml",
        &format!(
            "[simulator]\nbase_port = 0\nmin_message_gap_ms = 10\n[run]\nduration_s = 1\n{}",
            chain_rovers(48, None)
        ),
    );
    for name in ["Rover", "Follower24", "Follower48"] {
        let (h, rows) = read_csv(&out.join("records").join(format!("{name}.csv")));
        let first: f64 = rows[0][col(&h, "time")].parse().unwrap();
        // The first tick is at 0; one period is 0.1 s.
        assert!(first < 0.1, "{name}: first tick at {first} s");
    }
    // No speed is taken across the priming: the Leader's speed on the board stays within
    // what it can drive (3.335 u/s at most; it was tens of u/s on the first tick).
    let (h, rows) = read_csv(&out.join("records").join("Rover.csv"));
    let fastest = rows
        .iter()
        .filter_map(|r| r[col(&h, "leader_speed")].parse::<f64>().ok())
        .fold(0.0, f64::max);
    assert!(fastest < 5.0, "leader speed {fastest} u/s on the board");
}
