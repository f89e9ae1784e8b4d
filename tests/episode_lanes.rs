//! Episodes run side by side in SIMD lanes give, bit for bit, what each gives alone: on
//! a pair (a few and a full batch), a chain of 8, the perturbed world (every rover of every
//! lane on its own plant, noisy GPS and compasses, a jittered Leader GPS), and scripted
//! Leaders; rovers in lanes match rovers alone step by step under brakes and odd
//! plants. And jobs that cannot share lanes (the seed law, two laws) still get their own
//! results.
use std::path::Path;

use convoy::config::{self, Config, WorldSpread};
use convoy::plant::RoverParams;
use convoy::real::{Real, Wide};
use convoy::sim::leader::spread_drive;
use convoy::sim::plants::rover_plant;
use convoy::sim::rover::{DiffDrive, RoverState, Wheels};
use convoy::tune::{lanes_can_share, run_batch, run_episode, run_episodes, EpisodeResult, LANES};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn load(name: &str) -> Config {
    config::load(
        &Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("config")
            .join(name),
    )
    .unwrap()
}

fn jobs(cfg: &Config, seeds: &[u64]) -> Vec<Config> {
    seeds
        .iter()
        .map(|&s| {
            let mut c = cfg.clone();
            c.run.seed = s;
            c
        })
        .collect()
}

/// Exactly equal, every figure; and the lanes really differ from one another.
fn assert_same(batch: &[EpisodeResult], alone: &[EpisodeResult]) {
    assert_eq!(batch.len(), alone.len());
    for (b, a) in batch.iter().zip(alone) {
        assert_eq!(b.seed, a.seed);
        assert_eq!(b.contacts, a.contacts, "seed {}", b.seed);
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

fn check(jobs: &[Config]) {
    assert!(lanes_can_share(jobs), "these jobs must run in lanes");
    let alone: Vec<EpisodeResult> = jobs.iter().map(run_episode).collect();
    assert_same(&run_batch(jobs), &alone);
}

#[test]
fn a_few_pairs_in_lanes_are_each_pair_alone() {
    let mut cfg = load("pair.toml");
    cfg.run.duration_s = Some(30.0);
    check(&jobs(&cfg, &[1, 2, 3, 4]));
    // Fewer jobs than lanes.
    check(&jobs(&cfg, &[7, 8]));
}

#[test]
fn a_full_batch_is_each_pair_alone() {
    let mut cfg = load("pair.toml");
    cfg.run.duration_s = Some(20.0);
    let seeds: Vec<u64> = (100..100 + LANES as u64).collect();
    // Every lane its own episode: every SIMD block carries distinct data.
    check(&jobs(&cfg, &seeds));
    // And through run_episodes, which cuts a longer list into batches of LANES.
    let seeds: Vec<u64> = (200..200 + 2 * LANES as u64 + 3).collect();
    let many = jobs(&cfg, &seeds);
    assert!(lanes_can_share(&many[..LANES]));
    let alone: Vec<EpisodeResult> = many.iter().map(run_episode).collect();
    assert_same(&run_episodes(&many), &alone);
}

/// Rovers in lanes against rovers alone, step by step, with what the episodes never do:
/// brakes, several commands in one instant, out-of-range powers, and lanes whose dead time,
/// dead band, brake, yaw limit and blend speed differ.
#[test]
fn rovers_in_lanes_with_brakes_and_plants_of_their_own() {
    type W = Wide<4>;
    for seed in 0..6u64 {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let params: Vec<RoverParams> = (0..W::LANES)
            .map(|_| RoverParams {
                dead_time_s: [0.0, 0.02, 0.1, 0.13, 0.5, 1.3][rng.gen_range(0..6)],
                power_deadband: rng.gen_range(0.0..20.0),
                brake_decel: rng.gen_range(0.0..20.0),
                max_yaw_dps: rng.gen_range(-5.0..200.0),
                yaw_blend_speed: rng.gen_range(0.0..3.0),
                ..RoverParams::UNITY
            })
            .collect();
        let start = RoverState {
            heading_deg: 350.0,
            ..RoverState::default()
        };
        let mut lanes = DiffDrive::<W>::with_lanes(&params, RoverState::lanes(&[start]));
        let mut alone: Vec<DiffDrive> = params.iter().map(|p| DiffDrive::new(*p, start)).collect();
        for step in 0..1500u32 {
            let t = f64::from(step) * 0.02;
            let commands = if rng.gen_bool(0.3) {
                rng.gen_range(1..4)
            } else {
                0
            };
            for _ in 0..commands {
                let v: Vec<(f64, f64, f64)> = (0..W::LANES)
                    .map(|_| {
                        let brake = if rng.gen_bool(0.1) {
                            rng.gen_range(-10.0..150.0)
                        } else {
                            0.0
                        };
                        (
                            rng.gen_range(-130.0..130.0),
                            rng.gen_range(-130.0..130.0),
                            brake,
                        )
                    })
                    .collect();
                lanes.command(
                    t,
                    Wheels {
                        left: W::from_fn(|i| v[i].0),
                        right: W::from_fn(|i| v[i].1),
                        brake: W::from_fn(|i| v[i].2),
                    },
                );
                for (a, &(left, right, brake)) in alone.iter_mut().zip(&v) {
                    a.command(t, Wheels { left, right, brake });
                }
            }
            lanes.step(t, 0.02);
            for (i, a) in alone.iter_mut().enumerate() {
                a.step(t, 0.02);
                let (l, s) = (lanes.state.lane(i), a.state);
                let bits = |r: RoverState| {
                    [r.x, r.z, r.heading_deg, r.speed, r.yaw_rate_dps].map(f64::to_bits)
                };
                assert_eq!(
                    bits(l),
                    bits(s),
                    "seed {seed} step {step} lane {i}: {l:?} vs {s:?}"
                );
            }
        }
        assert!(alone.iter().any(|a| a.state.speed != 0.0));
    }
}

#[test]
fn a_chain_of_eight_in_lanes() {
    let mut cfg = load("convoy.toml");
    let chain = config::parse(
        "[simulator]\nbase_port = 0\n[convoy]\nfollowers = 8\n",
        "inline",
    )
    .unwrap();
    cfg.topology = chain.topology;
    cfg.run.duration_s = Some(20.0);
    check(&jobs(&cfg, &[11, 12, 13, 14]));
}

#[test]
fn the_perturbed_world_in_lanes() {
    let mut cfg = load("convoy.toml");
    cfg.simulator.world = WorldSpread::PERTURBED;
    cfg.run.duration_s = Some(30.0);
    let seeds = [21, 22, 23, 24];
    // Dead times of 0.1 to 0.2 s, per rover and per lane: commands take effect at
    // different steps in every lane and down the chain.
    let dead = |seed: u64, rover: usize| {
        rover_plant(&RoverParams::UNITY, &cfg.simulator.world, seed, rover).dead_time_s
    };
    let lanes: Vec<f64> = seeds.iter().map(|&s| dead(s, 1)).collect();
    assert!(lanes.windows(2).all(|w| w[0] != w[1]), "{lanes:?}");
    let chain: Vec<f64> = (1..cfg.topology.rovers.len())
        .map(|r| dead(21, r))
        .collect();
    assert!(chain.windows(2).all(|w| w[0] != w[1]), "{chain:?}");
    check(&jobs(&cfg, &seeds));
    // Each sensor alone: the Leader's GPS refreshes at different steps in each lane.
    for keys in ["leader_gps_jitter_s = 0.04", "compass_noise_sd_deg = 0.5"] {
        let mut c = load("pair.toml");
        c.simulator.world = config::parse(&format!("[simulator]\n{keys}\n"), "t")
            .unwrap()
            .simulator
            .world;
        c.run.duration_s = Some(30.0);
        check(&jobs(&c, &[41, 42, 43, 44, 45]));
    }
}

#[test]
fn leaders_of_their_own_in_lanes() {
    // `eval --leader-spread`: every lane's Leader on a drive of its own, random or scripted.
    let mut cfg = load("convoy.toml");
    cfg.run.duration_s = Some(30.0);
    let spread = |cfg: &Config, seeds: &[u64]| -> Vec<Config> {
        jobs(cfg, seeds)
            .into_iter()
            .map(|mut c| {
                c.leader = spread_drive(&cfg.leader, 0.5, c.run.seed);
                c
            })
            .collect()
    };
    let random = spread(&cfg, &[51, 52, 53, 54, 55]);
    assert!(random.windows(2).all(|w| w[0].leader != w[1].leader));
    check(&random);
    let base = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/pair.toml");
    cfg.scenario = Some(config::load_scenario("sinusoid", Some(&base)).unwrap());
    check(&spread(&cfg, &[56, 57, 58]));
    // A Leader GPS of another rate is another world: those run alone.
    let mut other = spread(&cfg, &[59, 60]);
    other[1].leader.gps_hz = 5.0;
    assert!(!lanes_can_share(&other));
}

#[test]
fn a_scripted_leader_in_lanes() {
    let mut cfg = load("pair.toml");
    let base = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/pair.toml");
    cfg.scenario = Some(config::load_scenario("zigzag", Some(&base)).unwrap());
    cfg.run.duration_s = Some(30.0);
    check(&jobs(&cfg, &[31, 32, 33, 34]));
    // Plexe's tests have no jitter: their lanes differ only in the perturbed world.
    cfg.simulator.world = WorldSpread::PERTURBED;
    for name in ["sinusoid", "emergency-stop"] {
        cfg.scenario = Some(config::load_scenario(name, Some(&base)).unwrap());
        cfg.run.duration_s = Some(40.0);
        check(&jobs(&cfg, &[31, 32, 33, 34]));
    }
}

/// A chain told to keep 1.75 units from GPS point to GPS point, less than a rover's length:
/// the followers run into one another (the safety filter, which would stop that, is off),
/// and the lanes still match the episodes alone.
#[test]
fn a_chain_that_collides_in_lanes() {
    let mut cfg = load("convoy.toml");
    cfg.safety.enabled = false;
    cfg.band.too_close = 1.0;
    cfg.band.too_far = 2.5;
    cfg.run.duration_s = Some(30.0);
    let jobs = jobs(&cfg, &(41..41 + LANES as u64).collect::<Vec<_>>());
    let alone: Vec<EpisodeResult> = jobs.iter().map(run_episode).collect();
    let touched = alone.iter().filter(|r| r.contacts > 0).count();
    assert!(
        touched * 2 >= alone.len(),
        "only {touched} of {} episodes touched",
        alone.len()
    );
    let counts: Vec<u64> = alone.iter().map(|r| r.contacts).collect();
    assert!(counts.windows(2).any(|w| w[0] != w[1]), "{counts:?}");
    eprintln!("contacts per episode: {counts:?}");
    check(&jobs);
}

#[test]
fn jobs_that_cannot_share_lanes_run_alone() {
    let mut seed_law = load("seed-pair.toml");
    seed_law.run.duration_s = Some(10.0);
    let mut pair = load("pair.toml");
    pair.run.duration_s = Some(10.0);
    // The first batch mixes the laws and runs one by one; the second is all predictive and
    // shares lanes: both come back in the jobs' order, each with its own result.
    let mut mixed = jobs(&seed_law, &[1, 2]);
    let seeds: Vec<u64> = (3..3 + LANES as u64 + 4).collect();
    mixed.extend(jobs(&pair, &seeds));
    let alone: Vec<EpisodeResult> = mixed.iter().map(run_episode).collect();
    assert!(!lanes_can_share(&mixed[..2]), "the seed law has no lanes");
    assert!(
        !lanes_can_share(&mixed[1..3]),
        "two laws cannot share lanes"
    );
    assert!(!lanes_can_share(&mixed[..LANES]));
    assert!(lanes_can_share(&mixed[LANES..]));
    let all = run_episodes(&mixed);
    assert_eq!(all, alone);
    const { assert!(LANES >= 2) };
}
