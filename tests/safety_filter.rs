//! The safety filter in the daemon and the episodes: its columns in a lockstep run's
//! records; two siblings driving at the same spot kept apart; and episodes in SIMD lanes
//! that agree, bit for bit, with episodes alone while the filter is at work.
mod common;

use common::{col, read_csv, run_to_end};
use convoy::config;
use convoy::tune::{run_batch, run_episode, EpisodeResult, LANES};

/// The case: `A follows Leader; B follows Leader` drive into the same spot.
const SIBLINGS: &str =
    "[simulator]\nbase_port = 0\nlockstep = true\n[run]\nduration_s = 30\nseed = 1\n\
[[rover]]\nname = \"Leader\"\n[[rover]]\nname = \"A\"\nfollows = \"Leader\"\n\
[[rover]]\nname = \"B\"\nfollows = \"Leader\"\n";

#[test]
fn a_lockstep_run_records_the_filter_and_keeps_siblings_apart() {
    let dir = tempfile::tempdir().unwrap();
    let (out, _) = run_to_end(dir.path(), "siblings.toml", SIBLINGS);
    let mut active = 0;
    for rover in ["A", "B"] {
        let (h, rows) = read_csv(&out.join("records").join(format!("{rover}.csv")));
        let (avoid, ttc) = (col(&h, "avoid"), col(&h, "ttc"));
        assert!(!rows.is_empty());
        for r in &rows {
            assert!(
                ["none", "slowing", "steering", "stopped"].contains(&r[avoid].as_str()),
                "{rover}: avoid = {:?}",
                r[avoid]
            );
            assert!(
                r[ttc].is_empty() || r[ttc].parse::<f64>().is_ok_and(|t| t >= 0.0),
                "{rover}: ttc = {:?}",
                r[ttc]
            );
            active += usize::from(r[avoid] != "none");
        }
    }
    assert!(
        active > 0,
        "two siblings at one spot and the filter never acted"
    );
    let (h, rows) = read_csv(&out.join("summary.csv"));
    for r in &rows {
        assert_eq!(r[col(&h, "contacts")], "0", "{}", r[col(&h, "rover")]);
    }
    // Without the filter the same run has them touch: the check above is not empty.
    let off = format!("{SIBLINGS}[safety]\nenabled = false\n");
    let cfg = config::parse(&off, "off").unwrap();
    assert!(run_episode(&cfg).contacts > 0);
}

/// A chain told to keep less than a rover's length: the filter is at work on most ticks,
/// and lanes still match episodes alone (the same filter on each lane's own rovers).
#[test]
fn lanes_agree_with_episodes_alone_while_the_filter_acts() {
    let mut cfg =
        config::load(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/convoy.toml"))
            .unwrap();
    cfg.band.too_close = 1.0;
    cfg.band.too_far = 2.5;
    cfg.run.duration_s = Some(12.0);
    let jobs: Vec<_> = (41..41 + LANES as u64)
        .map(|s| {
            let mut c = cfg.clone();
            c.run.seed = s;
            c
        })
        .collect();
    let alone: Vec<EpisodeResult> = jobs.iter().map(run_episode).collect();
    assert_eq!(run_batch(&jobs), alone);
    let avoid: u64 = alone
        .iter()
        .flat_map(|r| &r.followers)
        .map(|f| f.avoid_ticks)
        .sum();
    assert!(avoid > 0, "{alone:?}");
    let contacts: Vec<u64> = alone.iter().map(|r| r.contacts).collect();
    eprintln!("avoidance ticks {avoid}, contacts per episode {contacts:?}");
}
