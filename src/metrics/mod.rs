//! What the daemon measures about itself: per-follower histograms and counters, rendered
//! for the run summary, as Prometheus text and as JSON.
//!
//! - [`latency`]: an HDR histogram of durations.
//! - [`follower`]: one follower's figures, written by its Supervisor once a tick.
//! - [`Registry`]: every follower of a run, for the endpoint and the summary.
//! - [`exposition`]: Prometheus text and `/status` JSON.
//! - [`http`]: the endpoint, `[daemon] metrics_addr`.
pub mod exposition;
pub mod follower;
pub mod http;
pub mod latency;

use std::sync::Arc;
use std::time::Instant;

pub use follower::{CommandTiming, FollowerMetrics, FollowerSnapshot, DEADLINE_PERIODS};
pub use latency::{Latency, Quantiles};

use crate::config::{Config, RoverId, Threading};

/// The followers of one run and what the run is, for whoever reports on it.
#[derive(Debug)]
pub struct Registry {
    pub started: Instant,
    pub period_s: f64,
    pub threading: Threading,
    pub lockstep: bool,
    pub followers: Vec<Arc<FollowerMetrics>>,
}

impl Registry {
    /// One follower's metrics for every follower of the topology, in its order; the
    /// daemon hands each to its Supervisor.
    pub fn new(cfg: &Config) -> Self {
        let period_ns = period_on_run_clock_ns(cfg);
        let followers = cfg
            .topology
            .followers()
            .map(|spec| {
                let leader = spec.follows.unwrap_or(RoverId::LEADER);
                let leader = &cfg.topology.get(leader).name;
                Arc::new(FollowerMetrics::new(&spec.name, leader, period_ns))
            })
            .collect();
        Self {
            started: Instant::now(),
            period_s: cfg.control.period_s,
            threading: cfg.daemon.threading,
            lockstep: cfg.simulator.lockstep,
            followers,
        }
    }

    pub fn snapshots(&self) -> Vec<FollowerSnapshot> {
        self.followers.iter().map(|m| m.snapshot()).collect()
    }
}

/// One control period as the run clock counts it: wall ns in real time (scaled), simulated ns in lockstep.
pub fn period_on_run_clock_ns(cfg: &Config) -> u64 {
    let s = if cfg.simulator.lockstep {
        cfg.control.period_s
    } else {
        cfg.control.period_s / cfg.simulator.time_scale
    };
    (s * 1e9).round() as u64
}
