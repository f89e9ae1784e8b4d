//! The watchdog over real processes: the Leader's channel goes through a proxy that the test
//! stalls, so the Leader's pose goes stale while Rover and Follower2 talk to the simulator
//! directly. Rover must be stopped within one period of its leader's pose becoming older than
//! `stale_after_ms`, stay stopped, and resume from a reset controller when data returns.
mod common;

use std::time::{Duration, Instant};

use common::proxy::{proxied_chain, sim_time};
use common::*;
use convoy::control::SeedGains;
use convoy::control::{Observation, SeedLaw};

const PERIOD_S: f64 = 0.1;
const STALE_S: f64 = 0.3;
/// The simulator's clock moves in 20 ms physics steps, and a command takes a moment to
/// travel: the slack on every bound below.
const SLACK_S: f64 = 0.045;

#[test]
fn a_stale_leader_stops_its_follower_within_one_period() {
    let dir = tempfile::tempdir().unwrap();
    let sim_cfg = write(
        dir.path(),
        "sim.toml",
        &format!("[simulator]\nbase_port = 0\n{}", chain_rovers(2, None)),
    );
    let log = dir.path().join("commands.csv");
    let sim = SimProcess::start(&sim_cfg, &["--command-log", log.to_str().unwrap()]);
    let (proxy, rovers) = proxied_chain(&sim, "Leader", 2, None);
    let run_cfg = write(
        dir.path(),
        "run.toml",
        &format!(
            "[simulator]\nmode = \"external\"\n[control]\nlaw = \"seed\"\n[daemon]\nstale_after_ms = {}\n[run]\nduration_s = 0\n{rovers}",
            STALE_S * 1000.0,
        ),
    );
    let out = dir.path().join("out");
    let stderr_path = dir.path().join("daemon.log");
    let mut run = spawn_run_logged(&run_cfg, &out, &stderr_path);
    let rover_driven = |n: usize| {
        move |c: &[Cmd]| {
            c.iter()
                .filter(|c| c.rover == "Rover" && !c.is_stop())
                .count()
                >= n
        }
    };
    wait_for_commands(&log, Duration::from_secs(20), rover_driven(15));

    // Stall: the Leader's GPS replies stop reaching the daemon.
    let before = sim_time(&sim.addrs["Rover"]);
    proxy.stall(true);
    let stalled_at = sim_time(&sim.addrs["Rover"]);
    std::thread::sleep(Duration::from_millis(1500));
    let unstall_before = sim_time(&sim.addrs["Rover"]);
    proxy.stall(false);
    let unstalled_at = sim_time(&sim.addrs["Rover"]);
    let resumed_by = Instant::now() + Duration::from_secs(3);
    loop {
        let c = commands(&log);
        if c.iter()
            .any(|c| c.rover == "Rover" && c.time_s > unstalled_at && !c.is_stop())
        {
            break;
        }
        assert!(Instant::now() < resumed_by, "Rover never resumed");
        std::thread::sleep(Duration::from_millis(10));
    }
    std::thread::sleep(Duration::from_millis(300));
    sigterm(run.id());
    let status = wait_exit(&mut run, Duration::from_secs(5));
    let stderr = std::fs::read_to_string(&stderr_path).unwrap();
    assert_eq!(status.code(), Some(0), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");

    // The simulator's side: when did Rover get (0, 0)?
    let cmds = commands(&log);
    let rover: Vec<&Cmd> = cmds.iter().filter(|c| c.rover == "Rover").collect();
    let stop = rover
        .iter()
        .find(|c| c.time_s >= before && c.is_stop())
        .expect("Rover was never stopped");
    // The last pose of the Leader was taken before the stall, at most one period (plus
    // a tick's jitter) before it; the stop must come within one period of that pose
    // turning stale, and not before it did.
    let earliest = before - PERIOD_S + STALE_S - SLACK_S;
    let latest = stalled_at + STALE_S + PERIOD_S + SLACK_S;
    assert!(
        stop.time_s >= earliest && stop.time_s <= latest,
        "stopped at {} s; stall at {before}..{stalled_at} s, so expected {earliest}..{latest}",
        stop.time_s
    );
    // Stopped on every tick until the data came back.
    for c in rover
        .iter()
        .filter(|c| c.time_s >= stop.time_s && c.time_s <= unstall_before)
    {
        assert!(
            c.is_stop(),
            "Rover driven while its leader was stale: {c:?}"
        );
    }
    let resumed = rover
        .iter()
        .find(|c| c.time_s > unstall_before && !c.is_stop())
        .unwrap();
    assert!(
        resumed.time_s - unstalled_at < 1.0,
        "resumed {} s after the data came back",
        resumed.time_s - unstalled_at
    );
    eprintln!(
        "stall at {before:.3}..{stalled_at:.3} s, Rover stopped at {:.3} s (allowed {earliest:.3}..{latest:.3}); data back at {unstalled_at:.3} s, resumed at {:.3} s",
        stop.time_s, resumed.time_s
    );
    // Follower2 follows Rover, whose pose stayed fresh: it was never stopped by the watchdog.
    let f2_during: Vec<&Cmd> = cmds
        .iter()
        .filter(|c| c.rover == "Follower2" && c.time_s > stop.time_s && c.time_s < unstall_before)
        .collect();
    assert!(
        f2_during.len() >= 10,
        "Follower2 not ticking: {f2_during:?}"
    );

    // The daemon's side: the records mark the stop and its cause.
    let (h, rows) = read_csv(&out.join("records/Rover.csv"));
    let (w, age, left, right) = (
        col(&h, "watchdog"),
        col(&h, "leader_pose_age_ms"),
        col(&h, "left_wheel_velocity"),
        col(&h, "right_wheel_velocity"),
    );
    let first_stale = rows
        .iter()
        .position(|r| r[w] == "leader_stale")
        .expect("no leader_stale row");
    let age_ms: f64 = rows[first_stale][age].parse().unwrap();
    assert!(
        age_ms > STALE_S * 1000.0 && age_ms <= (STALE_S + PERIOD_S) * 1000.0 + 20.0,
        "first stale row: leader pose {age_ms} ms old"
    );
    let stale_rows = rows.iter().filter(|r| r[w] == "leader_stale").count();
    assert!(stale_rows >= 10, "{stale_rows} stale rows");
    for r in rows.iter().filter(|r| !r[w].is_empty()) {
        assert_eq!((r[left].as_str(), r[right].as_str()), ("0", "0"));
    }
    // The first controlled row after the stop is what a fresh controller computes.
    let resume = first_stale
        + rows[first_stale..]
            .iter()
            .position(|r| r[w].is_empty())
            .expect("no controlled row after the stop");
    let r = &rows[resume];
    let num = |name: &str| -> f64 { r[col(&h, name)].parse().unwrap() };
    let mut fresh = SeedLaw::new(SeedGains::default(), 13.5, PERIOD_S);
    let out_cmd = fresh
        .step(&Observation {
            follower_x: num("follower_world_cs_x"),
            follower_z: num("follower_world_cs_z"),
            follower_heading_deg: num("follower_compass_heading"),
            leader_x: num("leader_world_cs_x"),
            leader_z: num("leader_world_cs_z"),
            ..Observation::default()
        })
        .command;
    assert_eq!(
        (out_cmd.left, out_cmd.right),
        (
            num("left_wheel_velocity") as i32,
            num("right_wheel_velocity") as i32
        ),
        "the first command after the stop is not a fresh controller's"
    );

    // Logged once, with the cause, and once on resuming.
    let stops: Vec<&str> = stderr
        .lines()
        .filter(|l| l.contains("watchdog: follower stopped"))
        .collect();
    assert_eq!(stops.len(), 1, "{stops:?}");
    assert!(
        stops[0].contains("rover=Rover") && stops[0].contains("cause=\"leader_stale\""),
        "{}",
        stops[0]
    );
    assert_eq!(stderr.matches("controller reset, resuming").count(), 1);
    // Counted in the summary.
    let (h, rows) = read_csv(&out.join("summary.csv"));
    let get = |rover: &str, c: &str| -> u64 {
        let r = rows.iter().find(|r| r[col(&h, "rover")] == rover).unwrap();
        r[col(&h, c)].parse().unwrap()
    };
    assert_eq!(get("Rover", "watchdog_stops"), 1);
    assert_eq!(get("Rover", "stale_ticks") as usize, stale_rows);
    assert_eq!(get("Follower2", "watchdog_stops"), 0);
}
