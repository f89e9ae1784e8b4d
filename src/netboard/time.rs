//! The time every host of a convoy agrees on: the Unix clock (each host's, kept in step by
//! NTP or PTP), mapped onto this host's run clock, whose stamps count from its own start.
//!
//! Clocks are not assumed to agree: each sender's offset is measured from its poses'
//! flight times (offset.rs) and its stamps moved into this host's clock where the two
//! disagree by more than a network's delay could; Zenoh's HLC is not used.
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use crate::clock::RUN_NS_ORIGIN;

/// This host's run clock against the Unix clock.
#[derive(Debug, Clone, Copy)]
pub struct TimeBase {
    /// The run clock's start (`RunClock::start`).
    pub start: Instant,
    /// The Unix time of `start`, ns.
    pub start_unix_ns: u64,
    /// One reading of both clocks, to convert any instant.
    base: Instant,
    base_unix_ns: u64,
}

fn unix_now_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

impl TimeBase {
    /// A start at least `lead` from now, on a multiple of `period` of the Unix clock: every
    /// host that does the same ticks at the same instants (as far as their clocks agree),
    /// so a follower's tick finds its leader's pose of the same tick, as on one host.
    pub fn aligned(period: Duration, lead: Duration) -> Self {
        let base = Instant::now();
        let base_unix_ns = unix_now_ns();
        let p = period.as_nanos().max(1) as u64;
        let earliest = base_unix_ns + lead.as_nanos() as u64;
        let start_unix_ns = earliest.div_ceil(p) * p;
        Self {
            start: base + Duration::from_nanos(start_unix_ns - base_unix_ns),
            start_unix_ns,
            base,
            base_unix_ns,
        }
    }

    /// Now, in this host's Unix ns.
    pub fn now_unix_ns(&self) -> u64 {
        self.base_unix_ns
            + Instant::now()
                .saturating_duration_since(self.base)
                .as_nanos() as u64
    }

    /// A run-clock stamp (`Stamp::ns`) in Unix ns. The priming sample, stamped 0 (older than
    /// the run), stays 0: as the start's Unix time it would be in the future of every host
    /// it reaches before the common start.
    pub fn unix_of_run_ns(&self, run_ns: u64) -> u64 {
        match run_ns.checked_sub(RUN_NS_ORIGIN) {
            Some(since_start) => self.start_unix_ns + since_start,
            None => 0,
        }
    }

    /// A Unix stamp as this host's run clock counts it; 0 (older than the run) before the start.
    pub fn run_ns_of_unix(&self, unix_ns: u64) -> u64 {
        match unix_ns.checked_sub(self.start_unix_ns) {
            Some(since_start) => since_start + RUN_NS_ORIGIN,
            None => 0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn starts_on_the_grid_after_the_lead() {
        let period = Duration::from_millis(100);
        let t = TimeBase::aligned(period, Duration::from_millis(300));
        assert_eq!(t.start_unix_ns % 100_000_000, 0);
        let ahead = t.start_unix_ns - t.now_unix_ns();
        assert!((200_000_000..=400_000_000).contains(&ahead), "{ahead}");
        assert!(t.start > Instant::now());
    }

    #[test]
    fn run_and_unix_stamps_convert_both_ways() {
        let t = TimeBase::aligned(Duration::from_millis(100), Duration::ZERO);
        let run = 5_000_000_123;
        assert_eq!(t.run_ns_of_unix(t.unix_of_run_ns(run)), run);
        assert_eq!(t.unix_of_run_ns(RUN_NS_ORIGIN), t.start_unix_ns);
        // The priming stamp, and anything before the start, is older than the run.
        assert_eq!(t.run_ns_of_unix(t.unix_of_run_ns(0)), 0);
        assert_eq!(t.run_ns_of_unix(1), 0);
        // Two hosts started a few periods apart agree on the Unix instant of a tick.
        let other = TimeBase {
            start_unix_ns: t.start_unix_ns + 300_000_000,
            ..t
        };
        let tick_here = 400_000_000 + RUN_NS_ORIGIN;
        let there = other.run_ns_of_unix(t.unix_of_run_ns(tick_here));
        assert_eq!(there, 100_000_000 + RUN_NS_ORIGIN);
    }
}
