//! Real tick times of a record: the `time` column is nominal, so the period is estimated from
//! the Leader's 4 Hz GPS, and each tick is snapped to Unity's 0.02 s physics steps.
use super::record::Record;
use crate::sim::PHYSICS_STEP_S;

/// The Leader's GPS refresh rate in Unity, Hz (240 distinct fixes in each full 60 s run).
pub const GPS_HZ: f64 = 4.0;
/// Time one iteration spends on its four socket messages (10 ms each) beyond `delta_time`,
/// s; used only when the GPS cannot tell the period (ticks longer than a GPS period).
pub const TICK_OVERHEAD_S: f64 = 0.038;
/// Below this many metres per tick the displacement cannot tell 6 steps from 7.
const MIN_TICK_TRAVEL: f64 = 0.05;
/// Ticks on each side whose per-step speed predicts a tick's.
const NEIGHBOURS: usize = 3;

/// How the period of a record was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PeriodSource {
    /// Counted from the Leader's GPS fixes, which come at exactly `GPS_HZ`.
    LeaderGps,
    /// `delta_time + TICK_OVERHEAD_S`.
    Nominal,
    /// A full run's 60 s over the rows, which predicted the follower better than nominal.
    RunLength,
}

/// When each row of a record was sampled, in whole physics steps from row 0.
#[derive(Debug, Clone, PartialEq)]
pub struct TickTimes {
    pub period_s: f64,
    pub source: PeriodSource,
    /// `steps[k]`: physics steps between row 0's sample and row k's.
    pub steps: Vec<i64>,
}

impl TickTimes {
    pub fn time_s(&self, row: usize) -> f64 {
        self.steps[row] as f64 * PHYSICS_STEP_S
    }
}

/// True when two fixes are the same reading (the GPS had not refreshed).
fn same(a: (f64, f64), b: (f64, f64)) -> bool {
    a.0 == b.0 && a.1 == b.1
}

/// The mean tick period: from the Leader's GPS when it refreshes less often than the rows
/// come (then fixes between the first and last change are exactly 1/GPS_HZ apart), else
/// nominal.
pub fn estimate_period(rec: &Record) -> (f64, PeriodSource) {
    let fixes: Vec<(f64, f64)> = rec.rows.iter().map(|r| (r.leader_x, r.leader_z)).collect();
    let mut changes = Vec::new();
    for k in 1..fixes.len() {
        let unset = fixes[k - 1] == (0.0, 0.0);
        if !same(fixes[k], fixes[k - 1]) && !unset {
            changes.push(k);
        }
    }
    let nominal = rec.delta_time + TICK_OVERHEAD_S;
    let rows = rec.rows.len().saturating_sub(1).max(1);
    if changes.len() >= 8 && (changes.len() as f64) < 0.8 * rows as f64 {
        let (first, last) = (changes[0], changes[changes.len() - 1]);
        let p = (changes.len() - 1) as f64 / GPS_HZ / (last - first) as f64;
        // A broken clock would give nonsense; the loop cannot run faster than its sleep.
        if p >= rec.delta_time && p < 2.0 * nominal {
            return (p, PeriodSource::LeaderGps);
        }
    }
    (nominal, PeriodSource::Nominal)
}

/// Snaps every tick to a whole number of physics steps. Positions only change on physics
/// steps, so a tick of 0.138 s spans 6 or 7 of them; the displacement against the
/// neighbouring ticks' speed tells which, and where the rover is too slow to tell, the
/// mean period decides.
pub fn reconstruct(rec: &Record) -> TickTimes {
    let (period_s, source) = estimate_period(rec);
    reconstruct_with(rec, period_s, source)
}

/// The length of a full run, s: every run of the original lasted a minute.
pub const RUN_S: f64 = 60.0;

/// The other period a record may have when its GPS cannot tell: a full run's length over
/// its rows (the convoy version's iterations are far longer than `delta_time` + 38 ms),
/// if that differs from the nominal one by more than 5 %.
pub fn run_length_period(rec: &Record) -> Option<f64> {
    let p = RUN_S / rec.rows.len().max(1) as f64;
    let nominal = rec.delta_time + TICK_OVERHEAD_S;
    (p >= rec.delta_time && (p / nominal - 1.0).abs() > 0.05).then_some(p)
}

/// Snaps the ticks for a given mean period.
pub fn reconstruct_with(rec: &Record, period_s: f64, source: PeriodSource) -> TickTimes {
    let n = rec.rows.len();
    let nominal = period_s / PHYSICS_STEP_S;
    // ticks[k]: steps between row k-1 and row k (ticks[0] unused).
    let mut ticks: Vec<i64> = (0..n)
        .map(|k| {
            if k == 0 {
                0
            } else {
                (k as f64 * nominal).round() as i64 - ((k - 1) as f64 * nominal).round() as i64
            }
        })
        .collect();
    let travel: Vec<f64> = (0..n)
        .map(|k| {
            if k == 0 {
                0.0
            } else {
                let (a, b) = (&rec.rows[k - 1], &rec.rows[k]);
                (b.follower_x - a.follower_x).hypot(b.follower_z - a.follower_z)
            }
        })
        .collect();
    // Per-step speed is smooth (heavy momentum): fit it by least squares to the
    // neighbouring ticks, then the tick's own displacement says how many steps it spanned.
    let max_steps = (3.0 * nominal).ceil() as i64;
    for _pass in 0..4 {
        let prev = ticks.clone();
        let mut at = vec![0i64; n];
        for k in 1..n {
            at[k] = at[k - 1] + prev[k];
        }
        for k in 1..n {
            if travel[k] < MIN_TICK_TRAVEL {
                continue;
            }
            let lo = k.saturating_sub(NEIGHBOURS).max(1);
            let hi = (k + NEIGHBOURS).min(n - 1);
            let mid = |j: usize| at[j] as f64 - 0.5 * prev[j] as f64;
            let pts: Vec<(f64, f64)> = (lo..=hi)
                .filter(|&j| j != k && travel[j] >= MIN_TICK_TRAVEL)
                .map(|j| (mid(j) - mid(k), travel[j] / prev[j] as f64))
                .collect();
            if pts.len() < 3 {
                continue;
            }
            let m = pts.len() as f64;
            let (sx, sy) = pts.iter().fold((0.0, 0.0), |(a, b), p| (a + p.0, b + p.1));
            let (mx, my) = (sx / m, sy / m);
            let (sxx, sxy) = pts.iter().fold((0.0, 0.0), |(a, b), p| {
                (a + (p.0 - mx).powi(2), b + (p.0 - mx) * (p.1 - my))
            });
            let slope = if sxx > 0.0 { sxy / sxx } else { 0.0 };
            let u = my - slope * mx;
            if u <= 0.0 {
                continue;
            }
            ticks[k] = ((travel[k] / u).round() as i64).clamp(1, max_steps);
        }
    }
    let mut steps = Vec::with_capacity(n);
    let mut s = 0i64;
    for (k, t) in ticks.iter().enumerate() {
        if k > 0 {
            s += t;
        }
        steps.push(s);
    }
    TickTimes {
        period_s,
        source,
        steps,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calibrate::record::Row;
    use std::path::PathBuf;

    /// A synthetic record: the follower drives north at 3 u/s, the Leader's GPS refreshes
    /// at 4 Hz, ticks alternate between 6 and 7 physics steps in a known pattern.
    fn synthetic(pattern: &[i64], rows: usize) -> (Record, Vec<i64>) {
        let mut steps = vec![0i64];
        for k in 1..rows {
            steps.push(steps[k - 1] + pattern[k % pattern.len()]);
        }
        let rows: Vec<Row> = steps
            .iter()
            .map(|&s| {
                let t = s as f64 * PHYSICS_STEP_S;
                let fix = (t * GPS_HZ).floor() / GPS_HZ;
                Row {
                    nominal_time: 0.0,
                    follower_x: 1.0,
                    follower_z: 3.0 * t,
                    follower_heading_deg: 0.0,
                    leader_x: 1.0,
                    leader_z: 15.0 + 2.5 * fix,
                    left: 50.0,
                    right: 50.0,
                }
            })
            .collect();
        let rec = Record {
            path: PathBuf::from("s.csv"),
            name: "s.csv".into(),
            delta_time: 0.1,
            rows,
            skipped_rows: 0,
        };
        (rec, steps)
    }

    #[test]
    fn period_comes_from_the_leader_gps() {
        let (rec, steps) = synthetic(&[7, 7, 6, 7], 400);
        let (p, src) = estimate_period(&rec);
        assert_eq!(src, PeriodSource::LeaderGps);
        let truth = *steps.last().unwrap() as f64 * PHYSICS_STEP_S / 399.0;
        assert!((p - truth).abs() < 0.002, "{p} vs {truth}");
    }

    #[test]
    fn physics_steps_are_recovered_from_displacements() {
        let (rec, steps) = synthetic(&[7, 7, 6, 7, 7, 6, 7], 300);
        let t = reconstruct(&rec);
        let wrong = t.steps.iter().zip(&steps).filter(|(a, b)| a != b).count();
        assert!(wrong <= 3, "{wrong} rows off; {:?}", &t.steps[..20]);
    }
}
