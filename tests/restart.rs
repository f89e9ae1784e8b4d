//! Kill and restart: `convoy sim` is killed mid-run and started again on the same ports; the
//! daemon must reconnect, say `ready` again, resume control within 1 s of the simulator's
//! return, never panic, and leave complete records that show the gap.
mod common;

use std::time::{Duration, Instant};

use common::*;

#[test]
fn the_daemon_resumes_within_a_second_of_the_simulator_coming_back() {
    kill_and_restart("threaded");
}

/// Sequential mode: one socket for the observer and every Supervisor; `ready` goes out on
/// it again after the reconnect, before the Supervisors use it.
#[test]
fn the_sequential_daemon_resumes_too() {
    kill_and_restart("sequential");
}

fn kill_and_restart(threading: &str) {
    let dir = tempfile::tempdir().unwrap();
    let ports = free_ports(3);
    let port_of = |n: &str| match n {
        "Leader" => ports[0],
        "Rover" => ports[1],
        _ => ports[2],
    };
    let sim_cfg = write(
        dir.path(),
        "sim.toml",
        &format!("[simulator]\n{}", chain_rovers(2, Some(&port_of))),
    );
    let run_cfg = write(
        dir.path(),
        "run.toml",
        &format!(
            "[simulator]\nmode = \"external\"\n[daemon]\nthreading = \"{threading}\"\n[run]\nduration_s = 0\n{}",
            chain_rovers(2, Some(&port_of))
        ),
    );
    let log_a = dir.path().join("a.csv");
    let log_b = dir.path().join("b.csv");
    let mut sim_a = SimProcess::start(&sim_cfg, &["--command-log", log_a.to_str().unwrap()]);

    let out = dir.path().join("out");
    let stderr_path = dir.path().join("daemon.log");
    let started = Instant::now();
    let mut run = spawn_run_logged(&run_cfg, &out, &stderr_path);
    let driven = |c: &[Cmd]| {
        ["Rover", "Follower2"]
            .iter()
            .all(|n| c.iter().filter(|c| c.rover == *n && !c.is_stop()).count() >= 10)
    };
    wait_for_commands(&log_a, Duration::from_secs(20), driven);

    // The simulator dies without a word.
    sim_a.child.kill().unwrap();
    sim_a.child.wait().unwrap();
    let killed = Instant::now();
    std::thread::sleep(Duration::from_millis(1500));

    let sim_b = SimProcess::start(&sim_cfg, &["--command-log", log_b.to_str().unwrap()]);
    let back = Instant::now();
    let outage = back - killed;
    let resumed = |c: &[Cmd]| {
        ["Rover", "Follower2"]
            .iter()
            .all(|n| c.iter().any(|c| c.rover == *n && !c.is_stop()))
    };
    wait_for_commands(&log_b, Duration::from_secs(5), resumed);
    let resume_wall = back.elapsed();
    // The restarted world's clock started before it printed `listening`, so the time of
    // each follower's first command bounds the resume time from above too.
    let cmds_b = commands(&log_b);
    let first_drive = |n: &str| {
        cmds_b
            .iter()
            .find(|c| c.rover == n && !c.is_stop())
            .map(|c| c.time_s)
            .unwrap()
    };
    let (rover_s, f2_s) = (first_drive("Rover"), first_drive("Follower2"));
    eprintln!(
        "{threading}: outage {outage:?}; control resumed {resume_wall:?} after the simulator was back (world time of the first commands: Rover {rover_s} s, Follower2 {f2_s} s)"
    );
    assert!(
        resume_wall < Duration::from_secs(1),
        "resumed after {resume_wall:?}"
    );
    assert!(rover_s < 1.0 && f2_s < 1.0, "{rover_s} {f2_s}");

    std::thread::sleep(Duration::from_millis(800));
    sigterm(run.id());
    let stopped = Instant::now();
    let status = wait_exit(&mut run, Duration::from_secs(5));
    let ran_s = (stopped - started).as_secs_f64();
    let stderr = std::fs::read_to_string(&stderr_path).unwrap();
    assert_eq!(status.code(), Some(0), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(stderr.contains("reconnected"), "{stderr}");
    // The restarted Leader was told `ready` again, or it would still stand at its start.
    let gps = |addr: &str| {
        use std::io::{BufRead, Write};
        let mut s = std::net::TcpStream::connect(addr).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
        s.write_all(b"Leader,GPS()\n").unwrap();
        let mut line = String::new();
        std::io::BufReader::new(s).read_line(&mut line).unwrap();
        line
    };
    let p1 = gps(&sim_b.addrs["Leader"]);
    std::thread::sleep(Duration::from_millis(600));
    let p2 = gps(&sim_b.addrs["Leader"]);
    assert_ne!(p1, p2, "the restarted Leader does not move");
    // The stop on SIGTERM reached the new simulator.
    for last in last_commands(&log_b, &["Rover", "Follower2"]) {
        assert!(last.is_stop(), "last command of {}: {last:?}", last.rover);
    }

    // Every tick of the run is in the records, the gap included, in order.
    for n in ["Rover", "Follower2"] {
        let (h, rows) = read_csv(&out.join(format!("records/{n}.csv")));
        let (t, w) = (col(&h, "time"), col(&h, "watchdog"));
        let times: Vec<f64> = rows.iter().map(|r| r[t].parse().unwrap()).collect();
        assert!(times.windows(2).all(|p| p[1] > p[0]), "{n}: time goes back");
        let expected = ran_s / 0.1;
        assert!(
            rows.len() as f64 >= 0.9 * expected,
            "{n}: {} rows for {ran_s:.1} s",
            rows.len()
        );
        let first_gap = rows.iter().position(|r| !r[w].is_empty()).unwrap();
        let back_at = first_gap
            + rows[first_gap..]
                .iter()
                .position(|r| r[w].is_empty())
                .unwrap();
        assert!(first_gap >= 5, "{n}: controlled rows before the gap");
        assert!(
            rows.len() - back_at > 5,
            "{n}: controlled rows after the gap"
        );
        let gap_s = times[back_at] - times[first_gap];
        assert!(
            gap_s >= outage.as_secs_f64() - 0.2 && gap_s <= outage.as_secs_f64() + 1.0,
            "{n}: gap of {gap_s} s for an outage of {outage:?}"
        );
        let causes: std::collections::BTreeSet<&str> = rows[first_gap..back_at]
            .iter()
            .map(|r| r[w].as_str())
            .collect();
        assert!(causes.contains("disconnected"), "{n}: {causes:?}");
    }
    let (h, rows) = read_csv(&out.join("summary.csv"));
    for r in &rows {
        let get = |c: &str| -> u64 { r[col(&h, c)].parse().unwrap() };
        assert!(get("reconnects") >= 1, "{r:?}");
        assert!(get("watchdog_stops") >= 1, "{r:?}");
    }
}
