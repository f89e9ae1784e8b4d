//! The offset of a sender's clock against this host's, measured from its poses' flight
//! times: the least `arrival - published` over the last few seconds is the network's least
//! delay plus the clocks' disagreement. Where it lies within `[0, tolerance]` the clocks
//! agree as far as a network could tell (NTP does this well on a LAN): no correction, the
//! stamps are taken as they are. Outside it (a sender behind, whose poses would all look old
//! and stop the follower; or one ahead, whose poses would be from the future) the stamps
//! are moved by that least delay, so a pose's age counts from the fastest flight seen:
//! understated by at most the network's least delay (sub-millisecond on a LAN).
//!
//! A sample stamped more than the tolerance ahead of the corrected clock is refused as from
//! the future, and does not move the measure; only a run of [`STEP_RUN`] such samples in a
//! row (a sender's clock that stepped, or one ahead from the start) makes it measure anew.
//!
//! Where the measure says the sender is behind (a correction forward), the corrected clock
//! is only as good as the flights seen so far, and the first may well have been late: a
//! TCP retransmission holds a segment 200 ms at least, and a session coming up queues. A
//! sample faster than that is then no sample from the future but a faster flight, and it
//! lowers the least delay (ages can only grow by it: the safe side); it is refused only if
//! it is ahead of this host's own clock by more than the tolerance. Refusing it instead
//! kept the late flight as the measure: with the clocks in agreement, every on-time pose
//! was refused as 100-200 ms in the future, and only late ones were taken, their ages
//! understated by the late flight (tests/supervise_faults.rs: a follower stopped 1.7 s at
//! the start through 10 % loss, and fell out of its band).

/// One-second windows kept for the least delay.
const WINDOWS: usize = 10;
const WINDOW_NS: u64 = 1_000_000_000;
/// Consecutive samples from the future that make the measure start again (2 s at 10 Hz).
pub const STEP_RUN: u32 = 20;

/// What the measure says of one sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Accepted; add `correction_ns` to its stamps to have them in this host's clock.
    Accept { correction_ns: i64 },
    /// Stamped `ahead_ns` past the corrected clock (more than the tolerance).
    Future { ahead_ns: i64 },
}

/// The least flight time of one sender's samples, window by window.
#[derive(Debug, Clone)]
pub struct ClockOffset {
    least: [i64; WINDOWS],
    /// The arrival (ns) at which the current window began, and its index.
    window_start: u64,
    at: usize,
    /// Samples from the future in a row.
    ahead_run: u32,
    ahead_least: i64,
}

impl Default for ClockOffset {
    fn default() -> Self {
        Self {
            least: [i64::MAX; WINDOWS],
            window_start: 0,
            at: 0,
            ahead_run: 0,
            ahead_least: i64::MAX,
        }
    }
}

impl ClockOffset {
    /// The correction to add to the sender's stamps now (0: the clocks agree).
    pub fn correction_ns(&self, tolerance_ns: i64) -> i64 {
        let least = self.least.iter().copied().min().unwrap_or(i64::MAX);
        if least == i64::MAX || (0..=tolerance_ns).contains(&least) {
            0
        } else {
            least
        }
    }

    fn record(&mut self, delay_ns: i64, arrival_ns: u64) {
        if arrival_ns.saturating_sub(self.window_start) >= WINDOW_NS {
            let passed = (arrival_ns.saturating_sub(self.window_start) / WINDOW_NS) as usize;
            for _ in 0..passed.min(WINDOWS) {
                self.at = (self.at + 1) % WINDOWS;
                self.least[self.at] = i64::MAX;
            }
            self.window_start = arrival_ns;
        }
        self.least[self.at] = self.least[self.at].min(delay_ns);
    }

    /// Judges a sample published at `published_ns` (sender's clock) that arrived at
    /// `arrival_ns` (ours), and measures with it if it is not from the future.
    pub fn judge(&mut self, published_ns: u64, arrival_ns: u64, tolerance_ns: i64) -> Verdict {
        // Any u64 from the wire: in i128, then held to i64, so no stamp can overflow.
        let delay = (i128::from(arrival_ns) - i128::from(published_ns))
            .clamp(i128::from(i64::MIN), i128::from(i64::MAX)) as i64;
        // Against the corrected clock where the sender is ahead of ours (its stamps moved
        // back), against our own where it is behind or agrees: a faster flight than the
        // least seen is no stamp from the future (module doc).
        let correction = self.correction_ns(tolerance_ns).min(0);
        let ahead = correction.saturating_sub(delay);
        if ahead > tolerance_ns {
            self.ahead_run += 1;
            self.ahead_least = self.ahead_least.min(delay);
            if self.ahead_run < STEP_RUN {
                return Verdict::Future { ahead_ns: ahead };
            }
            // The sender's clock is ahead of what was measured, consistently: measure anew.
            let least = self.ahead_least;
            *self = Self::default();
            self.window_start = arrival_ns;
            self.least[0] = least;
        } else {
            self.ahead_run = 0;
            self.ahead_least = i64::MAX;
        }
        self.record(delay, arrival_ns);
        Verdict::Accept {
            correction_ns: self.correction_ns(tolerance_ns),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TOL: i64 = 100_000_000;
    const MS: i64 = 1_000_000;

    /// Samples every 100 ms from a sender whose clock is `skew` ahead of ours (negative:
    /// behind), each `flight(i)` in the air; the verdicts.
    fn run(skew: i64, n: usize, flight: impl Fn(usize) -> i64) -> Vec<Verdict> {
        let mut o = ClockOffset::default();
        (0..n)
            .map(|i| {
                let arrival = 10_000_000_000 + i as u64 * 100_000_000;
                let published = (arrival as i64 - flight(i) + skew) as u64;
                o.judge(published, arrival, TOL)
            })
            .collect()
    }

    #[test]
    fn clocks_that_agree_are_not_corrected() {
        for v in run(0, 50, |i| (2 + (i % 7) as i64) * MS) {
            assert_eq!(v, Verdict::Accept { correction_ns: 0 });
        }
        // Within the tolerance either way of a small flight time: the same.
        for v in run(-40 * MS, 50, |_| 3 * MS) {
            assert_eq!(v, Verdict::Accept { correction_ns: 0 });
        }
    }

    #[test]
    fn a_sender_behind_is_corrected_by_the_least_flight_seen() {
        // One second behind: every pose would look a second old and stop the follower.
        let v = run(-1000 * MS, 50, |i| (3 + (i % 5) as i64) * MS);
        // From the first sample on, ages count from the fastest flight seen so far.
        assert_eq!(
            v[0],
            Verdict::Accept {
                correction_ns: 1003 * MS
            }
        );
        assert_eq!(
            v[49],
            Verdict::Accept {
                correction_ns: 1003 * MS
            }
        );
    }

    #[test]
    fn a_late_first_flight_is_no_clock_offset() {
        // Clocks in agreement; the first pose through was held by a TCP retransmission
        // (200 ms), the rest flew 20-25 ms with one more held now and then (as in
        // tests/supervise_faults.rs, where the on-time ones were refused as 195-200 ms in
        // the future). Every one is taken, and from the first on-time one no correction.
        let flight = |i: usize| match i {
            0 => 222 * MS,
            i if i % 10 == 7 => 221 * MS,
            i => (20 + (i % 6) as i64) * MS,
        };
        let v = run(0, 60, flight);
        assert!(
            v.iter().all(|v| matches!(v, Verdict::Accept { .. })),
            "{v:?}"
        );
        assert_eq!(
            v[0],
            Verdict::Accept {
                correction_ns: 222 * MS
            }
        );
        assert!(
            v[2..]
                .iter()
                .all(|v| *v == Verdict::Accept { correction_ns: 0 }),
            "{v:?}"
        );
    }

    #[test]
    fn a_sender_behind_whose_first_flight_was_late_is_measured_by_the_next() {
        // A second behind, the first pose held 200 ms: the next, on time, lowers the
        // correction to its own flight, not refused as 200 ms in the future.
        let v = run(-1000 * MS, 20, |i| if i == 0 { 203 * MS } else { 3 * MS });
        assert_eq!(
            v[0],
            Verdict::Accept {
                correction_ns: 1203 * MS
            }
        );
        assert!(
            v[1..].iter().all(|v| *v
                == Verdict::Accept {
                    correction_ns: 1003 * MS
                }),
            "{v:?}"
        );
    }

    #[test]
    fn a_sender_behind_that_jumps_ahead_is_still_refused() {
        // Measured a second behind; then stamps half a second ahead of this host's own
        // clock: from the future by any measure, refused until a run of them re-measures.
        let mut o = ClockOffset::default();
        let t = 10_000_000_000u64;
        assert_eq!(
            o.judge(t - 1_003_000_000, t, TOL),
            Verdict::Accept {
                correction_ns: 1003 * MS
            }
        );
        let v = o.judge(t + 600_000_000, t + 100_000_000, TOL);
        assert!(
            matches!(v, Verdict::Future { ahead_ns } if ahead_ns == 500 * MS),
            "{v:?}"
        );
    }

    #[test]
    fn a_sender_ahead_is_refused_until_its_clock_is_measured() {
        // Half a second ahead from the start: refused as from the future, then, after a
        // run of such samples, measured, and accepted with its stamps moved back.
        let v = run(500 * MS, 40, |_| 2 * MS);
        let refused = v
            .iter()
            .take_while(|v| matches!(v, Verdict::Future { .. }))
            .count();
        assert_eq!(refused, STEP_RUN as usize - 1);
        assert_eq!(
            v[STEP_RUN as usize - 1],
            Verdict::Accept {
                correction_ns: -498 * MS
            }
        );
        assert!(v[STEP_RUN as usize..].iter().all(|v| *v
            == Verdict::Accept {
                correction_ns: -498 * MS
            }));
    }

    #[test]
    fn a_lone_sample_from_the_future_is_refused_and_moves_nothing() {
        let mut o = ClockOffset::default();
        let t = 10_000_000_000u64;
        assert_eq!(
            o.judge(t - 2_000_000, t, TOL),
            Verdict::Accept { correction_ns: 0 }
        );
        // Stamped 5 s ahead.
        let v = o.judge(t + 5_100_000_000, t + 100_000_000, TOL);
        assert!(
            matches!(v, Verdict::Future { ahead_ns } if ahead_ns > 4_900 * MS),
            "{v:?}"
        );
        assert_eq!(
            o.judge(t + 198_000_000, t + 200_000_000, TOL),
            Verdict::Accept { correction_ns: 0 }
        );
    }

    #[test]
    fn stamps_at_the_ends_of_u64_overflow_nothing() {
        // Any u64 may come off the wire: stamps centuries ahead are refused, not wrapped.
        let mut o = ClockOffset::default();
        let t = 10_000_000_000u64;
        assert_eq!(
            o.judge(t - 2_000_000, t, TOL),
            Verdict::Accept { correction_ns: 0 }
        );
        for published in [1 << 63, u64::MAX] {
            assert!(matches!(o.judge(published, t, TOL), Verdict::Future { .. }));
        }
    }

    #[test]
    fn an_old_least_delay_ages_out() {
        // Half a second ahead, measured; then the sender's clock is put right (NTP). Within
        // the window the old least delay still rules (its poses look half a second old: the
        // watchdog stops the follower, the safe side); ten seconds on, it is gone.
        let mut o = ClockOffset::default();
        let mut last = Verdict::Accept { correction_ns: 0 };
        for i in 0..200u64 {
            let arrival = 10_000_000_000 + i * 100_000_000;
            let skew = if i < 50 { 500_000_000 } else { 0 };
            last = o.judge(arrival - 2_000_000 + skew, arrival, TOL);
            if i == 60 {
                assert_eq!(
                    last,
                    Verdict::Accept {
                        correction_ns: -498 * MS
                    }
                );
            }
        }
        assert_eq!(last, Verdict::Accept { correction_ns: 0 });
    }
}
