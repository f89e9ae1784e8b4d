//! What `convoy calibrate` prints: per-file, per-set and pooled replay errors, the targets on
//! the records each model was not fitted on, and the Leader's statistics from the records
//! beside our Leader's.
use std::fmt::Write;

use super::leader_stats::{self, LeaderStats};
use super::record::run_number;
use super::replay::{self, quantile, ErrorSummary, Prepared, StartError};
use super::timing::{PeriodSource, GPS_HZ};
use super::{RecordSet, Skipped};
use crate::config::LeaderConfig;
use crate::plant::RoverParams;

/// Records with a control sleep up to this (s) are the ones the fits train on (odd run
/// numbers) and the targets check (even run numbers).
pub const FAST_DELTA_TIME: f64 = 0.1;
/// Records with a control sleep above `FAST_DELTA_TIME` and up to this are a second check,
/// fitted by nothing (a longer sleep makes the 1-s horizon a single tick).
pub const CHECK_DELTA_TIME: f64 = 0.25;
/// The targets on records a model was not fitted on: 1-s position, units; 1-s heading,
/// degrees; 5-s position, units (medians).
pub const TARGET_POSITION_1S: f64 = 0.05;
pub const TARGET_HEADING_1S_DEG: f64 = 1.0;
pub const TARGET_POSITION_5S: f64 = 0.5;

/// Which part of a set a record belongs to, by its control sleep and run number.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// `delta_time` <= 0.1, odd run number: what a fit trains on.
    Train,
    /// `delta_time` <= 0.1, even run number (or none): held out.
    HeldOut,
    /// 0.1 < `delta_time` <= 0.25: fitted by nothing, a second check.
    Check,
    /// Longer sleeps: reported only.
    Slow,
}

impl Role {
    pub fn of(p: &Prepared) -> Role {
        let dt = p.record.delta_time;
        if dt <= FAST_DELTA_TIME + 1e-9 {
            match run_number(&p.record.name) {
                Some(n) if n % 2 == 1 => Role::Train,
                _ => Role::HeldOut,
            }
        } else if dt <= CHECK_DELTA_TIME + 1e-9 {
            Role::Check
        } else {
            Role::Slow
        }
    }
}
/// Our Leader's statistics must be within this share of the records'.
pub const LEADER_TOLERANCE: f64 = 0.10;
/// Seeded runs of our Leader behind its statistics, and their length (s).
pub const LEADER_RUNS: u64 = 1000;
pub const LEADER_RUN_S: f64 = 60.0;

#[derive(Debug, Clone, serde::Serialize)]
pub struct FileReport {
    /// The set (scene) it belongs to.
    pub set: String,
    pub file: String,
    pub role: Role,
    pub delta_time: f64,
    pub rows: usize,
    /// The real mean tick period and how it was found.
    pub period_s: f64,
    pub period_source: PeriodSource,
    /// The mean period of the reconstructed physics-step ticks (checks the reconstruction).
    pub stepped_period_s: f64,
    pub errors: ErrorSummary,
    pub leader: Option<LeaderStats>,
}

/// One target of the issue: a median error on records a model was not fitted on, and its
/// limit.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Target {
    pub set: String,
    /// `held_out` or `check` (see [`Role`]).
    pub records: Role,
    pub name: &'static str,
    pub value: f64,
    pub limit: f64,
    pub met: bool,
}

/// One Leader statistic, records against ours.
#[derive(Debug, Clone, serde::Serialize)]
pub struct LeaderRow {
    pub stat: &'static str,
    pub records: f64,
    pub ours: f64,
    /// (ours - records) / records.
    pub relative_difference: f64,
    pub within_tolerance: bool,
}

/// One set's figures: pooled by role, and its targets.
#[derive(Debug, Clone, serde::Serialize)]
pub struct SetReport {
    pub name: String,
    pub rover: String,
    pub model: RoverParams,
    pub files: usize,
    /// Records with delta_time <= 0.1, training and held-out together.
    pub fast: ErrorSummary,
    /// Even-numbered records with delta_time <= 0.1.
    pub held_out: ErrorSummary,
    /// Records with 0.1 < delta_time <= 0.25.
    pub check: ErrorSummary,
    pub targets: Vec<Target>,
    pub targets_met: bool,
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct Report {
    pub sets: Vec<SetReport>,
    pub files: Vec<FileReport>,
    pub skipped: Vec<Skipped>,
    /// Every start of every usable record.
    pub overall: ErrorSummary,
    /// Records with delta_time <= 0.1.
    pub fast: ErrorSummary,
    /// Every set's targets.
    pub targets: Vec<Target>,
    pub targets_met: bool,
    /// Mean of (tick period - delta_time) over the records whose period the GPS told, s.
    pub tick_overhead_s: f64,
    pub leader_records: Option<LeaderStats>,
    pub leader_ours: Option<LeaderStats>,
    pub leader: Vec<LeaderRow>,
    pub leader_within_tolerance: bool,
}

/// Runs `f` over the items on all cores, keeping their order.
pub fn par_map<T: Sync, R: Send>(items: &[T], f: impl Fn(&T) -> R + Sync) -> Vec<R> {
    let threads = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
        .min(items.len().max(1));
    let chunk = items.len().div_ceil(threads).max(1);
    std::thread::scope(|s| {
        let handles: Vec<_> = items
            .chunks(chunk)
            .map(|c| s.spawn(|| c.iter().map(&f).collect::<Vec<R>>()))
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().unwrap_or_else(|e| std::panic::resume_unwind(e)))
            .collect()
    })
}

/// The Leader's statistics pooled over the fast records whose ticks are shorter than a GPS
/// period (so that no fix is missed: not the convoy scene's), and their median period.
pub fn record_leader_stats(prepared: &[Prepared]) -> (Option<LeaderStats>, f64) {
    let fast: Vec<&Prepared> = prepared
        .iter()
        .filter(|p| {
            p.record.delta_time <= FAST_DELTA_TIME + 1e-9 && p.ticks.period_s < 1.0 / GPS_HZ
        })
        .collect();
    let tracks: Vec<_> = fast.iter().filter_map(|p| leader_track(p)).collect();
    let periods: Vec<f64> = fast.iter().map(|p| p.ticks.period_s).collect();
    (leader_stats::pool(&tracks), quantile(&periods, 0.5))
}

fn leader_track(p: &Prepared) -> Option<leader_stats::SeriesHandle> {
    let times: Vec<f64> = (0..p.record.rows.len())
        .map(|k| p.ticks.time_s(k))
        .collect();
    let xz: Vec<(f64, f64)> = p
        .record
        .rows
        .iter()
        .map(|r| (r.leader_x, r.leader_z))
        .collect();
    leader_stats::series_of(&times, &xz)
}

/// Records against ours, statistic by statistic.
pub fn compare_leaders(rec: &LeaderStats, ours: &LeaderStats) -> Vec<LeaderRow> {
    let pairs: [(&'static str, f64, f64); 8] = [
        ("speed_median", rec.speed_median, ours.speed_median),
        ("speed_p5", rec.speed_p5, ours.speed_p5),
        ("speed_p95", rec.speed_p95, ours.speed_p95),
        (
            "turn_rate_median_dps",
            rec.turn_rate_median_dps,
            ours.turn_rate_median_dps,
        ),
        (
            "turn_rate_p95_dps",
            rec.turn_rate_p95_dps,
            ours.turn_rate_p95_dps,
        ),
        ("straight_share", rec.straight_share, ours.straight_share),
        ("segment_mean_s", rec.segment_mean_s, ours.segment_mean_s),
        (
            "trend_flips_per_min",
            rec.trend_flips_per_min,
            ours.trend_flips_per_min,
        ),
    ];
    pairs
        .into_iter()
        .map(|(stat, records, ours)| {
            let rel = (ours - records) / records;
            LeaderRow {
                stat,
                records,
                ours,
                relative_difference: rel,
                within_tolerance: rel.abs() <= LEADER_TOLERANCE,
            }
        })
        .collect()
}

impl Report {
    /// Replays every set's records with its model and measures both Leaders.
    pub fn build(sets: &[RecordSet], skipped: Vec<Skipped>, leader_cfg: &LeaderConfig) -> Report {
        let mut files = Vec::new();
        let mut set_reports = Vec::new();
        let mut all: Vec<StartError> = Vec::new();
        let mut fast: Vec<StartError> = Vec::new();
        for set in sets {
            let errors: Vec<Vec<StartError>> =
                par_map(&set.records, |p| replay::replay(p, &set.rover, 1));
            let by_role = |want: &[Role]| -> Vec<StartError> {
                set.records
                    .iter()
                    .zip(&errors)
                    .filter(|(p, _)| want.contains(&Role::of(p)))
                    .flat_map(|(_, e)| e.iter().copied())
                    .collect()
            };
            let set_fast = by_role(&[Role::Train, Role::HeldOut]);
            let held_out = ErrorSummary::of(&by_role(&[Role::HeldOut]));
            let check = ErrorSummary::of(&by_role(&[Role::Check]));
            let mut targets = Vec::new();
            for (role, e) in [(Role::HeldOut, &held_out), (Role::Check, &check)] {
                if e.starts > 0 {
                    targets.extend(targets_of(&set.name, role, e));
                }
            }
            all.extend(errors.iter().flatten().copied());
            fast.extend(set_fast.iter().copied());
            files.extend(set.records.iter().zip(&errors).map(|(p, e)| FileReport {
                set: set.name.clone(),
                file: p.record.name.clone(),
                role: Role::of(p),
                delta_time: p.record.delta_time,
                rows: p.record.rows.len(),
                period_s: p.ticks.period_s,
                period_source: p.ticks.source,
                stepped_period_s: p.ticks.time_s(p.record.rows.len() - 1)
                    / (p.record.rows.len() - 1) as f64,
                errors: ErrorSummary::of(e),
                leader: leader_track(p).and_then(|t| leader_stats::pool(&[t])),
            }));
            set_reports.push(SetReport {
                name: set.name.clone(),
                rover: set.rover_name.clone(),
                model: set.rover,
                files: set.records.len(),
                fast: ErrorSummary::of(&set_fast),
                held_out,
                check,
                targets_met: !targets.is_empty() && targets.iter().all(|t| t.met),
                targets,
            });
        }
        let overall = ErrorSummary::of(&all);
        let fast = ErrorSummary::of(&fast);
        let targets: Vec<Target> = set_reports
            .iter()
            .flat_map(|s| s.targets.iter().cloned())
            .collect();
        let prepared: Vec<Prepared> = sets
            .iter()
            .flat_map(|s| s.records.iter().cloned())
            .collect();
        let overheads: Vec<f64> = prepared
            .iter()
            .filter(|p| p.ticks.source == PeriodSource::LeaderGps)
            .map(|p| p.ticks.period_s - p.record.delta_time)
            .collect();
        let tick_overhead_s = if overheads.is_empty() {
            f64::NAN
        } else {
            overheads.iter().sum::<f64>() / overheads.len() as f64
        };
        let (leader_records, period) = record_leader_stats(&prepared);
        let leader_ours = if period.is_finite() {
            leader_stats::simulated(leader_cfg, LEADER_RUNS, LEADER_RUN_S, period)
        } else {
            None
        };
        let leader = match (&leader_records, &leader_ours) {
            (Some(r), Some(o)) => compare_leaders(r, o),
            _ => Vec::new(),
        };
        Report {
            sets: set_reports,
            files,
            skipped,
            overall,
            fast,
            targets_met: !targets.is_empty() && targets.iter().all(|t| t.met),
            targets,
            tick_overhead_s,
            leader_records,
            leader_ours,
            leader_within_tolerance: !leader.is_empty()
                && leader.iter().all(|r| r.within_tolerance),
            leader,
        }
    }

    /// The report as a person reads it.
    pub fn text(&self) -> String {
        let mut s = String::new();
        let _ =
            writeln!(
            s,
            "{:<32} {:>5} {:>5} {:>12} {:>6} | {:>6} {:>6} {:>6} {:>6} | {:>6} {:>6} {:>6} {:>6}",
            "file", "dt", "rows", "period", "starts", "p1 med", "p1 p90", "h1 med", "h1 p90",
            "p5 med", "p5 p90", "h5 med", "h5 p90"
        );
        let line = |s: &mut String,
                    name: &str,
                    dt: String,
                    rows: String,
                    per: String,
                    e: &ErrorSummary| {
            let _ = writeln!(
                s,
                "{:<32} {:>5} {:>5} {:>12} {:>6} | {:>6.3} {:>6.3} {:>6.2} {:>6.2} | {:>6.3} {:>6.3} {:>6.2} {:>6.2}",
                name,
                dt,
                rows,
                per,
                e.starts,
                e.position_1s_median,
                e.position_1s_p90,
                e.heading_1s_median_deg,
                e.heading_1s_p90_deg,
                e.position_5s_median,
                e.position_5s_p90,
                e.heading_5s_median_deg,
                e.heading_5s_p90_deg
            );
        };
        for f in &self.files {
            line(
                &mut s,
                &f.file,
                format!("{}", f.delta_time),
                f.rows.to_string(),
                format!(
                    "{:.3}{}/{:.3}",
                    f.period_s,
                    match f.period_source {
                        PeriodSource::Nominal => "*",
                        PeriodSource::RunLength => "#",
                        PeriodSource::LeaderGps => "",
                    },
                    f.stepped_period_s
                ),
                &f.errors,
            );
        }
        for set in &self.sets {
            for (what, e) in [
                ("delta_time <= 0.1", &set.fast),
                ("held out (even, <= 0.1)", &set.held_out),
                ("check (0.1 < dt <= 0.25)", &set.check),
            ] {
                if e.starts > 0 {
                    let name = format!("{} {what}", set.name);
                    line(&mut s, &name, "".into(), "".into(), "".into(), e);
                }
            }
        }
        line(
            &mut s,
            "ALL",
            "".into(),
            "".into(),
            "".into(),
            &self.overall,
        );
        line(
            &mut s,
            "delta_time <= 0.1",
            "".into(),
            "".into(),
            "".into(),
            &self.fast,
        );
        let _ = writeln!(
            s,
            "(p = position error, units; h = heading error, degrees; 1/5 = seconds ahead; period = mean tick, s (* delta_time + {:.3} s, # 60 s / rows, else from the Leader's GPS) / mean of the physics-step ticks; mean GPS-timed overhead {:.4} s)",
            super::timing::TICK_OVERHEAD_S,
            self.tick_overhead_s
        );
        let _ = writeln!(
            s,
            "\nleader per file (after the ramp-up): {:<13} {:>5} {:>5} {:>5} {:>6} {:>6} {:>8} {:>6} {:>6}",
            "", "v med", "v p5", "v p95", "w med", "w p95", "straight", "seg s", "flips"
        );
        for f in &self.files {
            if let Some(l) = &f.leader {
                let _ = writeln!(
                    s,
                    "{:<49} {:>5.2} {:>5.2} {:>5.2} {:>6.2} {:>6.2} {:>8.2} {:>6.2} {:>6.1}",
                    f.file,
                    l.speed_median,
                    l.speed_p5,
                    l.speed_p95,
                    l.turn_rate_median_dps,
                    l.turn_rate_p95_dps,
                    l.straight_share,
                    l.segment_mean_s,
                    l.trend_flips_per_min
                );
            }
        }
        let _ = writeln!(
            s,
            "(v = speed, units/s; w = |turn rate|, deg/s; straight = share of time; seg = mean segment, s; flips = speed-trend flips per minute)"
        );
        for sk in &self.skipped {
            let _ = writeln!(s, "skipped: {}", sk.reason);
        }
        let _ = writeln!(
            s,
            "\ntargets (records the model was not fitted on: held out = even-numbered with delta_time <= {FAST_DELTA_TIME}, check = {FAST_DELTA_TIME} < delta_time <= {CHECK_DELTA_TIME}):"
        );
        for set in &self.sets {
            let _ = writeln!(s, "  {} (rover {}):", set.name, set.rover);
            for t in &set.targets {
                let _ = writeln!(
                    s,
                    "    {:<9} {:<24} {:>7.3} <= {:<5} {}",
                    match t.records {
                        Role::Check => "check",
                        _ => "held out",
                    },
                    t.name,
                    t.value,
                    t.limit,
                    if t.met {
                        "met".to_string()
                    } else {
                        format!("NOT MET by {:.3}", t.value - t.limit)
                    }
                );
            }
        }
        let _ = writeln!(
            s,
            "\nleader behaviour (records with delta_time <= {FAST_DELTA_TIME}; ours: {LEADER_RUNS} seeded runs of {LEADER_RUN_S} s, same sampling):"
        );
        if let (Some(r), Some(o)) = (&self.leader_records, &self.leader_ours) {
            let _ = writeln!(
                s,
                "  {:<22} {:>9} {:>9} {:>8}",
                "statistic", "records", "ours", "diff"
            );
            for row in &self.leader {
                let _ = writeln!(
                    s,
                    "  {:<22} {:>9.3} {:>9.3} {:>+7.1}% {}",
                    row.stat,
                    row.records,
                    row.ours,
                    100.0 * row.relative_difference,
                    if row.within_tolerance {
                        ""
                    } else {
                        "OUTSIDE 10 %"
                    }
                );
            }
            let _ = writeln!(
                s,
                "  ({:.1} min of records, {:.1} min of ours)",
                r.minutes, o.minutes
            );
        } else {
            let _ = writeln!(
                s,
                "  (no record with delta_time <= {FAST_DELTA_TIME} to measure)"
            );
        }
        s
    }
}

/// The three targets on one group of records.
fn targets_of(set: &str, records: Role, e: &ErrorSummary) -> Vec<Target> {
    [
        (
            "position_1s_median",
            e.position_1s_median,
            TARGET_POSITION_1S,
        ),
        (
            "heading_1s_median_deg",
            e.heading_1s_median_deg,
            TARGET_HEADING_1S_DEG,
        ),
        (
            "position_5s_median",
            e.position_5s_median,
            TARGET_POSITION_5S,
        ),
    ]
    .into_iter()
    .map(|(name, value, limit)| Target {
        set: set.to_string(),
        records,
        name,
        value,
        limit,
        met: value <= limit,
    })
    .collect()
}
