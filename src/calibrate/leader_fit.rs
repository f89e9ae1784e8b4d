//! Fits the `[leader]` settings so our random Leader's statistics match the records':
//! Nelder-Mead on the worst relative difference (plus the mean, to break ties).
use std::fmt::Write;

use super::fit::{knob, nelder_mead, set_clamped, Knob};
use super::leader_stats::{self, LeaderStats};
use super::report::{compare_leaders, LeaderRow, LEADER_RUNS, LEADER_RUN_S};
use crate::config::LeaderConfig;

/// Evaluations of the statistics per Nelder-Mead run, and runs (each restarts the simplex
/// from the best point so far, which gets it out of a collapsed simplex).
pub const MAX_EVALS: usize = 600;
pub const RESTARTS: usize = 3;

fn knobs() -> Vec<Knob<LeaderConfig>> {
    vec![
        knob!(min_speed, 0.5, 3.0, 0.2),
        knob!(max_speed, 2.0, 5.0, 0.2),
        knob!(min_accel, 0.01, 0.5, 0.03),
        knob!(max_accel, 0.05, 1.0, 0.05),
        knob!(min_turn_rate_dps, 0.0, 5.0, 0.5),
        knob!(max_turn_rate_dps, 2.0, 30.0, 2.0),
        knob!(straight_share, 0.0, 0.9, 0.05),
        knob!(segment_min_s, 0.5, 8.0, 0.5),
        knob!(segment_max_s, 1.0, 12.0, 0.5),
        knob!(trend_flips_per_min, 0.0, 30.0, 2.0),
    ]
}

/// Keeps a candidate valid: ordered ranges, everything inside the knobs' bounds.
fn apply(base: &LeaderConfig, knobs: &[Knob<LeaderConfig>], x: &[f64]) -> LeaderConfig {
    let mut c = base.clone();
    set_clamped(&mut c, knobs, x);
    if c.max_speed <= c.min_speed + 0.05 {
        c.max_speed = c.min_speed + 0.05;
    }
    c.min_accel = c.min_accel.min(c.max_accel);
    c.min_turn_rate_dps = c.min_turn_rate_dps.min(c.max_turn_rate_dps);
    c.segment_min_s = c.segment_min_s.min(c.segment_max_s);
    c
}

/// Worst |relative difference| of our statistics from the records', and the mean square.
pub fn mismatch(records: &LeaderStats, ours: &LeaderStats) -> (f64, f64) {
    let rows = compare_leaders(records, ours);
    let worst = rows
        .iter()
        .map(|r| r.relative_difference.abs())
        .fold(0.0, f64::max);
    let mean = rows
        .iter()
        .map(|r| r.relative_difference.powi(2))
        .sum::<f64>()
        / rows.len().max(1) as f64;
    if worst.is_finite() {
        (worst, mean)
    } else {
        (f64::INFINITY, f64::INFINITY)
    }
}

/// What `convoy calibrate --fit-leader` reports.
#[derive(Debug, Clone, serde::Serialize)]
pub struct LeaderFit {
    pub period_s: f64,
    pub records: LeaderStats,
    pub before: Vec<LeaderRow>,
    pub after: Vec<LeaderRow>,
    #[serde(skip)]
    pub fitted: LeaderConfig,
    pub fitted_toml: String,
}

/// Fits from `start` against the records' statistics, simulated at tick `period_s`.
pub fn run(records: &LeaderStats, start: &LeaderConfig, period_s: f64) -> LeaderFit {
    let knobs = knobs();
    let stats = |c: &LeaderConfig| leader_stats::simulated(c, LEADER_RUNS, LEADER_RUN_S, period_s);
    let f = |x: &[f64]| {
        let c = apply(start, &knobs, x);
        match stats(&c) {
            Some(o) => {
                let (w, m) = mismatch(records, &o);
                w * w + m
            }
            None => f64::INFINITY,
        }
    };
    let mut x: Vec<f64> = knobs.iter().map(|k| (k.get)(start)).collect();
    let steps: Vec<f64> = knobs.iter().map(|k| k.step).collect();
    for _ in 0..RESTARTS {
        x = nelder_mead(&f, &x, &steps, MAX_EVALS).0;
    }
    let fitted = apply(start, &knobs, &x);
    let row = |c: &LeaderConfig| {
        stats(c)
            .map(|o| compare_leaders(records, &o))
            .unwrap_or_default()
    };
    let mut toml = String::from("[leader]\n");
    for k in &knobs {
        let _ = writeln!(toml, "{} = {:.3}", k.name, (k.get)(&fitted));
    }
    LeaderFit {
        period_s,
        records: *records,
        before: row(start),
        after: row(&fitted),
        fitted_toml: toml,
        fitted,
    }
}

impl LeaderFit {
    pub fn text(&self) -> String {
        let mut s = format!(
            "leader fit (our Leader: {LEADER_RUNS} runs of {LEADER_RUN_S} s, ticks of {:.3} s)\n",
            self.period_s
        );
        let _ = writeln!(
            s,
            "  {:<22} {:>9} {:>9} {:>8} {:>9} {:>8}",
            "statistic", "records", "before", "diff", "after", "diff"
        );
        for (b, a) in self.before.iter().zip(&self.after) {
            let _ = writeln!(
                s,
                "  {:<22} {:>9.3} {:>9.3} {:>+7.1}% {:>9.3} {:>+7.1}%",
                b.stat,
                b.records,
                b.ours,
                100.0 * b.relative_difference,
                a.ours,
                100.0 * a.relative_difference
            );
        }
        let _ = writeln!(
            s,
            "\nfitted settings, ready for config/convoy.toml and LeaderConfig::default:\n"
        );
        s.push_str(&self.fitted_toml);
        s
    }
}
