//! `convoy supervise` on real hosts: three network namespaces joined by veth pairs on a
//! bridge, each running the Supervisors of a group of rovers against one `convoy sim` in the
//! root namespace, the poses between them over Zenoh. A chain of 8 at time scale 1, dealt
//! round-robin so that every follower's leader is on another host, must drive as the same
//! chain does in one process, and the cross-host pose latency is measured and printed.
//!
//! Needs root and `ip` (iproute2), as CI has; without them the test fails saying so.
mod common;

use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::Duration;

use common::netns::Hosts;
use common::*;

/// In-band percentage of every follower in a summary.csv, by name.
fn in_band(summary: &Path) -> Vec<(String, f64)> {
    let (h, rows) = read_csv(summary);
    rows.iter()
        .map(|r| {
            (
                r[col(&h, "rover")].clone(),
                r[col(&h, "in_band_pct")].parse().unwrap(),
            )
        })
        .collect()
}

/// `pose latency NAME: N poses, p50 A us, p99 B us, max C us` lines of a supervise's stdout.
fn latencies(stdout: &str) -> Vec<(String, u64, u64, u64)> {
    stdout
        .lines()
        .filter_map(|l| {
            let rest = l.strip_prefix("pose latency ")?;
            let (name, rest) = rest.split_once(": ")?;
            let n: Vec<u64> = rest
                .split(|c: char| !c.is_ascii_digit())
                .filter(|s| !s.is_empty())
                .map(|s| s.parse().unwrap())
                .collect();
            // n: poses, 50, p50, 99, p99, max
            Some((name.to_string(), n[0], n[2], n[4]))
        })
        .collect()
}

/// The target: a chain of 8 at time scale 1. 20 s (200 ticks, 1600 cross-host
/// poses) keeps the test near 30 s of wall time, the reference run beside it.
const FOLLOWERS: usize = 8;
const SECONDS: f64 = 20.0;
const TIME_SCALE: f64 = 1.0;
const HOSTS: usize = 3;
/// How far a follower's in-band share over three hosts may lie from one process's, points.
const IN_BAND_TOLERANCE: f64 = 1.0;

fn config(net: &str, base_port: u16, zenoh: &str) -> String {
    format!(
        "[simulator]\nmode = \"external\"\nhost = \"{net}.1\"\nbase_port = {base_port}\ntime_scale = {TIME_SCALE}\n[run]\nseed = 5\nduration_s = {SECONDS}\n{zenoh}{}",
        chain_rovers(FOLLOWERS, None)
    )
}

#[test]
fn a_chain_of_8_over_three_hosts_drives_as_in_one_process() {
    let tag = format!("{}", std::process::id() % 10_000);
    // A subnet of this test's own, so that ports need no coordination with anyone.
    let net = format!("10.213.{}", std::process::id() % 250 + 1);
    let mut hosts = Hosts::new(&tag, &net, 3);
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();

    // The reference: the same chain in one process, against a simulator of its own.
    let ref_cfg = write(d, "ref.toml", &config(&net, 41000, ""));
    let mut ref_sim = SimProcess::start(&ref_cfg, &[]);
    let ref_out = d.join("ref");
    let reference = convoy()
        .arg("run")
        .arg(&ref_cfg)
        .arg("--out")
        .arg(&ref_out)
        .arg("--no-replay")
        .stdout(Stdio::null())
        .spawn()
        .unwrap();

    // The distributed run: rover j of the chain on host j % 3, so every one of the 8 hops
    // crosses hosts (host 0: Leader, Follower3, Follower6; host 1: Rover, Follower4,
    // Follower7; host 2: Follower2, Follower5, Follower8).
    let names = rover_names(FOLLOWERS);
    let groups: Vec<Vec<&str>> = (0..HOSTS)
        .map(|h| {
            names
                .iter()
                .enumerate()
                .filter(|(j, _)| j % HOSTS == h)
                .map(|(_, n)| n.as_str())
                .collect()
        })
        .collect();
    let sim_cfg = write(d, "sim.toml", &config(&net, 42000, ""));
    let _sim = SimProcess::start(&sim_cfg, &[]);
    let mut outs: Vec<PathBuf> = Vec::new();
    for (i, group) in groups.iter().enumerate() {
        let me = format!("tcp/{net}.{}:7447", i + 2);
        let others: Vec<String> = (0..HOSTS)
            .filter(|&j| j != i)
            .map(|j| format!("\"tcp/{net}.{}:7447\"", j + 2))
            .collect();
        let zenoh = format!(
            "[zenoh]\nconvoy = \"t{tag}\"\nlisten = [\"{me}\"]\nconnect = [{}]\n",
            others.join(", ")
        );
        let cfg = write(d, &format!("host{i}.toml"), &config(&net, 42000, &zenoh));
        let out = d.join(format!("out{i}"));
        let mut args = vec!["supervise".to_string(), cfg.display().to_string()];
        args.push("--out".into());
        args.push(out.display().to_string());
        args.push("--rover".into());
        args.extend(group.iter().map(|s| s.to_string()));
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        hosts.spawn_in(i, d, "warn", &args);
        outs.push(out);
    }
    let wall = Duration::from_secs_f64(SECONDS / TIME_SCALE + 20.0);
    for (i, child) in hosts.children.iter_mut().enumerate() {
        let status = wait_exit(child, wall);
        let err = std::fs::read_to_string(d.join(format!("host{i}.err"))).unwrap_or_default();
        assert!(status.success(), "host {i} exited {status:?}:\n{err}");
    }
    let mut reference = reference;
    let status = wait_exit(&mut reference, wall);
    assert!(status.success(), "the reference run exited {status:?}");
    let _ = ref_sim.child.kill();

    let want: Vec<(String, f64)> = in_band(&ref_out.join("summary.csv"));
    let got: Vec<(String, f64)> = outs
        .iter()
        .flat_map(|out| in_band(&out.join("summary.csv")))
        .collect();
    eprintln!("in band, one process: {want:?}\nin band, three hosts: {got:?}");
    assert_eq!(got.len(), FOLLOWERS, "{got:?}");
    for (j, name) in names.iter().enumerate().skip(1) {
        let pct = got.iter().find(|(n, _)| n == name).map(|(_, p)| *p);
        let reference = want.iter().find(|(n, _)| n == name).map(|(_, p)| *p);
        let (Some(pct), Some(reference)) = (pct, reference) else {
            panic!("{name}: no in-band figure ({got:?} over three hosts, {want:?} in one process)");
        };
        let err = std::fs::read_to_string(d.join(format!("host{}.err", j % HOSTS)));
        assert!(
            (pct - reference).abs() <= IN_BAND_TOLERANCE,
            "{name}: {pct} % in band over three hosts, {reference} % in one process; its host's log:\n{}",
            err.unwrap_or_default()
        );
    }

    // Latency of every hop (each crosses hosts): every tick's pose arrived, and none so
    // late that the watchdog (3 periods) would have had to stop the follower. The issue's
    // p99 target (1 ms) is printed against, not asserted: a debug build on a shared 2-core
    // machine misses it by its load alone (docs/distributed.md has the release figures).
    let ticks = SECONDS / 0.1;
    let stale_us = (300_000.0 / TIME_SCALE) as u64;
    let mut worst_p99 = 0;
    for (j, from) in names[..FOLLOWERS].iter().enumerate() {
        let host = (j + 1) % HOSTS;
        let stdout = std::fs::read_to_string(d.join(format!("host{host}.out"))).unwrap();
        let l = latencies(&stdout);
        let Some((_, poses, p50, p99)) = l.iter().find(|(n, ..)| n == from) else {
            panic!("host {host} printed no latency of {from}:\n{stdout}");
        };
        eprintln!(
            "cross-host pose latency {from} -> host {host}: {poses} poses, p50 {p50} us, p99 {p99} us"
        );
        assert!(
            *poses as f64 >= 0.95 * ticks,
            "{from}: {poses} poses, {ticks} ticks"
        );
        assert!(*p99 < stale_us, "{from}: p99 {p99} us");
        assert!(stdout.contains("poses refused: 0 "), "{stdout}");
        worst_p99 = worst_p99.max(*p99);
    }
    eprintln!(
        "worst hop's p99: {worst_p99} us (target 1000 us: {})",
        if worst_p99 <= 1000 { "met" } else { "missed" }
    );
}

/// Leader, Rover, Follower2 ... Follower`followers`, as [`chain_rovers`] names them.
fn rover_names(followers: usize) -> Vec<String> {
    let mut names = vec!["Leader".to_string(), "Rover".to_string()];
    names.extend((2..=followers).map(|i| format!("Follower{i}")));
    names
}

#[test]
fn supervise_names_a_bad_rover_and_refuses_lockstep() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = write(dir.path(), "c.toml", &chain_rovers(2, None));
    let o = convoy()
        .args([
            "supervise",
            cfg.to_str().unwrap(),
            "--rover",
            "Rover",
            "Mallory",
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains(
            "--rover \"Mallory\": not in the topology (its rovers: Leader, Rover, Follower2)"
        ),
        "{err}"
    );
    let o = convoy()
        .args([
            "supervise",
            cfg.to_str().unwrap(),
            "--rover",
            "Rover",
            "--lockstep",
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("supervise runs in real time"), "{err}");
}
