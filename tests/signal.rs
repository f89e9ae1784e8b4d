//! Real signals: SIGTERM to a running `convoy run` against a separate `convoy sim` process.
mod common;

use std::time::{Duration, Instant};

use common::*;

fn sigterm(pid: u32) {
    // SAFETY: kill(2) with a pid we spawned and a valid signal number has no memory effects.
    let rc = unsafe { libc::kill(pid as libc::pid_t, libc::SIGTERM) };
    assert_eq!(rc, 0, "kill failed");
}

#[test]
fn sigterm_stops_every_follower_and_exits_zero() {
    let dir = tempfile::tempdir().unwrap();
    let sim_cfg = write(
        dir.path(),
        "sim.toml",
        &format!("[simulator]\nbase_port = 0\n{}", chain_rovers(3, None)),
    );
    let log = dir.path().join("commands.csv");
    let sim = SimProcess::start(&sim_cfg, &["--command-log", log.to_str().unwrap()]);
    let ports = |n: &str| sim.port(n);
    let run_cfg = write(
        dir.path(),
        "run.toml",
        &format!(
            "[simulator]\nmode = \"external\"\n[run]\nduration_s = 0\n{}",
            chain_rovers(3, Some(&ports))
        ),
    );
    let out = dir.path().join("out");
    let mut run = convoy()
        .arg("run")
        .arg(&run_cfg)
        .arg("--out")
        .arg(&out)
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Let it drive for a while: wait until the last follower has been commanded.
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        let text = std::fs::read_to_string(&log).unwrap_or_default();
        if text.lines().filter(|l| l.contains(",Follower3,")).count() >= 20 {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "the daemon never drove Follower3:\n{text}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let sent = Instant::now();
    sigterm(run.id());
    let status = loop {
        if let Some(s) = run.try_wait().unwrap() {
            break s;
        }
        assert!(
            sent.elapsed() < Duration::from_secs(5),
            "still running 5 s after SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(5));
    };
    let took = sent.elapsed();
    assert_eq!(status.code(), Some(0), "exit status {status:?}");
    assert!(took < Duration::from_secs(1), "took {took:?} to stop");

    for last in last_commands(&log, &["Rover", "Follower2", "Follower3"]) {
        assert!(last.is_stop(), "last command of {}: {last:?}", last.rover);
    }
    // The records were flushed and the summary written.
    let (_, rows) = read_csv(&out.join("summary.csv"));
    assert_eq!(rows.len(), 3);
    let (_, ticks) = read_csv(&out.join("records/Rover.csv"));
    assert!(ticks.len() >= 20);
    let mut stdout = String::new();
    std::io::Read::read_to_string(run.stdout.as_mut().unwrap(), &mut stdout).unwrap();
    assert!(stdout.contains("in band"), "no summary table:\n{stdout}");
}

/// Every channel stalls (replies stop coming) and then SIGTERM: no thread may block past
/// one period plus `io_timeout_ms`, so the daemon still stops every follower and exits 0.
#[test]
fn sigterm_completes_while_the_simulator_hangs() {
    use common::proxy::Proxy;

    let dir = tempfile::tempdir().unwrap();
    let sim_cfg = write(
        dir.path(),
        "sim.toml",
        &format!("[simulator]\nbase_port = 0\n{}", chain_rovers(2, None)),
    );
    let log = dir.path().join("commands.csv");
    let sim = SimProcess::start(&sim_cfg, &["--command-log", log.to_str().unwrap()]);
    let proxies: std::collections::BTreeMap<String, Proxy> = sim
        .addrs
        .iter()
        .map(|(n, a)| (n.clone(), Proxy::start(a.parse().unwrap(), None)))
        .collect();
    let ports = |n: &str| proxies[n].addr.port();
    let run_cfg = write(
        dir.path(),
        "run.toml",
        &format!(
            "[simulator]\nmode = \"external\"\n[daemon]\nio_timeout_ms = 500\n[run]\nduration_s = 0\n{}",
            chain_rovers(2, Some(&ports))
        ),
    );
    let mut run = convoy()
        .arg("run")
        .arg(&run_cfg)
        .arg("--out")
        .arg(dir.path().join("out"))
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    wait_for_commands(&log, Duration::from_secs(20), |c| {
        c.iter()
            .filter(|c| c.rover == "Follower2" && !c.is_stop())
            .count()
            >= 5
    });
    for p in proxies.values() {
        p.stall(true);
    }
    // Let every thread get stuck waiting for a reply.
    std::thread::sleep(Duration::from_millis(250));
    let sent = Instant::now();
    sigterm(run.id());
    let status = wait_exit(&mut run, Duration::from_secs(5));
    let took = sent.elapsed();
    eprintln!("stopped {took:?} after SIGTERM with every channel stalled");
    assert_eq!(status.code(), Some(0));
    // One period (0.1 s) plus io_timeout (0.5 s), and a margin for the stop itself.
    assert!(took < Duration::from_millis(900), "took {took:?} to stop");
    for last in last_commands(&log, &["Rover", "Follower2"]) {
        assert!(last.is_stop(), "last command of {}: {last:?}", last.rover);
    }
}
