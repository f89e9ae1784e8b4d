//! Where a tuning episode's time goes: the world's physics, the Supervisors' ticks, the set-up.
//!
//! `cargo bench --bench episode`. "world 60 s" steps the pair's World 3000 times with a
//! command every 5 steps, as an episode does, and nothing else; "world 60 s in lanes" does
//! the same for a World of `LANES` episodes side by side (divide by `LANES` for one);
//! "episode 60 s" is a whole in-process episode (`convoy::tune::run_episode`) of each law,
//! "episodes 60 s in lanes" `LANES` predictive ones at once (`run_batch`, as `eval`, `tune`
//! and `bench episodes` run them); "episode set-up" one of 0.1 s, which is almost only the
//! construction of the Supervisors, the board and the World.
use std::hint::black_box;

use convoy::config::{self, Config, RoverId};
use convoy::control::{LawConfig, PredictiveGains, SeedGains};
use convoy::plant::RoverParams;
use convoy::real::Real;
use convoy::sim::{World, PHYSICS_STEP_S};
use convoy::tune::episode::BatchLanes;
use convoy::tune::{run_batch, run_episode, LANES};
use criterion::{criterion_group, criterion_main, Criterion};

fn pair(law: LawConfig, duration_s: f64) -> Config {
    let mut cfg = config::pair(law);
    cfg.run.duration_s = Some(duration_s);
    cfg
}

fn benches(c: &mut Criterion) {
    let predictive = LawConfig::Predictive(PredictiveGains::default());
    let cfg = pair(predictive, 60.0);
    c.bench_function("world 60 s", |b| {
        b.iter(|| {
            let mut w = World::new(&cfg);
            w.start_leader();
            for k in 0..3000u32 {
                if k % 5 == 0 {
                    let turn = f64::from(k % 40) - 20.0;
                    w.set_power(RoverId(1), 60.0 + turn, 60.0 - turn);
                }
                w.step(PHYSICS_STEP_S);
            }
            black_box(w.state(RoverId(1)))
        })
    });
    let cfgs: Vec<Config> = (0..LANES as u64)
        .map(|seed| {
            let mut c = cfg.clone();
            c.run.seed = seed;
            c
        })
        .collect();
    c.bench_function("world 60 s in lanes", |b| {
        b.iter(|| {
            let refs: Vec<&Config> = cfgs.iter().collect();
            let mut w = World::<BatchLanes>::lanes(&refs, &[RoverParams::UNITY]);
            w.start_leader();
            for k in 0..3000u32 {
                if k % 5 == 0 {
                    let turn = BatchLanes::splat(f64::from(k % 40) - 20.0);
                    let base = BatchLanes::splat(60.0);
                    w.set_power(RoverId(1), base + turn, base - turn);
                }
                w.step(PHYSICS_STEP_S);
            }
            black_box(w.state(RoverId(1)).x.lane(0))
        })
    });
    c.bench_function("episodes 60 s in lanes, predictive law", |b| {
        b.iter(|| black_box(run_batch(black_box(&cfgs))))
    });
    for (name, law) in [
        ("predictive", predictive),
        ("seed", LawConfig::Seed(SeedGains::default())),
    ] {
        let long = pair(law, 60.0);
        c.bench_function(&format!("episode 60 s, {name} law"), |b| {
            b.iter(|| black_box(run_episode(black_box(&long))))
        });
    }
    let short = pair(predictive, 0.1);
    c.bench_function("episode set-up", |b| {
        b.iter(|| black_box(run_episode(black_box(&short))))
    });
}

criterion_group!(episode, benches);
criterion_main!(episode);
