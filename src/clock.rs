//! The run's clocks: wall time scaled to simulated time in real time, the world's own time
//! in lockstep, and the stamps every thread of a run puts on what it samples.
use std::time::{Duration, Instant};

/// One instant of a run, as every thread of the run counts it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stamp {
    /// Simulated seconds since the run started.
    pub sim_s: f64,
    /// The stamp put on poses: wall-clock ns since the run started in real time,
    /// simulated ns in lockstep, so that ages are deterministic there.
    pub ns: u64,
}

/// Where the current time comes from.
pub trait Clock {
    fn now(&self) -> Stamp;
}

/// Real time: wall clock scaled to simulated time.
#[derive(Debug, Clone, Copy)]
pub struct RunClock {
    pub start: Instant,
    pub time_scale: f64,
    /// Control period in simulated seconds.
    pub period_s: f64,
}

impl RunClock {
    pub fn sim_time(&self, at: Instant) -> f64 {
        at.saturating_duration_since(self.start).as_secs_f64() * self.time_scale
    }
    pub fn period_wall(&self) -> Duration {
        Duration::from_secs_f64(self.period_s / self.time_scale)
    }
    /// Wall-clock instant of tick `k`.
    pub fn tick_at(&self, k: u64) -> Instant {
        self.start + self.period_wall().mul_f64(k as f64)
    }
    /// Tick `k` as `Stamp::ns` counts it: ns since the run started.
    pub fn tick_ns(&self, k: u64) -> u64 {
        self.tick_at(k)
            .saturating_duration_since(self.start)
            .as_nanos() as u64
            + RUN_NS_ORIGIN
    }
}

impl Clock for RunClock {
    fn now(&self) -> Stamp {
        let at = Instant::now();
        Stamp {
            sim_s: self.sim_time(at),
            ns: at.saturating_duration_since(self.start).as_nanos() as u64 + RUN_NS_ORIGIN,
        }
    }
}

/// `Stamp::ns` of the run's start. The priming sample, taken before the run's clock starts,
/// is stamped 0, so it is always older than anything sampled in tick 0.
pub const RUN_NS_ORIGIN: u64 = 1;

/// Lockstep: the time is the world's, as the last `World,step` reply gave it.
#[derive(Debug, Clone, Copy)]
pub struct StepClock {
    pub sim_s: f64,
}

impl Clock for StepClock {
    fn now(&self) -> Stamp {
        Stamp {
            sim_s: self.sim_s,
            ns: (self.sim_s * 1e9).round() as u64,
        }
    }
}
