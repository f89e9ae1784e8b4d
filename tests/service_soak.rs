//! `convoy serve` soaked: one convoy at a high time scale runs hours of simulated time with
//! its records rotating, while other convoys are started and stopped through the API in a loop;
//! the daemon's resident memory, threads and open files, sampled from /proc after every
//! stop, stay flat; every kept rotation has its summary beside it and every convoy its
//! `summary.csv`.
//!
//! Flat means: the samples after a warm-up (the first fifth) are cut in quarters, and the
//! last quarter's maximum is at most the first quarter's plus a small margin (threads and
//! file descriptors: what the steady convoy's gzip threads can hold at one instant; memory:
//! 10 % plus 2 MiB). A leak of one thread or one file per start/stop cycle fails; memory only
//! past about 200 kB a cycle at CI's 40 cycles (the longer run below tells smaller leaks).
//!
//! `CONVOY_SOAK_SIM_HOURS` (default 2) sets the simulated hours the steady convoy must run,
//! `CONVOY_SOAK_CYCLES` (default 40) the start/stop cycles, at least; the longer run of
//! README ("Running it as a service"): `CONVOY_SOAK_SIM_HOURS=12 CONVOY_SOAK_CYCLES=400 cargo
//! test --test service_soak -- --nocapture` (about 2 minutes in a debug build).
mod common;

use std::path::Path;
use std::time::{Duration, Instant};

use common::serve::Serve;
use common::*;
use serde_json::json;

/// The steady convoy's followers; each may have one rotation being gzipped on a thread of
/// its own (one thread, two files) at a sampling instant.
const STEADY_FOLLOWERS: usize = 2;

/// The steady convoy's time scale.
const STEADY_TIME_SCALE: f64 = 400.0;

/// Longest the test may take beyond the wall time its simulated hours need: past it, it
/// fails and says how far it got.
const WALL_SLACK: Duration = Duration::from_secs(180);

#[derive(Debug, Clone, Copy)]
struct Sample {
    rss_kb: u64,
    threads: u64,
    fds: u64,
}

fn sample(pid: u32) -> Sample {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    let field = |name: &str| -> u64 {
        status
            .lines()
            .find_map(|l| l.strip_prefix(name))
            .and_then(|v| v.split_whitespace().next())
            .and_then(|v| v.parse().ok())
            .unwrap_or_else(|| panic!("no {name} in /proc/{pid}/status"))
    };
    Sample {
        rss_kb: field("VmRSS:"),
        threads: field("Threads:"),
        fds: std::fs::read_dir(format!("/proc/{pid}/fd"))
            .unwrap()
            .count() as u64,
    }
}

/// The first and last quarters' maxima of the samples after the warm-up.
fn quarters(xs: &[u64]) -> (u64, u64) {
    let after = &xs[xs.len() / 5..];
    let q = (after.len() / 4).max(1);
    let first = after[..q].iter().copied().max().unwrap_or(0);
    let last = after[after.len() - q..].iter().copied().max().unwrap_or(0);
    (first, last)
}

fn files(dir: &Path, suffix: &str) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .filter(|n| n.ends_with(suffix))
        .collect();
    v.sort();
    v
}

#[test]
fn memory_threads_and_files_stay_flat_over_hours_of_starts_and_stops() {
    // The knobs only lengthen the soak: never less than CI's.
    let sim_hours: f64 = env_or("CONVOY_SOAK_SIM_HOURS", 2.0_f64).max(2.0);
    let min_cycles: usize = env_or("CONVOY_SOAK_CYCLES", 40).max(40);
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // Real time at 400x: 2 simulated hours in 18 s. The Supervisors cannot tick every
    // 0.25 ms of wall time, so most ticks are skipped (as a tick that overruns skips the
    // ones it missed): what is soaked is the daemon's threads, sockets, records and their
    // rotation (every 0.2 MB or 5 simulated minutes, three kept), not the law.
    let steady = write(
        d,
        "steady.toml",
        &format!(
            "[simulator]\nbase_port = 0\ntime_scale = {STEADY_TIME_SCALE}\n[records]\nmax_mb = 0.2\nmax_age_s = 300\nkeep = 3\n{}",
            chain_rovers(STEADY_FOLLOWERS, None)
        ),
    );
    let churn = write(
        d,
        "churn.toml",
        &format!(
            "[simulator]\nbase_port = 0\ntime_scale = 20\n{}",
            chain_rovers(1, None)
        ),
    );
    let wall_limit =
        Duration::from_secs_f64(sim_hours * 3600.0 / STEADY_TIME_SCALE) * 2 + WALL_SLACK;
    let mut serve = Serve::start(d, &[]);
    let pid = serve.child.id();
    let (status, body) = serve.call("POST", "/convoys", Some(json!({ "config": steady })));
    assert_eq!(status, 201, "{body}");
    let t0 = Instant::now();
    let mut samples: Vec<Sample> = Vec::new();
    let mut cycle = 0;
    // The run clock is scaled wall time: the simulated seconds so far.
    let sim_s = || t0.elapsed().as_secs_f64() * STEADY_TIME_SCALE;
    loop {
        let simulated = sim_s();
        if cycle >= min_cycles && simulated >= sim_hours * 3600.0 {
            break;
        }
        assert!(
            t0.elapsed() < wall_limit,
            "{:.0} s of wall time: {cycle} cycles, {:.2} h simulated of {sim_hours}",
            t0.elapsed().as_secs_f64(),
            simulated / 3600.0
        );
        let name = format!("churn{}", cycle % 3);
        let (status, body) = serve.call(
            "POST",
            "/convoys",
            Some(json!({ "config": churn, "name": name })),
        );
        assert_eq!(status, 201, "cycle {cycle}: {body}");
        let (status, body) = serve.call("POST", "/estop", Some(json!({ "convoy": name })));
        assert_eq!(status, 200, "{body}");
        let (status, body) = serve.call("POST", "/release", None);
        assert_eq!(status, 200, "{body}");
        std::thread::sleep(Duration::from_millis(100));
        let (status, body) = serve.call("DELETE", &format!("/convoys/{name}"), None);
        assert_eq!(status, 200, "cycle {cycle}: {body}");
        assert!(
            d.join(format!("out/{name}/summary.csv")).exists(),
            "cycle {cycle}: no summary.csv"
        );
        samples.push(sample(pid));
        cycle += 1;
    }
    assert!(serve.alive(), "{}", serve.log());
    let (status, body) = serve.call("DELETE", "/convoys/steady", None);
    assert_eq!(status, 200, "{body}");
    // What the convoy itself says it ran.
    let simulated = body["sim_seconds"].as_f64().unwrap_or(0.0);
    assert!(
        simulated >= 0.95 * sim_hours * 3600.0,
        "{simulated} s simulated, {sim_hours} h asked"
    );
    let wall = t0.elapsed().as_secs_f64();

    let series = |f: fn(&Sample) -> u64| samples.iter().map(f).collect::<Vec<u64>>();
    let (rss, threads, fds) = (
        series(|s| s.rss_kb),
        series(|s| s.threads),
        series(|s| s.fds),
    );
    let (rss_first, rss_last) = quarters(&rss);
    let (thr_first, thr_last) = quarters(&threads);
    let (fd_first, fd_last) = quarters(&fds);
    eprintln!(
        "{cycle} start/stop cycles, {:.2} h simulated by the steady convoy, in {wall:.1} s of wall time\n\
         rss kB first/last quarter max {rss_first}/{rss_last} (all {:?}..{:?})\n\
         threads {thr_first}/{thr_last} (all {:?}..{:?}); fds {fd_first}/{fd_last} (all {:?}..{:?})",
        simulated / 3600.0,
        rss.iter().min(),
        rss.iter().max(),
        threads.iter().min(),
        threads.iter().max(),
        fds.iter().min(),
        fds.iter().max(),
    );
    assert!(
        rss_last as f64 <= rss_first as f64 * 1.10 + 2048.0,
        "memory grew: {rss:?}"
    );
    assert!(
        thr_last <= thr_first + STEADY_FOLLOWERS as u64,
        "threads grew: {threads:?}"
    );
    assert!(
        fd_last <= fd_first + 2 * STEADY_FOLLOWERS as u64,
        "file descriptors grew: {fds:?}"
    );

    // The steady convoy's records: rotated many times, three kept per follower, each with
    // its own summary, and the convoy's summary.csv.
    let records = d.join("out/steady/records");
    for r in ["Rover", "Follower2"] {
        let gz: Vec<String> = files(&records, ".csv.gz")
            .into_iter()
            .filter(|n| n.starts_with(&format!("{r}.")))
            .collect();
        assert_eq!(gz.len(), 3, "{r}: {gz:?}");
        assert!(
            gz[0].as_str() > format!("{r}.000003.csv.gz").as_str(),
            "{r}: too few rotations: {gz:?}"
        );
        for g in &gz {
            let summary = records.join(g.replace(".csv.gz", ".summary.csv"));
            let (h, rows) = read_csv(&summary);
            assert_eq!(rows.len(), 1, "{}", summary.display());
            assert_eq!(rows[0][col(&h, "rover")], r);
        }
        let summaries = files(&records, ".summary.csv")
            .into_iter()
            .filter(|n| n.starts_with(&format!("{r}.")))
            .count();
        assert_eq!(summaries, 3, "{r}: summaries of pruned rotations left");
    }
    let (_, rows) = read_csv(&d.join("out/steady/summary.csv"));
    assert_eq!(rows.len(), STEADY_FOLLOWERS);
}
