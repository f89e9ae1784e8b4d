//! A latency distribution: an HDR histogram in microseconds with its exact sum, read as milliseconds.
use hdrhistogram::Histogram;
use serde::Serialize;

/// Largest value kept apart, in microseconds (100 s); longer ones count as 100 s.
const MAX_US: u64 = 100_000_000;
/// Two significant figures: every value is kept to within 1 %. Three would cost eight
/// times the memory, which 256 followers with three histograms each cannot afford.
const SIGNIFICANT_FIGURES: u8 = 2;

/// Nanoseconds in, quantiles in milliseconds out. About 11 KiB whatever it holds.
#[derive(Debug, Clone)]
pub struct Latency {
    histogram: Histogram<u32>,
    /// Exact, for Prometheus' `_sum`: the histogram only keeps values to 1 %.
    sum_ns: u64,
}

/// p50, p99 and max of a distribution, milliseconds; all 0 while it is empty.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Quantiles {
    pub count: u64,
    pub p50_ms: f64,
    pub p99_ms: f64,
    pub max_ms: f64,
}

impl Default for Latency {
    fn default() -> Self {
        Self::new()
    }
}

impl Latency {
    pub fn new() -> Self {
        let histogram = Histogram::new_with_bounds(1, MAX_US, SIGNIFICANT_FIGURES)
            .unwrap_or_else(|e| unreachable!("constant histogram bounds are valid: {e}"));
        Self {
            histogram,
            sum_ns: 0,
        }
    }

    /// Records one value; values past 100 s are recorded as 100 s.
    pub fn record_ns(&mut self, ns: u64) {
        self.histogram.saturating_record(ns / 1000);
        self.sum_ns = self.sum_ns.saturating_add(ns);
    }

    /// Adds every value of `other` (same bounds, so nothing can fall outside).
    pub fn merge(&mut self, other: &Latency) {
        let _ = self.histogram.add(&other.histogram);
        self.sum_ns = self.sum_ns.saturating_add(other.sum_ns);
    }

    pub fn count(&self) -> u64 {
        self.histogram.len()
    }

    pub fn sum_s(&self) -> f64 {
        self.sum_ns as f64 / 1e9
    }

    /// The value at quantile `q` (0..=1), milliseconds; 0 when empty.
    pub fn quantile_ms(&self, q: f64) -> f64 {
        if self.histogram.is_empty() {
            return 0.0;
        }
        self.histogram.value_at_quantile(q) as f64 / 1000.0
    }

    pub fn max_ms(&self) -> f64 {
        if self.histogram.is_empty() {
            return 0.0;
        }
        self.histogram.max() as f64 / 1000.0
    }

    /// How many values were at most `s` seconds (to the histogram's 1 %), for cumulative buckets.
    pub fn count_at_most_s(&self, s: f64) -> u64 {
        if s.is_nan() || s < 0.0 {
            return 0;
        }
        let us = (s * 1e6).min(MAX_US as f64) as u64;
        self.histogram.count_between(0, us)
    }

    pub fn quantiles(&self) -> Quantiles {
        Quantiles {
            count: self.count(),
            p50_ms: self.quantile_ms(0.5),
            p99_ms: self.quantile_ms(0.99),
            max_ms: self.max_ms(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_reads_as_zero() {
        let l = Latency::new();
        assert_eq!(l.quantiles(), Quantiles::default());
        assert_eq!(l.count_at_most_s(1.0), 0);
    }

    #[test]
    fn quantiles_within_one_percent() {
        let mut l = Latency::new();
        // 1..=100 ms, one each: p50 is 50 ms, p99 is 99 ms, max 100 ms.
        for ms in 1..=100u64 {
            l.record_ns(ms * 1_000_000);
        }
        let q = l.quantiles();
        assert_eq!(q.count, 100);
        for (got, want) in [(q.p50_ms, 50.0), (q.p99_ms, 99.0), (q.max_ms, 100.0)] {
            assert!((got - want).abs() <= want * 0.01, "{got} vs {want}");
        }
        assert!((l.sum_s() - 5.050).abs() < 1e-9);
        assert_eq!(l.count_at_most_s(0.0105), 10);
        assert_eq!(l.count_at_most_s(1.0), 100);
        assert_eq!(l.count_at_most_s(f64::NAN), 0);
    }

    #[test]
    fn zero_and_huge_values_are_kept() {
        let mut l = Latency::new();
        l.record_ns(0);
        l.record_ns(u64::MAX);
        assert_eq!(l.count(), 2);
        assert_eq!(l.quantile_ms(0.0), 0.0);
        assert!(l.max_ms() >= 99_000.0, "{}", l.max_ms());
        let mut m = Latency::new();
        m.record_ns(5_000_000);
        m.merge(&l);
        assert_eq!(m.count(), 3);
        assert!((m.quantile_ms(0.5) - 5.0).abs() < 0.05);
    }
}
