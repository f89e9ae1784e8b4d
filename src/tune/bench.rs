//! `convoy bench episodes`: how fast the in-process episodes run, on one core and on all.
use std::time::{Duration, Instant};

use rayon::prelude::*;
use serde::Serialize;

use super::episode::{run_batch, LANES};
use crate::bench::machine::{self, Machine};
use crate::bench::resources::{own_cpu_s, thread_cpu_s};
use crate::config::Config;

#[derive(Debug, Clone, Serialize)]
pub struct EpisodeBench {
    /// The control law the Supervisors ran (`seed` or `predictive`).
    pub law: &'static str,
    pub followers: usize,
    /// Episodes stepped side by side per thread (1 for a law without lanes).
    pub lanes: usize,
    pub episode_s: f64,
    pub threads: usize,
    pub episodes: u64,
    pub wall_s: f64,
    pub episodes_per_s: f64,
    /// Simulated seconds per wall second.
    pub real_time_factor: f64,
    /// Wall time of one episode, microseconds (for all cores: wall time / episodes).
    pub us_per_episode: f64,
    /// CPU time of one episode, microseconds: of the measuring thread on one core, of the
    /// whole process on all. On a shared machine this is the steadier figure: wall time
    /// also counts the moments another process had the core.
    pub cpu_us_per_episode: f64,
    /// The CPU, and the SIMD level this binary was built for and the CPU has: the speed
    /// of the lanes depends on both.
    pub machine: Machine,
}

/// Runs 60 s episodes of `cfg` for at least `min_wall`, on one thread, then on all; each
/// thread runs them [`LANES`] at a time where the law allows (`run_batch`), as `eval` and
/// `tune` do.
pub fn bench_episodes(cfg: &Config, min_wall: Duration) -> Vec<EpisodeBench> {
    let mut cfg = cfg.clone();
    cfg.run.duration_s = Some(60.0);
    let followers = cfg.topology.rovers.len() - 1;
    let jobs = |first: u64| -> Vec<Config> {
        (first..first + LANES as u64)
            .map(|seed| {
                let mut c = cfg.clone();
                c.run.seed = seed;
                c
            })
            .collect()
    };
    let lanes = if super::episode::lanes_can_share(&jobs(0)) {
        LANES
    } else {
        1
    };
    // One batch of LANES episodes; keep the optimiser from dropping the work.
    let batch = |first: u64| {
        std::hint::black_box(run_batch(&jobs(first)));
    };
    // Warm up.
    batch(0);
    let per_batch = LANES as u64;
    let here = machine::this();
    let report = |threads: usize, episodes: u64, wall: Duration, cpu_s: f64| {
        let wall_s = wall.as_secs_f64();
        let eps = episodes as f64 / wall_s;
        EpisodeBench {
            law: cfg.control.law.name(),
            followers,
            lanes,
            episode_s: 60.0,
            threads,
            episodes,
            wall_s,
            episodes_per_s: eps,
            real_time_factor: eps * 60.0,
            us_per_episode: 1e6 / eps,
            cpu_us_per_episode: 1e6 * cpu_s / episodes.max(1) as f64,
            machine: here.clone(),
        }
    };
    let mut out = Vec::new();
    let (start, cpu0) = (Instant::now(), thread_cpu_s());
    let mut n = 0u64;
    while start.elapsed() < min_wall {
        batch(n);
        n += per_batch;
    }
    out.push(report(1, n, start.elapsed(), thread_cpu_s() - cpu0));

    let threads = rayon::current_num_threads();
    let round = (n.max(per_batch) * threads as u64).div_ceil(per_batch);
    let (start, cpu0) = (Instant::now(), own_cpu_s());
    let mut total = 0u64;
    while start.elapsed() < min_wall {
        (0..round)
            .into_par_iter()
            .for_each(|k| batch(total + k * per_batch));
        total += round * per_batch;
    }
    out.push(report(threads, total, start.elapsed(), own_cpu_s() - cpu0));
    out
}

pub fn table(rows: &[EpisodeBench]) -> String {
    let mut s = rows
        .first()
        .map_or_else(String::new, |r| format!("{}\n", r.machine.line()));
    s += &format!(
        "{:<11} {:<8} {:>5} {:>9} {:>9} {:>9} {:>14} {:>14} {:>12} {:>12}\n",
        "law",
        "threads",
        "lanes",
        "followers",
        "episodes",
        "wall s",
        "episodes/s",
        "real-time x",
        "us/episode",
        "cpu us/ep"
    );
    for r in rows {
        s.push_str(&format!(
            "{:<11} {:<8} {:>5} {:>9} {:>9} {:>9.2} {:>14.0} {:>14.0} {:>12.1} {:>12.1}\n",
            r.law,
            r.threads,
            r.lanes,
            r.followers,
            r.episodes,
            r.wall_s,
            r.episodes_per_s,
            r.real_time_factor,
            r.us_per_episode,
            r.cpu_us_per_episode
        ));
    }
    s
}
