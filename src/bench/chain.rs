//! `convoy bench chain`: the chain run threaded and sequential, side by side, with the ratios.
//!
//! Each case is one `convoy run` child process (embedded simulator, real time, time scale
//! 1), so CPU time and peak RSS are that run's alone; both include the embedded
//! simulator, which lives in the same process. The figures come from the run's
//! `summary.csv`: the last follower's distributions and every follower's counts.
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

use serde::Serialize;

use super::resources::{load_average, wait_with_usage};
use crate::config::Threading;
use crate::record::{read_summary, SummaryRow};

/// Causes are in the messages, not `source`s, so that `{:#}` prints each once.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    #[error("cannot prepare {path}: {cause}")]
    Prepare {
        path: PathBuf,
        cause: std::io::Error,
    },
    #[error("cannot run {exe}: {cause}")]
    Spawn { exe: PathBuf, cause: std::io::Error },
    #[error(
        "the run with {followers} followers, {gap_ms} ms gap, {mode} failed ({status}):\n{stderr}"
    )]
    Run {
        followers: usize,
        gap_ms: f64,
        mode: &'static str,
        status: String,
        stderr: String,
    },
    #[error(transparent)]
    Summary(#[from] crate::record::RecordError),
    #[error("the run with {0} followers wrote an empty summary")]
    EmptySummary(usize),
}

/// What to run.
#[derive(Debug, Clone)]
pub struct ChainOptions {
    /// The `convoy` binary to run each case with (normally this one).
    pub exe: PathBuf,
    pub followers: Vec<usize>,
    pub gaps_ms: Vec<f64>,
    pub modes: Vec<Threading>,
    /// Wall seconds per run.
    pub duration_s: f64,
    /// A sequential run is lengthened to at least `MIN_INTERVALS` ticks, up to this.
    pub max_sequential_s: f64,
    pub period_ms: f64,
    /// Scratch space for configs and outputs; removed case by case.
    pub scratch: PathBuf,
}

/// A sequential run should see at least this many command intervals.
const MIN_INTERVALS: f64 = 6.0;

/// One run: the last follower's distributions, every follower's counts, the process' usage.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ChainCase {
    pub followers: usize,
    pub gap_ms: f64,
    pub mode: &'static str,
    pub period_ms: f64,
    pub wall_s: f64,
    pub command_interval_p50_ms: f64,
    pub command_interval_p99_ms: f64,
    pub command_interval_max_ms: f64,
    /// NaN (null in JSON) when the last follower was never driven by its controller: then
    /// no command used a leader pose (see `last_controlled_pct`).
    pub leader_pose_age_p50_ms: f64,
    pub leader_pose_age_p99_ms: f64,
    pub leader_pose_age_max_ms: f64,
    /// Share of the last follower's commands its controller computed; the rest were
    /// stops (the watchdog's, or for lack of a pose). The sequential baseline cuts a tick
    /// at `io_timeout_ms`, so the tail of a long chain with a gap is stopped every tick.
    pub last_controlled_pct: f64,
    pub tick_latency_p50_ms: f64,
    pub tick_latency_p99_ms: f64,
    pub tick_latency_max_ms: f64,
    /// Over every follower.
    pub commands: u64,
    pub deadline_misses: u64,
    pub deadline_miss_pct: f64,
    /// The fewest commands any follower got, against the ticks the run lasted.
    pub commands_min: u64,
    pub ticks_expected: u64,
    /// Every follower got a command in every tick of the run: a tick sends each follower
    /// at most one, so the fewest commands equal the ticks. (A deadline miss is a
    /// separate figure: two commands in consecutive ticks can lie more than 1.5 periods apart.)
    pub every_tick: bool,
    /// Of the whole process (daemon and embedded simulator).
    pub cpu_s: f64,
    pub cpu_pct_of_one_core: f64,
    pub peak_rss_mb: f64,
    /// The machine's 1-minute load average as the case started: the machine is shared,
    /// and other work on its two cores shows up in the tails.
    pub load_1m: Option<f64>,
}

/// Sequential over threaded, for one N and gap.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ChainRatio {
    pub followers: usize,
    pub gap_ms: f64,
    pub command_interval_p99: f64,
    pub leader_pose_age_p99: f64,
    pub tick_latency_p99: f64,
    pub cpu: f64,
}

/// One target of the issue, checked against the cases that were run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Target {
    pub target: String,
    pub met: bool,
    pub detail: String,
}

#[derive(Debug, Clone, Serialize)]
pub struct ChainReport {
    pub cores: usize,
    pub load_before: Option<[f64; 3]>,
    pub load_after: Option<[f64; 3]>,
    pub duration_s: f64,
    pub max_sequential_s: f64,
    pub cases: Vec<ChainCase>,
    pub ratios: Vec<ChainRatio>,
    pub targets: Vec<Target>,
}

fn mode_name(m: Threading) -> &'static str {
    match m {
        Threading::Threaded => "threaded",
        Threading::Sequential => "sequential",
    }
}

/// Wall seconds a case runs: sequential ticks take (1 + 3N) gaps, so give them enough ticks.
pub fn case_duration_s(o: &ChainOptions, followers: usize, gap_ms: f64, mode: Threading) -> f64 {
    match mode {
        Threading::Threaded => o.duration_s,
        Threading::Sequential => {
            let tick_s = ((1 + 3 * followers) as f64 * gap_ms / 1000.0).max(o.period_ms / 1000.0);
            o.duration_s
                .max((MIN_INTERVALS * tick_s).min(o.max_sequential_s))
        }
    }
}

fn config_text(
    followers: usize,
    gap_ms: f64,
    mode: Threading,
    period_ms: f64,
    duration_s: f64,
) -> String {
    format!(
        "[simulator]\nbase_port = 0\ntime_scale = 1\nmin_message_gap_ms = {gap_ms}\n\
         [control]\nperiod_ms = {period_ms}\n\
         [daemon]\nthreading = \"{}\"\n\
         [run]\nduration_s = {duration_s}\nseed = 1\n\
         [convoy]\nfollowers = {followers}\n",
        mode_name(mode)
    )
}

/// Runs one case in a child process and reads its summary.
pub fn run_case(
    o: &ChainOptions,
    followers: usize,
    gap_ms: f64,
    mode: Threading,
) -> Result<ChainCase, BenchError> {
    let wall_s = case_duration_s(o, followers, gap_ms, mode);
    let load_1m = load_average().map(|l| l[0]);
    let dir = o
        .scratch
        .join(format!("n{followers}-gap{gap_ms}-{}", mode_name(mode)));
    let prepare = |path: &Path, cause| BenchError::Prepare {
        path: path.to_path_buf(),
        cause,
    };
    std::fs::create_dir_all(&dir).map_err(|e| prepare(&dir, e))?;
    let cfg = dir.join("chain.toml");
    std::fs::write(
        &cfg,
        config_text(followers, gap_ms, mode, o.period_ms, wall_s),
    )
    .map_err(|e| prepare(&cfg, e))?;
    let out = dir.join("out");
    let stderr_path = dir.join("stderr.txt");
    let stderr = std::fs::File::create(&stderr_path).map_err(|e| prepare(&stderr_path, e))?;
    let mut child = Command::new(&o.exe)
        .arg("run")
        .arg(&cfg)
        .arg("--out")
        .arg(&out)
        .env("RUST_LOG", "warn")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(stderr)
        .spawn()
        .map_err(|cause| BenchError::Spawn {
            exe: o.exe.clone(),
            cause,
        })?;
    // A tick in progress when the run ends still finishes: allow one long tick and start-up.
    let timeout = Duration::from_secs_f64(wall_s * 2.0 + 60.0);
    let (status, usage) =
        wait_with_usage(&mut child, timeout).map_err(|cause| BenchError::Spawn {
            exe: o.exe.clone(),
            cause,
        })?;
    if !status.success() {
        return Err(BenchError::Run {
            followers,
            gap_ms,
            mode: mode_name(mode),
            status: status.to_string(),
            stderr: std::fs::read_to_string(&stderr_path).unwrap_or_default(),
        });
    }
    let rows = read_summary(&out.join("summary.csv"))?;
    let _ = std::fs::remove_dir_all(&dir);
    summarize(
        followers,
        gap_ms,
        mode,
        o.period_ms,
        wall_s,
        &rows,
        usage.cpu_s,
        usage.peak_rss_bytes,
    )
    .map(|c| ChainCase { load_1m, ..c })
    .ok_or(BenchError::EmptySummary(followers))
}

#[allow(clippy::too_many_arguments)]
fn summarize(
    followers: usize,
    gap_ms: f64,
    mode: Threading,
    period_ms: f64,
    wall_s: f64,
    rows: &[SummaryRow],
    cpu_s: f64,
    peak_rss_bytes: u64,
) -> Option<ChainCase> {
    let last = rows.last()?;
    // No controlled tick, no age: a 0 would read as no lag at all.
    let age = |v: f64| if last.ticks > 0 { v } else { f64::NAN };
    let commands: u64 = rows.iter().map(|r| r.commands).sum();
    let deadline_misses: u64 = rows.iter().map(|r| r.deadline_misses).sum();
    let commands_min = rows.iter().map(|r| r.commands).min().unwrap_or(0);
    let ticks_expected = (wall_s * 1000.0 / period_ms).floor() as u64;
    Some(ChainCase {
        followers,
        gap_ms,
        mode: mode_name(mode),
        period_ms,
        wall_s,
        command_interval_p50_ms: last.command_interval_p50_ms,
        command_interval_p99_ms: last.command_interval_p99_ms,
        command_interval_max_ms: last.command_interval_max_ms,
        leader_pose_age_p50_ms: age(last.leader_pose_age_p50_ms),
        leader_pose_age_p99_ms: age(last.leader_pose_age_p99_ms),
        leader_pose_age_max_ms: age(last.leader_pose_age_max_ms),
        last_controlled_pct: if last.commands > 0 {
            100.0 * last.ticks as f64 / last.commands as f64
        } else {
            0.0
        },
        tick_latency_p50_ms: last.tick_latency_p50_ms,
        tick_latency_p99_ms: last.tick_latency_p99_ms,
        tick_latency_max_ms: last.tick_latency_max_ms,
        commands,
        deadline_misses,
        deadline_miss_pct: if commands > 0 {
            100.0 * deadline_misses as f64 / commands as f64
        } else {
            0.0
        },
        commands_min,
        ticks_expected,
        every_tick: commands_min >= ticks_expected,
        cpu_s,
        cpu_pct_of_one_core: 100.0 * cpu_s / wall_s,
        peak_rss_mb: peak_rss_bytes as f64 / (1024.0 * 1024.0),
        load_1m: None,
    })
}

/// Runs every case, N by N, each gap, each mode; `progress` hears of each case as it ends.
pub fn run(
    o: &ChainOptions,
    mut progress: impl FnMut(&ChainCase),
) -> Result<ChainReport, BenchError> {
    let load_before = load_average();
    let mut cases = Vec::new();
    for &n in &o.followers {
        for &gap in &o.gaps_ms {
            for &mode in &o.modes {
                let c = run_case(o, n, gap, mode)?;
                progress(&c);
                cases.push(c);
            }
        }
    }
    let _ = std::fs::remove_dir_all(&o.scratch);
    let ratios = ratios(&cases);
    let targets = targets(&cases, o.period_ms);
    Ok(ChainReport {
        cores: std::thread::available_parallelism().map_or(1, |n| n.get()),
        load_before,
        load_after: load_average(),
        duration_s: o.duration_s,
        max_sequential_s: o.max_sequential_s,
        cases,
        ratios,
        targets,
    })
}

fn find<'a>(cases: &'a [ChainCase], n: usize, gap: f64, mode: &str) -> Option<&'a ChainCase> {
    cases
        .iter()
        .find(|c| c.followers == n && c.gap_ms == gap && c.mode == mode)
}

fn ratio(a: f64, b: f64) -> f64 {
    if b > 0.0 {
        a / b
    } else {
        f64::NAN
    }
}

pub fn ratios(cases: &[ChainCase]) -> Vec<ChainRatio> {
    cases
        .iter()
        .filter(|t| t.mode == "threaded")
        .filter_map(|t| {
            let s = find(cases, t.followers, t.gap_ms, "sequential")?;
            Some(ChainRatio {
                followers: t.followers,
                gap_ms: t.gap_ms,
                command_interval_p99: ratio(s.command_interval_p99_ms, t.command_interval_p99_ms),
                leader_pose_age_p99: ratio(s.leader_pose_age_p99_ms, t.leader_pose_age_p99_ms),
                tick_latency_p99: ratio(s.tick_latency_p99_ms, t.tick_latency_p99_ms),
                cpu: ratio(s.cpu_s, t.cpu_s),
            })
        })
        .collect()
}

/// The targets that the cases run can answer.
pub fn targets(cases: &[ChainCase], period_ms: f64) -> Vec<Target> {
    let mut out = Vec::new();
    let threaded = |gap: f64| -> Vec<&ChainCase> {
        cases
            .iter()
            .filter(|c| c.mode == "threaded" && c.gap_ms == gap && c.followers <= 64)
            .collect()
    };
    let gap10 = threaded(10.0);
    if let Some(worst) = gap10.iter().max_by(|a, b| {
        a.command_interval_p99_ms
            .total_cmp(&b.command_interval_p99_ms)
    }) {
        out.push(Target {
            target: "threaded p99 command interval within 10 % of the period at every N <= 64, 10 ms gap".into(),
            met: worst.command_interval_p99_ms <= 1.1 * period_ms,
            detail: format!(
                "worst {:.1} ms at N={} (limit {:.1} ms)",
                worst.command_interval_p99_ms,
                worst.followers,
                1.1 * period_ms
            ),
        });
    }
    let mut seq10: Vec<&ChainCase> = cases
        .iter()
        .filter(|c| c.mode == "sequential" && c.gap_ms == 10.0)
        .collect();
    seq10.sort_by_key(|c| c.followers);
    if seq10.len() >= 2 {
        // Judged on the typical interval (p50), which the message gaps set; one stall of
        // a busy machine can lift a p99 of short chains above a longer chain's.
        let grows = seq10
            .windows(2)
            .all(|w| w[1].command_interval_p50_ms >= w[0].command_interval_p50_ms);
        let (first, last) = (seq10[0], seq10[seq10.len() - 1]);
        let figures: Vec<String> = seq10
            .iter()
            .map(|c| {
                format!(
                    "N={}: {:.0}/{:.0}",
                    c.followers, c.command_interval_p50_ms, c.command_interval_p99_ms
                )
            })
            .collect();
        out.push(Target {
            target:
                "sequential command interval grows with N, 10 ms gap (p50 never falls as N grows)"
                    .into(),
            met: grows && last.command_interval_p99_ms > first.command_interval_p99_ms,
            detail: format!("p50/p99 {} ms", figures.join(", ")),
        });
    }
    // The targets are at a 10 ms gap; with none, ages are a fraction of a
    // millisecond and their ratio says little, so there the target is the 5 ms bound.
    {
        let gap = 10.0;
        // Flat to N=256: each of the long chains that was run against N=2.
        for n in [64, 128, 256] {
            if let (Some(a), Some(b)) = (
                find(cases, 2, gap, "threaded"),
                find(cases, n, gap, "threaded"),
            ) {
                out.push(Target {
                    target: format!(
                        "threaded p99 leader-pose age flat in N: N={n} within 1.5x of N=2, {gap} ms gap"
                    ),
                    met: b.leader_pose_age_p99_ms <= 1.5 * a.leader_pose_age_p99_ms,
                    detail: format!(
                        "N=2 {:.2} ms, N={n} {:.2} ms ({:.2}x)",
                        a.leader_pose_age_p99_ms,
                        b.leader_pose_age_p99_ms,
                        ratio(b.leader_pose_age_p99_ms, a.leader_pose_age_p99_ms)
                    ),
                });
            }
        }
    }
    let gap0 = threaded(0.0);
    if let Some(worst) = gap0.iter().max_by(|a, b| {
        a.leader_pose_age_p99_ms
            .total_cmp(&b.leader_pose_age_p99_ms)
    }) {
        out.push(Target {
            target: "threaded p99 leader-pose age under 5 ms with no gap, every N <= 64".into(),
            met: worst.leader_pose_age_p99_ms < 5.0,
            detail: format!(
                "worst {:.2} ms at N={}",
                worst.leader_pose_age_p99_ms, worst.followers
            ),
        });
    }
    if let (Some(t), Some(s)) = (
        find(cases, 16, 10.0, "threaded"),
        find(cases, 16, 10.0, "sequential"),
    ) {
        let r = ratio(s.command_interval_p99_ms, t.command_interval_p99_ms);
        out.push(Target {
            target: "N=16, 10 ms gap: sequential p99 command interval at least 4x the threaded one"
                .into(),
            met: r >= 4.0,
            detail: format!(
                "sequential {:.1} ms, threaded {:.1} ms ({r:.2}x)",
                s.command_interval_p99_ms, t.command_interval_p99_ms
            ),
        });
    }
    for c in cases
        .iter()
        .filter(|c| c.followers >= 256 && c.mode == "threaded")
    {
        out.push(Target {
            target: format!(
                "{} followers, {} ms gap: under 1 % deadline misses, peak RSS under 64 MB, a command every tick",
                c.followers, c.gap_ms
            ),
            met: c.deadline_miss_pct < 1.0 && c.peak_rss_mb < 64.0 && c.every_tick,
            detail: format!(
                "misses {:.3} %, peak RSS {:.1} MB, fewest commands {} of {} ticks",
                c.deadline_miss_pct, c.peak_rss_mb, c.commands_min, c.ticks_expected
            ),
        });
    }
    out
}

/// The header of the cases table.
pub fn case_header() -> String {
    format!(
        "{:>4} {:>4} {:<10} {:>6} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>7} {:>7} {:>6} {:>6} {:>6} {:>5} {:>6}\n",
        "N", "gap", "mode", "wall s", "cmd p50", "cmd p99", "age p50", "age p99", "lat p50", "lat p99",
        "misses", "miss %", "every", "cpu s", "rss MB", "load", "ctl %"
    )
}

pub fn case_line(c: &ChainCase) -> String {
    format!(
        "{:>4} {:>4} {:<10} {:>6.1} {:>8.1} {:>8.1} {:>8.2} {:>8.2} {:>8.2} {:>8.2} {:>7} {:>7.2} {:>6} {:>6.2} {:>6.1} {:>5} {:>6.1}\n",
        c.followers,
        c.gap_ms,
        c.mode,
        c.wall_s,
        c.command_interval_p50_ms,
        c.command_interval_p99_ms,
        c.leader_pose_age_p50_ms,
        c.leader_pose_age_p99_ms,
        c.tick_latency_p50_ms,
        c.tick_latency_p99_ms,
        c.deadline_misses,
        c.deadline_miss_pct,
        if c.every_tick { "yes" } else { "no" },
        c.cpu_s,
        c.peak_rss_mb,
        c.load_1m.map_or("-".to_string(), |l| format!("{l:.1}")),
        c.last_controlled_pct
    )
}

/// The ratios and targets, after the cases.
pub fn tail(r: &ChainReport) -> String {
    let mut s = String::new();
    if !r.ratios.is_empty() {
        s.push_str("\nsequential / threaded (p99 of the last follower)\n");
        s.push_str(&format!(
            "{:>4} {:>4} {:>12} {:>12} {:>12} {:>8}\n",
            "N", "gap", "cmd interval", "leader age", "tick lat", "cpu"
        ));
        for x in &r.ratios {
            s.push_str(&format!(
                "{:>4} {:>4} {:>11.2}x {:>11.2}x {:>11.2}x {:>7.2}x\n",
                x.followers,
                x.gap_ms,
                x.command_interval_p99,
                x.leader_pose_age_p99,
                x.tick_latency_p99,
                x.cpu
            ));
        }
    }
    if !r.targets.is_empty() {
        s.push_str("\ntargets\n");
        for t in &r.targets {
            s.push_str(&format!(
                "[{}] {}: {}\n",
                if t.met { "met" } else { "NOT MET" },
                t.target,
                t.detail
            ));
        }
    }
    let load = |l: Option<[f64; 3]>| {
        l.map_or("unknown".to_string(), |[a, b, c]| {
            format!("{a:.2} {b:.2} {c:.2}")
        })
    };
    s.push_str(&format!(
        "\n{} cores; load average before {}, after {}. Times in ms; cmd = command interval, age = leader-pose age\n\
         (command sent minus leader pose sampled), lat = tick latency (own pose request to command); misses and\n\
         miss % over every follower; cpu and rss of the whole process, embedded simulator included;\n\
         load: the machine's 1-minute load average as the case started; ctl %: share of the last\n\
         follower's commands its controller computed (the rest were stops; its ages are NaN without any).\n",
        r.cores,
        load(r.load_before),
        load(r.load_after)
    ));
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn opts() -> ChainOptions {
        ChainOptions {
            exe: PathBuf::from("convoy"),
            followers: vec![2, 64],
            gaps_ms: vec![0.0, 10.0],
            modes: vec![Threading::Threaded, Threading::Sequential],
            duration_s: 5.0,
            max_sequential_s: 15.0,
            period_ms: 100.0,
            scratch: PathBuf::from("/tmp"),
        }
    }

    #[test]
    fn sequential_runs_get_enough_ticks_but_are_capped() {
        let o = opts();
        assert_eq!(case_duration_s(&o, 64, 10.0, Threading::Threaded), 5.0);
        assert_eq!(case_duration_s(&o, 2, 10.0, Threading::Sequential), 5.0);
        // 193 messages of 10 ms: 1.93 s a tick, six of them.
        let d = case_duration_s(&o, 64, 10.0, Threading::Sequential);
        assert!((d - 11.58).abs() < 1e-9, "{d}");
        assert_eq!(case_duration_s(&o, 256, 10.0, Threading::Sequential), 15.0);
        assert_eq!(case_duration_s(&o, 256, 0.0, Threading::Sequential), 5.0);
    }

    #[test]
    fn the_case_config_is_a_valid_chain() {
        let text = config_text(16, 10.0, Threading::Sequential, 100.0, 5.0);
        let cfg = crate::config::parse(&text, "bench").unwrap();
        assert_eq!(cfg.topology.rovers.len(), 17);
        assert_eq!(cfg.daemon.threading, Threading::Sequential);
        assert_eq!(cfg.simulator.min_message_gap, Duration::from_millis(10));
        assert_eq!(cfg.run.duration_s, Some(5.0));
    }

    fn case(n: usize, gap: f64, mode: &'static str, cmd_p99: f64, age_p99: f64) -> ChainCase {
        ChainCase {
            followers: n,
            gap_ms: gap,
            mode,
            period_ms: 100.0,
            wall_s: 5.0,
            command_interval_p50_ms: 100.0,
            command_interval_p99_ms: cmd_p99,
            command_interval_max_ms: cmd_p99,
            leader_pose_age_p50_ms: age_p99,
            leader_pose_age_p99_ms: age_p99,
            leader_pose_age_max_ms: age_p99,
            last_controlled_pct: 100.0,
            tick_latency_p50_ms: 1.0,
            tick_latency_p99_ms: 2.0,
            tick_latency_max_ms: 2.0,
            commands: 100,
            deadline_misses: 0,
            deadline_miss_pct: 0.0,
            commands_min: 50,
            ticks_expected: 50,
            every_tick: true,
            cpu_s: 1.0,
            cpu_pct_of_one_core: 20.0,
            peak_rss_mb: 10.0,
            load_1m: Some(1.0),
        }
    }

    #[test]
    fn a_last_follower_that_was_only_stopped_has_no_age() {
        use crate::band::Tally;
        use crate::record::GainColumns;
        let mut row = SummaryRow::new(
            "Follower64",
            "Follower63",
            &Tally::default(),
            0.0,
            0.0,
            GainColumns::default(),
        );
        row.commands = 10;
        let c = summarize(
            64,
            10.0,
            Threading::Sequential,
            100.0,
            10.0,
            &[row],
            1.0,
            1 << 20,
        )
        .unwrap();
        assert!(c.leader_pose_age_p99_ms.is_nan());
        assert_eq!(c.last_controlled_pct, 0.0);
        // And JSON says so with a null, not a 0 that would read as no lag.
        let v = serde_json::to_value(&c).unwrap();
        assert!(v["leader_pose_age_p99_ms"].is_null(), "{v}");
    }

    #[test]
    fn targets_judge_the_figures() {
        let cases = vec![
            case(2, 10.0, "threaded", 104.0, 20.0),
            case(2, 10.0, "sequential", 110.0, 50.0),
            case(16, 10.0, "threaded", 105.0, 21.0),
            case(16, 10.0, "sequential", 500.0, 50.0),
            case(64, 10.0, "threaded", 120.0, 35.0),
            case(64, 10.0, "sequential", 1900.0, 50.0),
        ];
        let t = targets(&cases, 100.0);
        let met = |prefix: &str| {
            t.iter()
                .find(|x| x.target.starts_with(prefix))
                .unwrap_or_else(|| panic!("no target {prefix}: {t:?}"))
                .met
        };
        assert!(!met("threaded p99 command interval"), "120 ms is over 110");
        assert!(met("sequential command interval grows"));
        // A p99 outlier of a short chain does not hide the growth; a falling p50 would.
        let mut noisy = cases.clone();
        noisy[1].command_interval_p99_ms = 300.0;
        assert!(targets(&noisy, 100.0)
            .iter()
            .any(|x| x.target.starts_with("sequential command interval grows") && x.met));
        noisy[3].command_interval_p50_ms = 90.0;
        assert!(targets(&noisy, 100.0)
            .iter()
            .any(|x| x.target.starts_with("sequential command interval grows") && !x.met));
        assert!(!met("threaded p99 leader-pose age flat"), "35 > 1.5 x 20");
        assert!(met("N=16"));
        // The long chains are judged against N=2 too, each on its own.
        let mut long = cases.clone();
        long.push(case(256, 10.0, "threaded", 104.0, 29.0));
        let flat256 = targets(&long, 100.0)
            .into_iter()
            .find(|x| x.target.contains("N=256 within 1.5x"))
            .expect("no N=256 target");
        assert!(flat256.met, "29 <= 1.5 x 20: {flat256:?}");
        let r = ratios(&cases);
        assert_eq!(r.len(), 3);
        assert!((r[1].command_interval_p99 - 500.0 / 105.0).abs() < 1e-9);
        assert!(tail(&ChainReport {
            cores: 2,
            load_before: None,
            load_after: None,
            duration_s: 5.0,
            max_sequential_s: 15.0,
            cases: cases.clone(),
            ratios: r,
            targets: t,
        })
        .contains("NOT MET"));
    }
}
