//! The scan is what keeps a follower off a rock its daemon was never told of: `convoy sim`
//! has a rock on a slotted follower's line that the daemon's config leaves out. Over TCP in
//! lockstep, with `[safety] scan = true` the follower's filter sees it on its rays and there
//! is no contact; with the scan off (the filter on, knowing no rock) it drives into it.
//! (Seen or known, a rock dead ahead of a slotted follower holds it short of the rock: the
//! filter stops it, and the slot's law does not lead it round.)
//! Also: against a simulator that has no `scan()` for a rover, the daemon carries on.
mod common;

use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::Duration;

use common::proxy::{proxied_chain, Tamper};
use common::*;

/// Leader straight up +z at 2.5 u/s; the follower in a slot 10 behind, 6 to the right, on
/// the line x = 7, where the simulator's rock (radius 1.5, centre z = 32) stands. The
/// Leader, on x = 1, passes 4.5 units from the rock's edge.
const WORLD: &str = "[run]\nduration_s = 25\nseed = 5\n\
    [scenario]\nrepeat = true\njitter = 0.0\n\
    [[scenario.segment]]\nspeed = 2.5\nturn_rate_dps = 0.0\nduration_s = 60.0\n";

fn rovers(ports: Option<(u16, u16)>) -> String {
    let port = |p: Option<u16>| p.map_or(String::new(), |p| format!("port = {p}\n"));
    format!(
        "[[rover]]\nname = \"Leader\"\n{}[[rover]]\nname = \"Rover\"\nfollows = \"Leader\"\n\
         slot = {{ behind = 10.0, lateral = 6.0 }}\n{}",
        port(ports.map(|p| p.0)),
        port(ports.map(|p| p.1)),
    )
}

/// Runs the daemon (`scan` on or off) against a fresh `convoy sim --lockstep` with the rock;
/// returns the follower's summary row's contacts and its records' header and rows.
fn run(dir: &Path, scan: bool) -> (u64, Vec<String>, Vec<Vec<String>>) {
    let tag = if scan { "on" } else { "off" };
    let sim_cfg = write(
        dir,
        &format!("sim-{tag}.toml"),
        &format!(
            "[simulator]\nbase_port = 0\n{WORLD}[[obstacle]]\nx = 7\nz = 32\nradius = 1.5\n{}",
            rovers(None)
        ),
    );
    let sim = SimProcess::start(&sim_cfg, &["--lockstep"]);
    let daemon_cfg = write(
        dir,
        &format!("daemon-{tag}.toml"),
        &format!(
            "[simulator]\nmode = \"external\"\nlockstep = true\n[safety]\nenabled = true\nscan = {scan}\n{WORLD}{}",
            rovers(Some((sim.port("Leader"), sim.port("Rover"))))
        ),
    );
    let out = dir.join(tag);
    let o = convoy()
        .arg("run")
        .arg(&daemon_cfg)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "{tag}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let (h, rows) = read_csv(&out.join("summary.csv"));
    let row = rows
        .iter()
        .find(|r| r[col(&h, "rover")] == "Rover")
        .unwrap();
    let contacts = row[col(&h, "contacts")].parse().unwrap();
    let (rh, ticks) = read_csv(&out.join("records").join("Rover.csv"));
    (contacts, rh, ticks)
}

#[test]
fn the_scan_keeps_a_follower_off_a_rock_its_daemon_does_not_know() {
    let dir = tempfile::tempdir().unwrap();
    let (blind, h, ticks) = run(dir.path(), false);
    assert!(blind > 0, "without the scan the follower must hit the rock");
    assert!(!h.contains(&"scan".to_string()), "no scan column when off");
    assert!(ticks.len() > 200, "{} ticks", ticks.len());

    let (seeing, h, ticks) = run(dir.path(), true);
    assert_eq!(seeing, 0, "with the scan: no contact");
    // The rock was on the rays: some tick read it straight ahead, and the filter acted.
    let scan = col(&h, "scan");
    let ahead: Vec<f64> = ticks
        .iter()
        .filter(|t| !t[scan].is_empty())
        .map(|t| {
            let r: Vec<f64> = t[scan].split(';').map(|x| x.parse().unwrap()).collect();
            assert_eq!(r.len(), 8, "{:?}", t[scan]);
            r[0]
        })
        .collect();
    assert_eq!(
        ahead.len(),
        ticks.len(),
        "every tick the law drove has a scan"
    );
    assert!(ahead.iter().any(|&r| r < 10.0), "the rock never on ray 0");
    let avoid = col(&h, "avoid");
    let (x, z) = (
        col(&h, "follower_world_cs_x"),
        col(&h, "follower_world_cs_z"),
    );
    let last = ticks.last().unwrap();
    let avoiding = ticks.iter().filter(|t| t[avoid] != "none").count();
    eprintln!(
        "blind: {blind} contacts; seeing: {avoiding} ticks in avoidance, nearest on ray 0 {:.2}, ends at ({}, {})",
        ahead.iter().copied().fold(f64::INFINITY, f64::min),
        last[x],
        last[z]
    );
    assert!(
        ticks
            .iter()
            .any(|t| t[avoid] != "none" && !t[avoid].is_empty()),
        "the filter never acted"
    );
}

/// Real SimGen has no `scan()` and leaves it unanswered: a proxy on Rover's channel swallows
/// every scan reply (the one line of eight values). In real time, the daemon with
/// `[safety] scan = true` asks once, says so once, and drives on without it: the run ends
/// cleanly, the follower is controlled on nearly every tick, and its `scan` column is empty.
#[test]
fn a_simulator_without_scan_is_asked_once_and_driven_without_it() {
    let dir = tempfile::tempdir().unwrap();
    let sim_cfg = write(
        dir.path(),
        "sim.toml",
        &format!(
            "[simulator]\nbase_port = 0\ntime_scale = 2\n{}",
            chain_rovers(1, None)
        ),
    );
    let sim = SimProcess::start(&sim_cfg, &[]);
    let swallowed = Arc::new(AtomicUsize::new(0));
    let counter = Arc::clone(&swallowed);
    let tamper: Tamper = Box::new(move |line: &[u8]| {
        if String::from_utf8_lossy(line).matches(',').count() == 8 {
            counter.fetch_add(1, Ordering::SeqCst);
            return Vec::new();
        }
        line.to_vec()
    });
    let (_proxy, rovers) = proxied_chain(&sim, "Rover", 1, Some(tamper));
    let run_cfg = write(
        dir.path(),
        "run.toml",
        &format!(
            "[simulator]\nmode = \"external\"\ntime_scale = 2\n[daemon]\nio_timeout_ms = 200\n\
             [safety]\nscan = true\n[run]\nduration_s = 8\n{rovers}",
        ),
    );
    let out = dir.path().join("out");
    let log = dir.path().join("daemon.log");
    let mut run = spawn_run_logged(&run_cfg, &out, &log);
    let status = wait_exit(&mut run, Duration::from_secs(30));
    let stderr = std::fs::read_to_string(&log).unwrap();
    assert_eq!(status.code(), Some(0), "{stderr}");
    assert_eq!(swallowed.load(Ordering::SeqCst), 1, "asked more than once");
    let said = stderr.matches("does not answer scan()").count();
    assert_eq!(said, 1, "{stderr}");
    let (h, ticks) = read_csv(&out.join("records").join("Rover.csv"));
    let (scan, watchdog) = (col(&h, "scan"), col(&h, "watchdog"));
    assert!(ticks.iter().all(|t| t[scan].is_empty()));
    let stopped = ticks.iter().filter(|t| !t[watchdog].is_empty()).count();
    assert!(ticks.len() > 50, "{} ticks", ticks.len());
    assert!(stopped <= 3, "{stopped} of {} ticks stopped", ticks.len());
}

/// The same world as one config, in process: `[safety] known_rocks = false` keeps the rock
/// from the filter, and the episode's World answers the scan as `convoy sim` does. Scan on:
/// no rock contact; off: one.
#[test]
fn in_an_episode_unknown_rocks_are_seen_only_with_the_scan() {
    let episode = |scan: bool| {
        let text = format!(
            "[safety]\nknown_rocks = false\nscan = {scan}\n{WORLD}[[obstacle]]\nx = 7\nz = 32\nradius = 1.5\n{}",
            rovers(None)
        );
        let cfg = convoy::config::parse(&text, "inline").unwrap();
        convoy::tune::run_episode(&cfg)
    };
    let blind = episode(false);
    assert!(blind.rock_contacts > 0, "{blind:?}");
    let seeing = episode(true);
    assert_eq!(seeing.rock_contacts, 0, "{seeing:?}");
    assert_eq!(seeing.contacts, 0, "{seeing:?}");
    assert!(seeing.followers[0].avoid_ticks > 0, "{seeing:?}");
}
