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

use parking_lot::Mutex;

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
    /// The followers the run started with, in the topology's order.
    pub followers: Vec<Arc<FollowerMetrics>>,
    /// Followers that joined while it ran (`convoy serve`'s join), in the order they
    /// joined: reported with the others from their join on.
    pub joined: Mutex<Vec<Arc<FollowerMetrics>>>,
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
            joined: Mutex::default(),
        }
    }

    /// A follower that joined: reported from now on.
    pub fn add(&self, m: Arc<FollowerMetrics>) {
        self.joined.lock().push(m);
    }

    /// Every follower driven in this run so far (those that left too): the ones it
    /// started with, then the joiners.
    pub fn all(&self) -> Vec<Arc<FollowerMetrics>> {
        let mut all = self.followers.clone();
        all.extend(self.joined.lock().iter().cloned());
        all
    }

    pub fn snapshots(&self) -> Vec<FollowerSnapshot> {
        self.all().iter().map(|m| m.snapshot()).collect()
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
