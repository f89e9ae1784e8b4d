//! Episodes run four at a time in SIMD lanes give, bit for bit, what each gives alone: on
//! a pair, a chain of 8, perturbed plants with GPS noise, and a scripted Leader. And jobs
//! that cannot share lanes (the seed law, mixed scenarios) still get their own results.
use std::path::Path;

use convoy::config::{self, Config};
use convoy::tune::{
    lanes_can_share, run_batch, run_episode, run_episodes, EpisodeResult, Plant, LANES,
};

fn load(name: &str) -> Config {
    config::load(
        &Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("config")
            .join(name),
    )
    .unwrap()
}

fn jobs(cfg: &Config, seeds: &[u64], plant: impl Fn(u64) -> Plant) -> Vec<(Config, Plant)> {
    seeds
        .iter()
        .map(|&s| {
            let mut c = cfg.clone();
            c.run.seed = s;
            (c, plant(s))
        })
        .collect()
}

/// Exactly equal, every figure; and the lanes really differ from one another.
fn assert_same(batch: &[EpisodeResult], alone: &[EpisodeResult]) {
    assert_eq!(batch.len(), alone.len());
    for (b, a) in batch.iter().zip(alone) {
        assert_eq!(b.seed, a.seed);
        assert_eq!(b.followers.len(), a.followers.len());
        for (fb, fa) in b.followers.iter().zip(&a.followers) {
            assert_eq!(fb, fa, "seed {}", b.seed);
            assert!(fb.ticks > 0);
        }
    }
    let rms: Vec<u64> = batch
        .iter()
        .map(|r| r.followers[0].spacing_rms.to_bits())
        .collect();
    assert!(
        rms.windows(2).any(|w| w[0] != w[1]),
        "lanes all alike: {rms:?}"
    );
}

fn check(jobs: &[(Config, Plant)]) {
    assert!(lanes_can_share(jobs), "these jobs must run in lanes");
    let alone: Vec<EpisodeResult> = jobs.iter().map(|(c, p)| run_episode(c, p)).collect();
    assert_same(&run_batch(jobs), &alone);
}

#[test]
fn a_pair_four_at_a_time_is_each_pair_alone() {
    let mut cfg = load("pair.toml");
    cfg.run.duration_s = Some(30.0);
    check(&jobs(&cfg, &[1, 2, 3, 4], |_| Plant::default()));
    // Fewer jobs than lanes.
    check(&jobs(&cfg, &[7, 8], |_| Plant::default()));
}

#[test]
fn a_chain_of_eight_four_at_a_time() {
    let mut cfg = load("convoy.toml");
    let chain = config::parse(
        "[simulator]\nbase_port = 0\n[convoy]\nfollowers = 8\n",
        "inline",
    )
    .unwrap();
    cfg.topology = chain.topology;
    cfg.run.duration_s = Some(20.0);
    check(&jobs(&cfg, &[11, 12, 13, 14], |_| Plant::default()));
}

#[test]
fn perturbed_plants_and_noisy_gps_in_lanes() {
    let mut cfg = load("pair.toml");
    cfg.run.duration_s = Some(30.0);
    // Dead times of 0.1 to 0.2 s: the lanes' commands take effect at different steps.
    let jobs = jobs(&cfg, &[21, 22, 23, 24], convoy::tune::perturb::plant);
    let dead: Vec<f64> = jobs
        .iter()
        .map(|(_, p)| p.params.unwrap().dead_time_s)
        .collect();
    assert!(dead.windows(2).any(|w| w[0] != w[1]), "{dead:?}");
    check(&jobs);
}

#[test]
fn a_scripted_leader_in_lanes() {
    let mut cfg = load("pair.toml");
    let base = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/pair.toml");
    cfg.scenario = Some(config::load_scenario("zigzag", Some(&base)).unwrap());
    cfg.run.duration_s = Some(30.0);
    check(&jobs(&cfg, &[31, 32, 33, 34], |_| Plant::default()));
}

#[test]
fn jobs_that_cannot_share_lanes_run_alone() {
    let mut seed_law = load("seed-pair.toml");
    seed_law.run.duration_s = Some(10.0);
    let mut pair = load("pair.toml");
    pair.run.duration_s = Some(10.0);
    let mut mixed = jobs(&seed_law, &[1, 2], |_| Plant::default());
    mixed.extend(jobs(&pair, &[3, 4, 5, 6, 7, 8, 9], |_| Plant::default()));
    let alone: Vec<EpisodeResult> = mixed.iter().map(|(c, p)| run_episode(c, p)).collect();
    assert!(!lanes_can_share(&mixed[..2]), "the seed law has no lanes");
    assert!(
        !lanes_can_share(&mixed[1..3]),
        "two laws cannot share lanes"
    );
    let all = run_episodes(&mixed);
    assert_eq!(all, alone);
    const { assert!(LANES >= 2) };
}
