//! A sequential chain longer than one link timeout is slow, as the original convoy was,
//! but every follower is still driven: the tail is not cut off by a deadline for the whole
//! pass (it used to be, from about 17 followers at Unity's 10 ms message gap).
mod common;

use common::*;

#[test]
fn the_tail_of_a_long_sequential_chain_is_driven() {
    let dir = tempfile::tempdir().unwrap();
    // 3 messages of 10 ms per follower: a pass over 24 followers takes about 0.75 s, three
    // times the 250 ms link timeout set here.
    let (out, _) = run_to_end(
        dir.path(),
        "seq.toml",
        &format!(
            "[simulator]\nbase_port = 0\nmin_message_gap_ms = 10\n[daemon]\nthreading = \"sequential\"\nio_timeout_ms = 250\n[run]\nduration_s = 4\n{}",
            chain_rovers(24, None)
        ),
    );
    for name in ["Rover", "Follower12", "Follower24"] {
        let (h, rows) = read_csv(&out.join("records").join(format!("{name}.csv")));
        let w = col(&h, "watchdog");
        let controlled = rows.iter().filter(|r| r[w].is_empty()).count();
        assert!(
            controlled >= 2,
            "{name}: {controlled} controlled ticks of {}",
            rows.len()
        );
        // And it really is sequential: a pass takes several periods, so each follower gets
        // far fewer than the 40 ticks of 4 s that threads would give it.
        assert!(rows.len() <= 15, "{name}: {} ticks in 4 s", rows.len());
    }
}
