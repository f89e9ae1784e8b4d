//! `convoy bench fleet`, the service's own load test: many convoys in one service (one
//! [`Service`], as `convoy serve` holds them, each on its own embedded simulator, real time), against one convoy alone
//! measured in the same invocation just before: deadline misses and the leader-pose age of
//! each, and their ratio.
//!
//! The figures are every convoy's `summary.csv` rows, as `Service::stop` hands them back;
//! the age compared is each convoy's last follower's p99 (the end of the chain, where the
//! lag is largest), the worst convoy against the lone one. It lives here, not in
//! `src/bench`, so that the benchmarks (which the tuner's `bench episodes` uses) stay below
//! the service in the layers.
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use serde::Serialize;

use super::{Service, ServiceError};
use crate::bench::resources::load_average;
use crate::record::SummaryRow;

#[derive(Debug, thiserror::Error)]
pub enum FleetError {
    #[error("cannot prepare {path}: {cause}")]
    Prepare {
        path: PathBuf,
        cause: std::io::Error,
    },
    #[error(transparent)]
    Service(#[from] ServiceError),
    #[error("convoy {0} stopped with no summary ({1})")]
    Empty(String, String),
}

/// What to run.
#[derive(Debug, Clone)]
pub struct FleetOptions {
    pub convoys: usize,
    pub followers: usize,
    pub gap_ms: f64,
    pub period_ms: f64,
    /// Wall seconds each phase drives (the lone convoy, then all of them).
    pub duration_s: f64,
    /// Configs and records; removed at the end.
    pub scratch: PathBuf,
}

/// One phase: `convoys` convoys driving at once.
#[derive(Debug, Clone, Serialize)]
pub struct Phase {
    pub convoys: usize,
    pub followers: usize,
    /// Wall seconds from the first start to the last stop.
    pub wall_s: f64,
    pub commands: u64,
    pub deadline_misses: u64,
    pub deadline_miss_pct: f64,
    /// Per convoy, its last follower's p99 leader-pose age, ms; lowest first.
    pub last_age_p99_ms: Vec<f64>,
    /// The worst follower's p99 command interval anywhere, ms.
    pub command_interval_p99_max_ms: f64,
    /// Threads and resident memory of this process with every convoy up.
    pub threads: Option<u64>,
    pub rss_mb: Option<f64>,
    pub load_1m: Option<f64>,
}

impl Phase {
    pub fn worst_age_p99_ms(&self) -> f64 {
        self.last_age_p99_ms.last().copied().unwrap_or(f64::NAN)
    }

    pub fn median_age_p99_ms(&self) -> f64 {
        let v = &self.last_age_p99_ms;
        if v.is_empty() {
            f64::NAN
        } else {
            v[v.len() / 2]
        }
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct FleetReport {
    pub cores: usize,
    pub gap_ms: f64,
    pub period_ms: f64,
    pub duration_s: f64,
    pub one: Phase,
    pub many: Phase,
    /// The worst convoy's last-follower p99 age over the lone convoy's.
    pub age_ratio: f64,
    pub targets: Vec<crate::bench::chain::Target>,
}

fn config_text(o: &FleetOptions, seed: usize) -> String {
    format!(
        "[simulator]\nbase_port = 0\ntime_scale = 1\nmin_message_gap_ms = {}\n\
         [control]\nperiod_ms = {}\n\
         [daemon]\nthreading = \"threaded\"\n\
         [run]\nseed = {seed}\n\
         [convoy]\nfollowers = {}\n",
        o.gap_ms, o.period_ms, o.followers
    )
}

/// `Threads:` and `VmRSS:` of this process, from /proc.
fn threads_and_rss() -> (Option<u64>, Option<f64>) {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let field = |name: &str| {
        status
            .lines()
            .find_map(|l| l.strip_prefix(name))
            .and_then(|v| v.split_whitespace().next())
            .and_then(|v| v.parse::<u64>().ok())
    };
    (
        field("Threads:"),
        field("VmRSS:").map(|kb| kb as f64 / 1024.0),
    )
}

/// Stops every convoy still in the service when dropped: whatever way a phase ends (an
/// error part way, a panic), no convoy it started drives on.
struct StopAll<'a>(&'a Service);

impl Drop for StopAll<'_> {
    fn drop(&mut self) {
        self.0.stop_all();
    }
}

/// Starts `n` convoys in one service, lets them drive `duration_s`, stops them all.
fn phase(o: &FleetOptions, n: usize, dir: &Path) -> Result<Phase, FleetError> {
    std::fs::create_dir_all(dir).map_err(|e| FleetError::Prepare {
        path: dir.to_path_buf(),
        cause: e,
    })?;
    phase_in(&Service::new(dir.join("out"), None), o, n, dir)
}

/// [`phase`] in `svc`, which holds no convoy when it returns.
fn phase_in(svc: &Service, o: &FleetOptions, n: usize, dir: &Path) -> Result<Phase, FleetError> {
    let prepare = |path: &Path, cause| FleetError::Prepare {
        path: path.to_path_buf(),
        cause,
    };
    let _stop_all = StopAll(svc);
    let load_1m = load_average().map(|l| l[0]);
    let t0 = Instant::now();
    let mut names = Vec::new();
    for i in 0..n {
        let name = format!("c{i:02}");
        let cfg = dir.join(format!("{name}.toml"));
        std::fs::write(&cfg, config_text(o, i + 1)).map_err(|e| prepare(&cfg, e))?;
        svc.start(&cfg, Some(&name))?;
        names.push(name);
    }
    std::thread::sleep(Duration::from_secs_f64(o.duration_s));
    let (threads, rss_mb) = threads_and_rss();
    // Stopped one by one: the later ones drive a little longer, which only adds ticks.
    let mut rows: Vec<(String, Vec<SummaryRow>)> = Vec::new();
    for name in &names {
        let s = svc.stop(name)?;
        if s.followers.is_empty() {
            return Err(FleetError::Empty(name.clone(), s.state));
        }
        rows.push((name.clone(), s.followers));
    }
    let wall_s = t0.elapsed().as_secs_f64();
    let all = || rows.iter().flat_map(|(_, r)| r.iter());
    let commands: u64 = all().map(|r| r.commands).sum();
    let deadline_misses: u64 = all().map(|r| r.deadline_misses).sum();
    let mut last_age_p99_ms: Vec<f64> = rows
        .iter()
        .filter_map(|(_, r)| r.last().map(|l| l.leader_pose_age_p99_ms))
        .collect();
    last_age_p99_ms.sort_by(f64::total_cmp);
    Ok(Phase {
        convoys: n,
        followers: o.followers,
        wall_s,
        commands,
        deadline_misses,
        deadline_miss_pct: if commands > 0 {
            100.0 * deadline_misses as f64 / commands as f64
        } else {
            0.0
        },
        last_age_p99_ms,
        command_interval_p99_max_ms: all()
            .map(|r| r.command_interval_p99_ms)
            .fold(f64::NAN, f64::max),
        threads,
        rss_mb,
        load_1m,
    })
}

/// The lone convoy, then all of them, in this process.
pub fn run(o: &FleetOptions) -> Result<FleetReport, FleetError> {
    let one = phase(o, 1, &o.scratch.join("one"));
    let many = one.and_then(|one| Ok((one, phase(o, o.convoys, &o.scratch.join("many"))?)));
    let _ = std::fs::remove_dir_all(&o.scratch);
    let (one, many) = many?;
    let age_ratio = many.worst_age_p99_ms() / one.worst_age_p99_ms();
    let targets = vec![
        crate::bench::chain::Target {
            target: format!(
                "{} convoys of {}: under 1 % deadline misses",
                o.convoys, o.followers
            ),
            met: many.deadline_miss_pct < 1.0,
            detail: format!(
                "{:.3} % ({} of {} commands)",
                many.deadline_miss_pct, many.deadline_misses, many.commands
            ),
        },
        crate::bench::chain::Target {
            target: "leader-pose age p99 within 1.5x of one convoy's (each convoy's last follower, the worst convoy)".into(),
            met: age_ratio <= 1.5,
            detail: format!(
                "one {:.2} ms, worst of {} {:.2} ms (median {:.2} ms): {age_ratio:.2}x",
                one.worst_age_p99_ms(),
                o.convoys,
                many.worst_age_p99_ms(),
                many.median_age_p99_ms()
            ),
        },
    ];
    Ok(FleetReport {
        cores: std::thread::available_parallelism().map_or(1, |n| n.get()),
        gap_ms: o.gap_ms,
        period_ms: o.period_ms,
        duration_s: o.duration_s,
        one,
        many,
        age_ratio,
        targets,
    })
}

/// The two phases side by side, then the targets.
pub fn table(r: &FleetReport) -> String {
    let mut s = format!(
        "{:>7} {:>9} {:>6} {:>9} {:>7} {:>8} {:>12} {:>12} {:>12} {:>7} {:>7} {:>5}\n",
        "convoys",
        "followers",
        "wall s",
        "commands",
        "misses",
        "miss %",
        "age p99 med",
        "age p99 max",
        "cmd p99 max",
        "threads",
        "rss MB",
        "load"
    );
    let opt = |v: Option<f64>, p: usize| v.map_or("-".to_string(), |v| format!("{v:.p$}"));
    for p in [&r.one, &r.many] {
        s.push_str(&format!(
            "{:>7} {:>9} {:>6.1} {:>9} {:>7} {:>8.3} {:>12.2} {:>12.2} {:>12.1} {:>7} {:>7} {:>5}\n",
            p.convoys,
            p.followers,
            p.wall_s,
            p.commands,
            p.deadline_misses,
            p.deadline_miss_pct,
            p.median_age_p99_ms(),
            p.worst_age_p99_ms(),
            p.command_interval_p99_max_ms,
            p.threads.map_or("-".to_string(), |t| t.to_string()),
            opt(p.rss_mb, 1),
            opt(p.load_1m, 1),
        ));
    }
    s.push_str(&format!(
        "\nage ratio (worst of {} / one): {:.2}x\n\ntargets\n",
        r.many.convoys, r.age_ratio
    ));
    for t in &r.targets {
        s.push_str(&format!(
            "[{}] {}: {}\n",
            if t.met { "met" } else { "NOT MET" },
            t.target,
            t.detail
        ));
    }
    s.push_str(&format!(
        "\n{} cores; {} ms gap, {} ms period, {} s per phase, real time, each convoy on its own embedded\n\
         simulator in this process. age = leader-pose age (command sent minus the leader's pose sampled) of\n\
         each convoy's last follower, p99, median and worst over the convoys; misses over every follower;\n\
         threads and rss of this process with every convoy up; load: 1-minute load average at the start.\n",
        r.cores, r.gap_ms, r.period_ms, r.duration_s
    ));
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_convoy_config_is_a_valid_chain_with_the_gap() {
        let o = FleetOptions {
            convoys: 16,
            followers: 16,
            gap_ms: 10.0,
            period_ms: 100.0,
            duration_s: 1.0,
            scratch: PathBuf::from("/tmp"),
        };
        let cfg = crate::config::parse(&config_text(&o, 3), "fleet").unwrap();
        assert_eq!(cfg.topology.rovers.len(), 17);
        assert_eq!(cfg.simulator.min_message_gap, Duration::from_millis(10));
        assert_eq!(cfg.run.seed, 3);
    }

    /// A phase that fails after its first convoy started stops it (the guard every exit
    /// path of `phase_in` goes through; a failed stop used to leave the rest driving).
    #[test]
    fn a_phase_that_fails_part_way_stops_every_convoy_it_started() {
        let dir = tempfile::tempdir().unwrap();
        let o = FleetOptions {
            convoys: 2,
            followers: 1,
            gap_ms: 0.0,
            period_ms: 100.0,
            duration_s: 0.1,
            scratch: dir.path().to_path_buf(),
        };
        // The second convoy's config cannot be written: a directory stands in its place.
        std::fs::create_dir_all(dir.path().join("c01.toml")).unwrap();
        let svc = Service::new(dir.path().join("out"), None);
        let e = phase_in(&svc, &o, 2, dir.path()).unwrap_err();
        assert!(
            matches!(&e, FleetError::Prepare { path, .. } if path.ends_with("c01.toml")),
            "{e}"
        );
        // c00 started (its records are there), and nothing is left running.
        assert!(dir.path().join("out/c00/records").is_dir());
        assert!(svc.list().is_empty(), "{:?}", svc.list());
    }
}
