//! Where a tuning episode's time goes: the world's physics, the Supervisors' ticks, the set-up.
//!
//! `cargo bench --bench episode`. "world 60 s" steps the pair's World 3000 times with a
//! command every 5 steps, as an episode does, and nothing else ("two worlds" does two of
//! them interleaved, to see whether one step waits on its own chain of dependencies, which
//! interleaving would hide); "episode 60 s" is a whole
//! in-process episode (`convoy::tune::run_episode`) of each law; "episode set-up" one of
//! 0.1 s, which is almost only the construction of the Supervisors, the board and the World.
use std::hint::black_box;

use convoy::config::{self, Config, LawConfig, RoverId};
use convoy::control::PredictiveGains;
use convoy::sim::{World, PHYSICS_STEP_S};
use convoy::tune::{run_episode, Plant};
use criterion::{criterion_group, criterion_main, Criterion};

fn pair(law: LawConfig, duration_s: f64) -> Config {
    let mut cfg = config::default_config();
    cfg.control.law = law;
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
    c.bench_function("two worlds 60 s, interleaved", |b| {
        b.iter(|| {
            let mut w = [World::new(&cfg), World::new(&cfg)];
            for x in w.iter_mut() {
                x.start_leader();
            }
            for k in 0..3000u32 {
                for x in w.iter_mut() {
                    if k % 5 == 0 {
                        let turn = f64::from(k % 40) - 20.0;
                        x.set_power(RoverId(1), 60.0 + turn, 60.0 - turn);
                    }
                    x.step(PHYSICS_STEP_S);
                }
            }
            black_box((w[0].state(RoverId(1)), w[1].state(RoverId(1))))
        })
    });
    for (name, law) in [
        ("predictive", predictive),
        ("seed", config::default_config().control.law),
    ] {
        let long = pair(law, 60.0);
        c.bench_function(&format!("episode 60 s, {name} law"), |b| {
            b.iter(|| black_box(run_episode(black_box(&long), &Plant::default())))
        });
    }
    let short = pair(predictive, 0.1);
    c.bench_function("episode set-up", |b| {
        b.iter(|| black_box(run_episode(black_box(&short), &Plant::default())))
    });
}

criterion_group!(episode, benches);
criterion_main!(episode);
