//! The chain of 8 through config/rocks.toml's field with its intruder crossing, in the
//! perturbed world: seeds where the Leader, steering round rocks, drove into the intruder's
//! lane just ahead of it and stopped there (it was run into: `eval ... --seeds 10001..11000`
//! had 15 such episodes of its 17 with a contact) now end with no contact at all, and the
//! Leader never stands in the intruder's way.
use std::path::Path;

use convoy::config;
use convoy::tune::episode::run_episode;
use convoy::tune::perturb::perturbed;

#[test]
fn the_leader_keeps_out_of_the_crossing_intruders_way() {
    let base =
        config::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("config/rocks.toml")).unwrap();
    assert_eq!(
        base.scene.intruders.len(),
        1,
        "the config's crossing intruder"
    );
    // 10044: the Leader, stopped 2.1 units off the intruder's line, hit at 30.1 s; 10368:
    // entered the lane 6 units ahead of it and braked, hit at 28.4 s.
    for seed in [10044, 10368] {
        let mut cfg = perturbed(&base);
        cfg.run.seed = seed;
        let r = run_episode(&cfg);
        assert_eq!(r.contacts, 0, "seed {seed}: {} contacts", r.contacts);
        assert_eq!(r.rock_contacts, 0, "seed {seed}: rock contacts");
        assert!(
            r.min_pair_distance > 3.0,
            "seed {seed}: two rovers came {:.2} apart",
            r.min_pair_distance
        );
    }
}
