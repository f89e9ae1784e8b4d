//! `[simulator] command_timeout_ms` on a real `convoy sim`: a client that commands a rover
//! and then goes silent, or disconnects, leaves it stopped within the timeout plus one
//! physics step; a rover commanded every period drives on.
mod common;

use std::io::{BufRead, BufReader, Write};
use std::net::TcpStream;
use std::process::Stdio;
use std::time::{Duration, Instant};

use common::*;

/// One physics step of our simulator, s.
const STEP_S: f64 = 0.02;

fn connect(addr: &str) -> (TcpStream, BufReader<TcpStream>) {
    let s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
    let r = BufReader::new(s.try_clone().unwrap());
    (s, r)
}

/// The rover's GPS `(x, z)` over a connection of its channel.
fn gps(s: &mut TcpStream, r: &mut BufReader<TcpStream>, rover: &str) -> (f64, f64) {
    s.write_all(format!("{rover},GPS()\n").as_bytes()).unwrap();
    let mut line = String::new();
    r.read_line(&mut line).unwrap();
    let v: Vec<f64> = line
        .trim()
        .trim_end_matches(';')
        .split(',')
        .skip(1)
        .map(|x| x.parse().unwrap())
        .collect();
    (v[0], v[1])
}

fn dist(a: (f64, f64), b: (f64, f64)) -> f64 {
    ((a.0 - b.0).powi(2) + (a.1 - b.1).powi(2)).sqrt()
}

/// The simulator's `command timeout` log lines: (rover, last command, stop), simulated s.
fn timeouts(log: &str) -> Vec<(String, f64, f64)> {
    log.lines()
        .filter(|l| l.contains("command timeout"))
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            let f = &v["fields"];
            (
                f["rover"].as_str().unwrap().to_string(),
                f["last_command_s"].as_f64().unwrap(),
                f["stopped_s"].as_f64().unwrap(),
            )
        })
        .collect()
}

#[test]
fn a_silent_or_gone_client_leaves_its_rover_stopped_within_the_timeout() {
    let timeout_s = 0.4;
    let dir = tempfile::tempdir().unwrap();
    let cfg = write(
        dir.path(),
        "sim.toml",
        &format!(
            "[simulator]\nbase_port = 0\ncommand_timeout_ms = {}\n{}",
            timeout_s * 1000.0,
            chain_rovers(3, None)
        ),
    );
    let log_path = dir.path().join("sim.log");
    let sim = SimProcess::start_with_stderr(
        &cfg,
        &["--log-json"],
        Stdio::from(std::fs::File::create(&log_path).unwrap()),
    );
    // Rover: commanded once, then silent on an open connection. Follower2: commanded once,
    // then the client hangs up. Follower3: commanded every 100 ms (a live daemon).
    let (mut silent, mut silent_r) = connect(&sim.addrs["Rover"]);
    let (mut gone, _) = connect(&sim.addrs["Follower2"]);
    let (mut live, mut live_r) = connect(&sim.addrs["Follower3"]);
    let start_silent = gps(&mut silent, &mut silent_r, "Rover");
    let start_live = gps(&mut live, &mut live_r, "Follower3");
    silent.write_all(b"Rover,setLRPower(80,80)\n").unwrap();
    gone.write_all(b"Follower2,setLRPower(80,80)\n").unwrap();
    live.write_all(b"Follower3,setLRPower(80,80)\n").unwrap();
    drop(gone);
    let until = Instant::now() + Duration::from_secs_f64(timeout_s * 6.0);
    while Instant::now() < until {
        std::thread::sleep(Duration::from_millis(100));
        live.write_all(b"Follower3,setLRPower(80,80)\n").unwrap();
    }
    let moved_silent = dist(gps(&mut silent, &mut silent_r, "Rover"), start_silent);
    let moved_live = dist(gps(&mut live, &mut live_r, "Follower3"), start_live);
    drop(sim);

    let log = std::fs::read_to_string(&log_path).unwrap();
    let mut stops = timeouts(&log);
    stops.sort_by(|a, b| a.0.cmp(&b.0));
    let names: Vec<&str> = stops.iter().map(|s| s.0.as_str()).collect();
    assert_eq!(names, ["Follower2", "Rover"], "log:\n{log}");
    for (rover, last, stopped) in &stops {
        let silence = stopped - last;
        assert!(
            silence > timeout_s && silence <= timeout_s + STEP_S + 1e-6,
            "{rover}: stopped {silence} s after its last command (timeout {timeout_s} s)"
        );
    }
    // The stop is real: the same plant on the same power, cut after 0.4 s, has gone
    // clearly less far than the one still commanded.
    assert!(
        moved_silent < 0.8 * moved_live,
        "the stopped rover went {moved_silent}, the live one {moved_live}"
    );
}

#[test]
fn without_the_timeout_a_silent_rover_keeps_driving() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = write(
        dir.path(),
        "sim.toml",
        &format!("[simulator]\nbase_port = 0\n{}", chain_rovers(1, None)),
    );
    let log_path = dir.path().join("sim.log");
    let sim = SimProcess::start_with_stderr(
        &cfg,
        &["--log-json"],
        Stdio::from(std::fs::File::create(&log_path).unwrap()),
    );
    let (mut s, _) = connect(&sim.addrs["Rover"]);
    s.write_all(b"Rover,setLRPower(80,80)\n").unwrap();
    drop(s);
    std::thread::sleep(Duration::from_millis(1500));
    drop(sim);
    let log = std::fs::read_to_string(&log_path).unwrap();
    assert!(timeouts(&log).is_empty(), "log:\n{log}");
}
