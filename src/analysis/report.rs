//! Statistics across runs: per position in the chain (1 = first follower), the count, mean,
//! std, min, quartiles and max of the in-band / too-far / too-close shares (the original
//! report's Figures 3 and 4), and the spacing-error RMS with its ratio from position i to
//! i+1 (string stability: ratios <= 1 mean disturbances do not grow down the chain); and
//! the safety figures: contacts, the closest any two rovers came (all pairs), time to
//! collision within 0.5 / 1.0 / 1.5 s, time in avoidance, and slotted followers' slot error.
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Serialize;

use super::run::{depths, read_records, FollowerRecords, RunData, Tick, Track};
use super::AnalysisError;
use crate::record::read_summary;
use crate::stats::{cell, Describe};
use crate::supervisor::TTC_BINS_S;

/// One follower of one run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FollowerFigures {
    pub rover: String,
    pub leader: String,
    pub depth: usize,
    pub in_band_pct: f64,
    pub too_far_pct: f64,
    pub too_close_pct: f64,
    /// sqrt(mean((distance - optimal)^2)) over its records; `None` without records.
    pub spacing_rms: Option<f64>,
    /// Contacts with other rovers, as the simulator counted them (summary.csv).
    pub contacts: u64,
    /// Controlled ticks in its records.
    pub record_ticks: u64,
    /// Ticks on which the safety filter changed the law's command; `None` where the records
    /// have no `avoid` column.
    pub avoid_ticks: Option<u64>,
    /// Ticks with a time to collision at most each of [`TTC_BINS_S`]; `None` without a
    /// `ttc` column.
    pub ttc_ticks: Option<[u64; 3]>,
    /// A slotted follower's slot-error RMS (`slot_error` column); `None` without a slot.
    pub slot_error_rms: Option<f64>,
}

impl FollowerFigures {
    /// Share of its recorded ticks in avoidance, %.
    pub fn avoidance_pct(&self) -> Option<f64> {
        self.avoid_ticks.map(|n| pct(n, self.record_ticks))
    }
}

fn pct(n: u64, of: u64) -> f64 {
    100.0 * n as f64 / of.max(1) as f64
}

/// The closest two rovers of a run came (any pair, the Leader included), from the records.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ClosestPair {
    pub a: String,
    pub b: String,
    pub distance: f64,
    pub at_s: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunFigures {
    pub source: PathBuf,
    pub followers: Vec<FollowerFigures>,
    /// `None` when some follower's records are missing.
    pub closest_pair: Option<ClosestPair>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Position {
    pub depth: usize,
    /// The followers seen at this position, over all runs.
    pub followers: Vec<String>,
    pub in_band_pct: Describe,
    pub too_far_pct: Describe,
    pub too_close_pct: Describe,
    pub spacing_rms: Option<Describe>,
    pub contacts: Describe,
    /// Per follower and run; `None` without `avoid` columns.
    pub avoidance_pct: Option<Describe>,
    /// Slotted followers only.
    pub slot_error_rms: Option<Describe>,
}

/// The safety figures over every run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Safety {
    /// Contacts between rovers, per run (each follower's count summed).
    pub contacts_per_run: Describe,
    pub runs_with_contact: usize,
    /// The closest two rovers came, per run (runs with every follower's records).
    pub min_pair_distance: Option<Describe>,
    /// Over every follower's recorded ticks: time to collision at most 0.5, 1.0, 1.5 s, %.
    pub ttc_le_0_5_s_pct: Option<f64>,
    pub ttc_le_1_0_s_pct: Option<f64>,
    pub ttc_le_1_5_s_pct: Option<f64>,
    /// Over every follower's recorded ticks: the safety filter changed the command, %.
    pub avoidance_pct: Option<f64>,
}

/// Spacing-error RMS from one position to the next.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Stability {
    pub from_depth: usize,
    pub to_depth: usize,
    pub mean_rms_from: f64,
    pub mean_rms_to: f64,
    /// `mean_rms_to / mean_rms_from`.
    pub ratio: f64,
    /// Each follower's RMS over its own leader's, per run.
    pub per_run_ratio: Describe,
    pub stable: bool,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    pub runs: usize,
    pub positions: Vec<Position>,
    pub string_stability: Vec<Stability>,
    /// Every ratio of means <= 1; `None` when there is no pair of positions with records.
    pub string_stable: Option<bool>,
    pub safety: Safety,
    pub per_run: Vec<RunFigures>,
}

/// Where a summary and its records are, for a run directory or a summary file.
fn locate(input: &Path) -> (PathBuf, PathBuf) {
    if input.is_dir() {
        (input.join("summary.csv"), input.join("records"))
    } else {
        let dir = input.parent().unwrap_or(Path::new("."));
        (input.to_path_buf(), dir.join("records"))
    }
}

/// Spacing-error RMS of one follower's records.
pub fn spacing_rms(path: &Path) -> Result<Option<f64>, AnalysisError> {
    Ok(rms(read_records(path)?.iter().map(|t| t.deviation())))
}

fn rms(values: impl Iterator<Item = f64>) -> Option<f64> {
    let (n, sum) = values.fold((0u64, 0.0), |(n, s), v| (n + 1, s + v * v));
    (n > 0).then(|| (sum / n as f64).sqrt())
}

/// What one follower's records say beyond the summary.
struct RecordFigures {
    spacing_rms: Option<f64>,
    ticks: u64,
    avoid_ticks: Option<u64>,
    ttc_ticks: Option<[u64; 3]>,
    slot_error_rms: Option<f64>,
}

fn record_figures(ticks: &[Tick]) -> RecordFigures {
    let has_avoid = ticks.iter().any(|t| t.avoid.is_some());
    // An empty `ttc` is "nothing closing", so a column of empties still counts (as 0).
    let mut ttc = [0u64; 3];
    for t in ticks {
        for (n, bin) in ttc.iter_mut().zip(TTC_BINS_S) {
            *n += u64::from(t.ttc_s.is_some_and(|s| s <= bin));
        }
    }
    RecordFigures {
        spacing_rms: rms(ticks.iter().map(|t| t.deviation())),
        ticks: ticks.len() as u64,
        avoid_ticks: has_avoid.then(|| {
            ticks
                .iter()
                .filter(|t| t.avoid.is_some_and(|a| a.is_active()))
                .count() as u64
        }),
        ttc_ticks: has_avoid.then_some(ttc),
        slot_error_rms: rms(ticks.iter().filter_map(|t| t.slot.map(|s| s.error))),
    }
}

/// The closest two tracks come: every point of one against the other where it was then
/// (linearly between its samples), so followers that ticked at different instants compare.
pub fn closest_pair(tracks: &[Track]) -> Option<ClosestPair> {
    let at = |tr: &Track, time: f64| -> Option<(f64, f64)> {
        let p = &tr.points;
        let (first, last) = (p.first()?, p.last()?);
        if time < first.time || time > last.time {
            return None;
        }
        let j = p.partition_point(|q| q.time <= time).min(p.len() - 1);
        let i = j.saturating_sub(1);
        let span = p[j].time - p[i].time;
        let f = if span > 0.0 {
            ((time - p[i].time) / span).clamp(0.0, 1.0)
        } else {
            0.0
        };
        Some((
            p[i].x + f * (p[j].x - p[i].x),
            p[i].z + f * (p[j].z - p[i].z),
        ))
    };
    let mut best: Option<ClosestPair> = None;
    for (ia, a) in tracks.iter().enumerate() {
        for b in &tracks[ia + 1..] {
            for q in &a.points {
                let Some((x, z)) = at(b, q.time) else {
                    continue;
                };
                let d = (q.x - x).hypot(q.z - z);
                if best.as_ref().is_none_or(|c| d < c.distance) {
                    best = Some(ClosestPair {
                        a: a.name.clone(),
                        b: b.name.clone(),
                        distance: d,
                        at_s: q.time,
                    });
                }
            }
        }
    }
    best
}

/// The figures of one run; a missing records directory only leaves the RMS out.
pub fn read_run(input: &Path) -> Result<RunFigures, AnalysisError> {
    let (summary_path, records) = locate(input);
    let summary = read_summary(&summary_path)?;
    let pairs: Vec<(String, String)> = summary
        .iter()
        .map(|s| (s.rover.clone(), s.leader.clone()))
        .collect();
    let (leader, depth) = depths(&pairs, &summary_path)?;
    let mut followers = Vec::with_capacity(summary.len());
    let mut all_records = Vec::with_capacity(summary.len());
    for s in summary {
        let file = records.join(format!("{}.csv", s.rover));
        let ticks = if file.exists() {
            Some(read_records(&file)?)
        } else {
            None
        };
        let r = ticks.as_deref().map(record_figures);
        if let Some(ticks) = ticks {
            all_records.push(FollowerRecords {
                rover: s.rover.clone(),
                leader: s.leader.clone(),
                ticks,
            });
        }
        followers.push(FollowerFigures {
            spacing_rms: r.as_ref().and_then(|r| r.spacing_rms),
            contacts: s.contacts,
            record_ticks: r.as_ref().map_or(0, |r| r.ticks),
            avoid_ticks: r.as_ref().and_then(|r| r.avoid_ticks),
            ttc_ticks: r.as_ref().and_then(|r| r.ttc_ticks),
            slot_error_rms: r.as_ref().and_then(|r| r.slot_error_rms),
            depth: depth.get(&s.rover).copied().unwrap_or(1),
            rover: s.rover,
            leader: s.leader,
            in_band_pct: s.in_band_pct,
            too_far_pct: s.too_far_pct,
            too_close_pct: s.too_close_pct,
        });
    }
    // All pairs need every rover's track: only when every follower has records.
    let closest_pair = (all_records.len() == followers.len())
        .then(|| {
            let run = RunData {
                dir: records.clone(),
                summary: Vec::new(),
                followers: all_records,
                leader: leader.clone(),
                depth: depth.clone(),
                scene: None,
            };
            closest_pair(&run.tracks())
        })
        .flatten();
    Ok(RunFigures {
        source: input.to_path_buf(),
        followers,
        closest_pair,
    })
}

/// Builds the report over runs already read.
pub fn build(runs: Vec<RunFigures>) -> Report {
    let mut by_depth: BTreeMap<usize, Vec<&FollowerFigures>> = BTreeMap::new();
    for f in runs.iter().flat_map(|r| r.followers.iter()) {
        by_depth.entry(f.depth).or_default().push(f);
    }
    let describe = |fs: &[&FollowerFigures], get: fn(&FollowerFigures) -> f64| {
        let v: Vec<f64> = fs.iter().map(|f| get(f)).collect();
        Describe::of(&v)
    };
    let mut positions = Vec::new();
    for (depth, fs) in &by_depth {
        let mut names: Vec<String> = fs.iter().map(|f| f.rover.clone()).collect();
        names.sort();
        names.dedup();
        let rms: Vec<f64> = fs.iter().filter_map(|f| f.spacing_rms).collect();
        // Every group has at least one follower, so these are Some.
        let (Some(in_band_pct), Some(too_far_pct), Some(too_close_pct)) = (
            describe(fs, |f| f.in_band_pct),
            describe(fs, |f| f.too_far_pct),
            describe(fs, |f| f.too_close_pct),
        ) else {
            continue;
        };
        positions.push(Position {
            depth: *depth,
            followers: names,
            in_band_pct,
            too_far_pct,
            too_close_pct,
            spacing_rms: Describe::of(&rms),
            contacts: describe(fs, |f| f.contacts as f64).unwrap_or(Describe::EMPTY),
            avoidance_pct: Describe::of(
                &fs.iter()
                    .filter_map(|f| f.avoidance_pct())
                    .collect::<Vec<_>>(),
            ),
            slot_error_rms: Describe::of(
                &fs.iter()
                    .filter_map(|f| f.slot_error_rms)
                    .collect::<Vec<_>>(),
            ),
        });
    }

    let mut string_stability = Vec::new();
    for pair in positions.windows(2) {
        let (a, b) = (&pair[0], &pair[1]);
        let (Some(ra), Some(rb)) = (a.spacing_rms, b.spacing_rms) else {
            continue;
        };
        if b.depth != a.depth + 1 || ra.mean <= 0.0 {
            continue;
        }
        let mut ratios = Vec::new();
        for run in &runs {
            for f in run.followers.iter().filter(|f| f.depth == b.depth) {
                let parent = run.followers.iter().find(|p| p.rover == f.leader);
                if let (Some(rf), Some(rp)) = (f.spacing_rms, parent.and_then(|p| p.spacing_rms)) {
                    if rp > 0.0 {
                        ratios.push(rf / rp);
                    }
                }
            }
        }
        let Some(per_run_ratio) = Describe::of(&ratios) else {
            continue;
        };
        let ratio = rb.mean / ra.mean;
        string_stability.push(Stability {
            from_depth: a.depth,
            to_depth: b.depth,
            mean_rms_from: ra.mean,
            mean_rms_to: rb.mean,
            ratio,
            per_run_ratio,
            stable: ratio <= 1.0,
        });
    }
    let string_stable =
        (!string_stability.is_empty()).then(|| string_stability.iter().all(|s| s.stable));
    Report {
        runs: runs.len(),
        positions,
        string_stability,
        string_stable,
        safety: safety(&runs),
        per_run: runs,
    }
}

fn safety(runs: &[RunFigures]) -> Safety {
    let contacts: Vec<f64> = runs
        .iter()
        .map(|r| r.followers.iter().map(|f| f.contacts).sum::<u64>() as f64)
        .collect();
    let closest: Vec<f64> = runs
        .iter()
        .filter_map(|r| r.closest_pair.as_ref().map(|c| c.distance))
        .collect();
    let all = || runs.iter().flat_map(|r| &r.followers);
    let with_ttc = || all().filter(|f| f.ttc_ticks.is_some());
    let ttc_ticks: u64 = with_ttc().map(|f| f.record_ticks).sum();
    let ttc = |k: usize| {
        (ttc_ticks > 0).then(|| {
            pct(
                with_ttc().filter_map(|f| f.ttc_ticks).map(|t| t[k]).sum(),
                ttc_ticks,
            )
        })
    };
    let with_avoid = || all().filter(|f| f.avoid_ticks.is_some());
    let avoid_of: u64 = with_avoid().map(|f| f.record_ticks).sum();
    Safety {
        contacts_per_run: Describe::of(&contacts).unwrap_or(Describe::EMPTY),
        runs_with_contact: contacts.iter().filter(|&&c| c > 0.0).count(),
        min_pair_distance: Describe::of(&closest),
        ttc_le_0_5_s_pct: ttc(0),
        ttc_le_1_0_s_pct: ttc(1),
        ttc_le_1_5_s_pct: ttc(2),
        avoidance_pct: (avoid_of > 0)
            .then(|| pct(with_avoid().filter_map(|f| f.avoid_ticks).sum(), avoid_of)),
    }
}

/// Reads every input (a run directory or a summary file) and builds the report.
pub fn from_inputs(inputs: &[PathBuf]) -> Result<Report, AnalysisError> {
    if inputs.is_empty() {
        return Err(AnalysisError::Usage(
            "report: give at least one run directory or summary.csv".into(),
        ));
    }
    let runs = inputs
        .iter()
        .map(|p| read_run(p))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(build(runs))
}

fn describe_row(label: &str, d: &Describe) -> String {
    format!(
        "  {label:<16} {:>5} {:>8.2} {} {:>8.2} {:>8.2} {:>8.2} {:>8.2} {:>8.2}\n",
        d.count,
        d.mean,
        cell(d.std, 8, 2),
        d.min,
        d.p25,
        d.p50,
        d.p75,
        d.max
    )
}

/// The report as a printed table.
pub fn table(r: &Report) -> String {
    let mut s = format!("{} run(s)\n", r.runs);
    for p in &r.positions {
        s.push_str(&format!(
            "\nposition {} in the chain ({})\n",
            p.depth,
            p.followers.join(", ")
        ));
        s.push_str(&format!(
            "  {:<16} {:>5} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8}\n",
            "", "count", "mean", "std", "min", "25%", "50%", "75%", "max"
        ));
        s.push_str(&describe_row("in band %", &p.in_band_pct));
        s.push_str(&describe_row("too far %", &p.too_far_pct));
        s.push_str(&describe_row("too close %", &p.too_close_pct));
        match &p.spacing_rms {
            Some(d) => s.push_str(&describe_row("spacing RMS", d)),
            None => s.push_str("  spacing RMS      (no records)\n"),
        }
        if let Some(d) = &p.slot_error_rms {
            s.push_str(&describe_row("slot error RMS", d));
        }
        s.push_str(&describe_row("contacts", &p.contacts));
        if let Some(d) = &p.avoidance_pct {
            s.push_str(&describe_row("in avoidance %", d));
        }
    }
    let sf = &r.safety;
    s.push_str(&format!(
        "\ncontacts between rovers: {} of {} run(s) had one; {:.2} per run (max {})\n",
        sf.runs_with_contact, r.runs, sf.contacts_per_run.mean, sf.contacts_per_run.max
    ));
    match &sf.min_pair_distance {
        Some(d) => s.push_str(&format!(
            "closest two rovers (any pair): {:.2} at worst, per run mean {:.2}\n",
            d.min, d.mean
        )),
        None => s.push_str("closest two rovers (any pair): (some records missing)\n"),
    }
    if let (Some(a), Some(b), Some(c)) = (
        sf.ttc_le_0_5_s_pct,
        sf.ttc_le_1_0_s_pct,
        sf.ttc_le_1_5_s_pct,
    ) {
        s.push_str(&format!(
            "time to collision <= 0.5 s {a:.3} %, <= 1.0 s {b:.3} %, <= 1.5 s {c:.3} % of ticks\n"
        ));
    }
    if let Some(a) = sf.avoidance_pct {
        s.push_str(&format!("safety filter: in avoidance {a:.3} % of ticks\n"));
    }
    if !r.string_stability.is_empty() {
        s.push_str(
            "\nstring stability: spacing-error RMS of position i+1 over position i (<= 1: disturbances do not grow)\n",
        );
        s.push_str(&format!(
            "  {:>4} {:>4} {:>9} {:>9} {:>7}   {:>9} {:>7} {:>7}\n",
            "from", "to", "RMS from", "RMS to", "ratio", "per run: mean", "min", "max"
        ));
        for st in &r.string_stability {
            s.push_str(&format!(
                "  {:>4} {:>4} {:>9.3} {:>9.3} {:>7.3}   {:>13.3} {:>7.3} {:>7.3}\n",
                st.from_depth,
                st.to_depth,
                st.mean_rms_from,
                st.mean_rms_to,
                st.ratio,
                st.per_run_ratio.mean,
                st.per_run_ratio.min,
                st.per_run_ratio.max
            ));
        }
    }
    match r.string_stable {
        Some(true) => s.push_str("string stable: yes (every ratio <= 1)\n"),
        Some(false) => s.push_str("string stable: no (some ratio > 1)\n"),
        None => {}
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn f(rover: &str, leader: &str, depth: usize, rms: f64) -> FollowerFigures {
        FollowerFigures {
            rover: rover.into(),
            leader: leader.into(),
            depth,
            in_band_pct: 50.0 + rms,
            too_far_pct: 50.0 - rms,
            too_close_pct: 0.0,
            spacing_rms: Some(rms),
            contacts: 0,
            record_ticks: 10,
            avoid_ticks: None,
            ttc_ticks: None,
            slot_error_rms: None,
        }
    }

    #[test]
    fn ratios_follow_each_follower_to_its_leader() {
        let runs = vec![
            RunFigures {
                source: "a".into(),
                followers: vec![f("Rover", "Leader", 1, 1.0), f("F2", "Rover", 2, 2.0)],
                closest_pair: None,
            },
            RunFigures {
                source: "b".into(),
                followers: vec![f("Rover", "Leader", 1, 2.0), f("F2", "Rover", 2, 1.0)],
                closest_pair: None,
            },
        ];
        let r = build(runs);
        assert_eq!(r.positions.len(), 2);
        assert_eq!(r.positions[0].in_band_pct.count, 2);
        let st = &r.string_stability[0];
        assert_eq!((st.from_depth, st.to_depth), (1, 2));
        assert!((st.ratio - 1.0).abs() < 1e-12);
        assert!((st.per_run_ratio.mean - 1.25).abs() < 1e-12);
        assert_eq!(r.string_stable, Some(true));
        let text = table(&r);
        assert!(text.contains("position 2 in the chain (F2)"), "{text}");
    }

    /// Two siblings beside each other: the closest pair is the two of them, though neither
    /// is the other's leader; the filter's columns give the shares.
    #[test]
    fn safety_figures_from_the_records_cover_every_pair() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir(dir.path().join("records")).unwrap();
        std::fs::write(
            dir.path().join("summary.csv"),
            "rover,leader,in_band_pct,too_far_pct,too_close_pct,ticks,min_distance,contacts\n\
             A,Leader,100,0,0,2,13,0\nB,Leader,100,0,0,2,13,1\n",
        )
        .unwrap();
        let head = "time,follower_world_cs_x,follower_world_cs_z,follower_compass_heading,\
                    leader_world_cs_x,leader_world_cs_z,distance,max_follower_distance,\
                    min_follower_distance,avoid,ttc";
        std::fs::write(
            dir.path().join("records/A.csv"),
            format!("{head},slot_x,slot_z,slot_error\n0,-3,0,0,0,13,13.3,15,12,none,,-3,0,0.5\n0.1,-3,1,0,0,14,13.3,15,12,slowing,0.8,-3,1,-1.5\n"),
        )
        .unwrap();
        std::fs::write(
            dir.path().join("records/B.csv"),
            format!(
                "{head}\n0,3,0,0,0,13,13.3,15,12,none,1.2\n0.1,2,1,0,0,14,13.3,15,12,stopped,0.4\n"
            ),
        )
        .unwrap();
        let r = from_inputs(&[dir.path().to_path_buf()]).unwrap();
        let c = r.per_run[0].closest_pair.as_ref().unwrap();
        assert_eq!(
            (c.a.as_str(), c.b.as_str(), c.distance, c.at_s),
            ("A", "B", 5.0, 0.1)
        );
        let sf = &r.safety;
        assert_eq!(sf.runs_with_contact, 1);
        assert_eq!(sf.min_pair_distance.unwrap().min, 5.0);
        // 4 ticks: ttc 0.8, 1.2 and 0.4.
        assert_eq!(
            (
                sf.ttc_le_0_5_s_pct,
                sf.ttc_le_1_0_s_pct,
                sf.ttc_le_1_5_s_pct
            ),
            (Some(25.0), Some(50.0), Some(75.0))
        );
        assert_eq!(sf.avoidance_pct, Some(50.0));
        let a = &r.per_run[0].followers[0];
        assert_eq!(
            a.slot_error_rms,
            Some((0.5f64.powi(2) / 2.0 + 1.5f64.powi(2) / 2.0).sqrt())
        );
        assert_eq!(r.per_run[0].followers[1].slot_error_rms, None);
        let text = table(&r);
        assert!(
            text.contains("slot error RMS") && text.contains("in avoidance 50.000 %"),
            "{text}"
        );
        assert!(
            text.contains("closest two rovers (any pair): 5.00"),
            "{text}"
        );
    }
}
