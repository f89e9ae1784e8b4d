//! How many log lines a misbehaving peer gets: a short burst, then one line per window that
//! says how many were left out, so a flood of bad input cannot flood the log (or block on it).
use std::time::{Duration, Instant};

/// A per-peer allowance of log lines.
#[derive(Debug, Clone)]
pub struct LogBudget {
    burst: u32,
    window: Duration,
    window_start: Option<Instant>,
    used: u32,
    /// Events not logged since the last line that was.
    suppressed: u64,
}

impl LogBudget {
    /// `burst` lines per `window`.
    pub fn new(burst: u32, window: Duration) -> Self {
        Self {
            burst,
            window,
            window_start: None,
            used: 0,
            suppressed: 0,
        }
    }

    /// Whether to log an event that happens `now`. `Some(n)`: log it, and say that `n`
    /// earlier events were left out; `None`: count it and stay quiet.
    pub fn admit(&mut self, now: Instant) -> Option<u64> {
        let fresh = match self.window_start {
            None => true,
            Some(start) => now.saturating_duration_since(start) >= self.window,
        };
        if fresh {
            self.window_start = Some(now);
            self.used = 0;
        }
        if self.used < self.burst {
            self.used += 1;
            Some(std::mem::take(&mut self.suppressed))
        } else {
            self.suppressed += 1;
            None
        }
    }
}

impl Default for LogBudget {
    /// Five lines per second.
    fn default() -> Self {
        Self::new(5, Duration::from_secs(1))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn burst_then_quiet_then_a_count() {
        let mut b = LogBudget::new(3, Duration::from_secs(1));
        let t0 = Instant::now();
        let first: Vec<_> = (0..10).map(|_| b.admit(t0)).collect();
        assert_eq!(&first[..3], &[Some(0), Some(0), Some(0)]);
        assert!(first[3..].iter().all(Option::is_none));
        // The next window's first line reports the 7 left out.
        assert_eq!(b.admit(t0 + Duration::from_millis(1500)), Some(7));
        assert_eq!(b.admit(t0 + Duration::from_millis(1501)), Some(0));
    }
}
