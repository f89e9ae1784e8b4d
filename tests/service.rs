//! `convoy serve` and `convoy ctl` as processes, over the real unix socket and loopback
//! TCP: two convoys started, listed, e-stopped (the latency read from the simulator's
//! command log), released and stopped; the token refused; bad requests answered 4xx with
//! the convoys driving on; ctl's exit codes; SIGHUP reload; the dead man's switch.
mod common;

use std::io::{BufReader, Read, Write};
use std::net::TcpStream;
use std::os::unix::fs::PermissionsExt;
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use common::proxy::sim_time;
use common::serve::Serve;
use common::*;
use convoy::service::client::{self, Endpoint};
use serde_json::{json, Value};

fn embedded_config(dir: &Path, name: &str, followers: usize) -> PathBuf {
    write(
        dir,
        name,
        &format!(
            "[simulator]\nbase_port = 0\n{}",
            chain_rovers(followers, None)
        ),
    )
}

/// A `convoy sim` with a command log, and a config of a convoy driving on it.
fn external(dir: &Path, followers: usize, extra: &str) -> (SimProcess, PathBuf, PathBuf) {
    let sim_cfg = write(
        dir,
        "sim.toml",
        &format!(
            "[simulator]\nbase_port = 0\n{}",
            chain_rovers(followers, None)
        ),
    );
    let log = dir.join("commands.csv");
    let sim = SimProcess::start(&sim_cfg, &["--command-log", log.to_str().unwrap()]);
    let ports = |n: &str| sim.port(n);
    let cfg = write(
        dir,
        "ext.toml",
        &format!(
            "[simulator]\nmode = \"external\"\n{extra}\n{}",
            chain_rovers(followers, Some(&ports))
        ),
    );
    (sim, cfg, log)
}

fn followers(n: usize) -> Vec<String> {
    (1..=n)
        .map(|i| {
            if i == 1 {
                "Rover".to_string()
            } else {
                format!("Follower{i}")
            }
        })
        .collect()
}

/// Waits until every follower's last logged command satisfies `ok`, and returns when (in
/// the simulator's time) each first did after `since_s`.
fn wait_all(log: &Path, rovers: &[String], since_s: f64, ok: impl Fn(&Cmd) -> bool) -> Vec<f64> {
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        let cmds = commands(log);
        let firsts: Vec<Option<f64>> = rovers
            .iter()
            .map(|r| {
                let mine: Vec<&Cmd> = cmds.iter().filter(|c| &c.rover == r).collect();
                let last_ok = mine.last().is_some_and(|c| ok(c));
                let first = mine.iter().find(|c| c.time_s >= since_s && ok(c));
                first.filter(|_| last_ok).map(|c| c.time_s)
            })
            .collect();
        if firsts.iter().all(Option::is_some) {
            return firsts.into_iter().flatten().collect();
        }
        assert!(
            Instant::now() < deadline,
            "the followers never got there after {since_s} s: {:?}",
            last_commands(log, &rovers.iter().map(String::as_str).collect::<Vec<_>>())
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// A raw HTTP request on the TCP listener, with the given extra header lines.
fn raw_tcp(addr: &str, request: &str) -> (u16, String) {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    s.write_all(request.as_bytes()).unwrap();
    let mut out = String::new();
    let _ = s.read_to_string(&mut out);
    let status = out
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    (status, out)
}

#[test]
fn two_convoys_started_listed_estopped_released_and_stopped() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (sim, ext_cfg, cmd_log) = external(d, 2, "");
    let emb_cfg = embedded_config(d, "emb.toml", 2);
    let serve = Serve::start(d, &[]);

    // The socket and the token are the owner's only.
    let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
    assert_eq!(mode(&serve.socket), 0o600);
    assert_eq!(mode(&serve.token_file), 0o600);

    let (rc, out, err) = serve.ctl(&["start", emb_cfg.to_str().unwrap()]);
    assert_eq!(rc, 0, "{out}{err}");
    assert!(out.contains("started emb (2 followers"), "{out}");
    let (rc, out, err) = serve.ctl(&["start", ext_cfg.to_str().unwrap(), "--name", "ext"]);
    assert_eq!(rc, 0, "{out}{err}");
    // A second convoy of the same name is refused, exit 2, with the daemon's reason.
    let (rc, _, err) = serve.ctl(&["start", emb_cfg.to_str().unwrap()]);
    assert_eq!(rc, 2, "{err}");
    assert!(
        err.contains("a convoy named \"emb\" is already running"),
        "{err}"
    );

    let (rc, out, _) = serve.ctl(&["list", "--json"]);
    assert_eq!(rc, 0);
    let list: Value = serde_json::from_str(&out).unwrap();
    let states: Vec<(String, String)> = list["convoys"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| {
            (
                c["name"].as_str().unwrap().into(),
                c["state"].as_str().unwrap().into(),
            )
        })
        .collect();
    assert_eq!(
        states,
        [
            ("emb".into(), "running".into()),
            ("ext".into(), "running".into())
        ]
    );

    let rovers = followers(2);
    let moving = |c: &Cmd| !c.is_stop();
    wait_all(&cmd_log, &rovers, 0.0, moving);

    // Bad requests over the real socket: each a 4xx with a message, the convoys driving on.
    let huge = format!("{{\"config\": \"{}\"}}", "x".repeat(200_000));
    let bad: Vec<(&str, &str, Option<Value>, u16)> = vec![
        ("POST", "/convoys", Some(json!({"config": 5})), 400),
        (
            "POST",
            "/convoys",
            Some(json!({"config": "/no/such.toml"})),
            400,
        ),
        ("POST", "/convoys", Some(Value::String(huge)), 413),
        ("GET", "/convoys/ghost", None, 404),
        ("POST", "/estop", Some(json!({"convoy": "ghost"})), 404),
        ("GET", "/nowhere", None, 404),
        ("PATCH", "/convoys", None, 405),
    ];
    for (m, p, b, want) in bad {
        let (status, body) = serve.call(m, p, b);
        assert_eq!(status, want, "{m} {p}: {body}");
        assert!(!body["error"].as_str().unwrap_or("").is_empty(), "{body}");
    }
    // Malformed JSON and random bytes, over the socket too.
    let mut rng = 0x2545_f491_4f6c_dd1du64;
    for _ in 0..50 {
        let n = (rng % 300) as usize;
        let bytes: Vec<u8> = (0..n)
            .map(|_| {
                rng ^= rng << 13;
                rng ^= rng >> 7;
                rng ^= rng << 17;
                b"{}[]\":,a 0\x00\xff"[(rng % 12) as usize]
            })
            .collect();
        let mut s = UnixStream::connect(&serve.socket).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        let head = format!(
            "POST /convoys HTTP/1.1\r\nHost: x\r\nConnection: close\r\nContent-Length: {}\r\n\r\n",
            bytes.len()
        );
        s.write_all(head.as_bytes()).unwrap();
        s.write_all(&bytes).unwrap();
        let mut out = String::new();
        let _ = BufReader::new(s).read_to_string(&mut out);
        let status: u16 = out.split_whitespace().nth(1).unwrap().parse().unwrap();
        assert!(
            (400..500).contains(&status) && out.contains("\"error\""),
            "{out}"
        );
    }
    let (_, body) = serve.call("GET", "/convoys", None);
    assert!(body["convoys"]
        .as_array()
        .unwrap()
        .iter()
        .all(|c| c["state"] == "running"));
    let t = sim_time(&sim.addrs["Leader"]);
    wait_all(&cmd_log, &rovers, t, moving);

    // The token: none and a wrong one refused (401), the daemon's own accepted.
    let (status, out) = raw_tcp(
        &serve.tcp,
        "GET /convoys HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n",
    );
    assert_eq!(status, 401, "{out}");
    assert!(out.contains("no bearer token"), "{out}");
    let (status, out) = raw_tcp(
        &serve.tcp,
        "GET /convoys HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer 00\r\nConnection: close\r\n\r\n",
    );
    assert_eq!(status, 401, "{out}");
    assert!(out.contains("wrong bearer token"), "{out}");
    let tcp = Endpoint::tcp(serve.tcp.parse().unwrap(), &serve.token_file).unwrap();
    assert_eq!(
        client::call(&tcp, "GET", "/convoys", None).unwrap().status,
        200
    );
    let wrong = write(d, "wrong-token", "abc\n");
    let o = convoy()
        .args(["ctl", "--tcp", &serve.tcp, "--token-file"])
        .arg(&wrong)
        .arg("list")
        .output()
        .unwrap();
    assert_eq!(
        o.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let o = convoy()
        .args(["ctl", "--tcp", &serve.tcp, "--token-file"])
        .arg(&serve.token_file)
        .arg("list")
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(0));
    assert!(String::from_utf8_lossy(&o.stdout).contains("ext"));

    // E-stop, timed from the request to the simulator's command log, five times; each
    // held (every command STOP) until the release, then driving again.
    let period_s = 0.1;
    let mut latencies = Vec::new();
    for _ in 0..5 {
        let t0 = sim_time(&sim.addrs["Leader"]);
        let (status, body) = serve.call("POST", "/estop", Some(json!({"convoy": "ext"})));
        assert_eq!((status, body["convoys"].clone()), (200, json!(["ext"])));
        let stopped = wait_all(&cmd_log, &rovers, t0, Cmd::is_stop);
        let worst = stopped.iter().cloned().fold(0.0, f64::max) - t0;
        latencies.push(worst);
        std::thread::sleep(Duration::from_millis(400));
        let (_, st) = serve.call("GET", "/convoys/ext", None);
        assert_eq!(st["estop"], true);
        let held: Vec<Cmd> = commands(&cmd_log)
            .into_iter()
            .filter(|c| c.time_s > worst + t0 && rovers.contains(&c.rover))
            .collect();
        assert!(
            held.len() >= 2 * 3,
            "too few commands while held: {}",
            held.len()
        );
        assert!(
            held.iter().all(Cmd::is_stop),
            "a command got through the latch"
        );
        let t1 = sim_time(&sim.addrs["Leader"]);
        let (status, _) = serve.call("POST", "/release", Some(json!({"convoy": "ext"})));
        assert_eq!(status, 200);
        wait_all(&cmd_log, &rovers, t1, moving);
    }
    eprintln!(
        "e-stop latency, request to the last follower's STOP in the command log (s): {latencies:?}"
    );
    // One control period, plus the log's time resolution (a physics step) on each end.
    let worst = latencies.iter().cloned().fold(0.0, f64::max);
    assert!(
        worst <= period_s + 2.0 * 0.02 + 1e-6,
        "e-stop took {worst} s: {latencies:?}"
    );

    // estop with no name latches every convoy; release with none releases them all.
    let (rc, out, _) = serve.ctl(&["estop"]);
    assert_eq!((rc, out.trim()), (0, "e-stop latched: emb, ext"));
    std::thread::sleep(Duration::from_millis(500));
    let (rc, out, _) = serve.ctl(&["status", "emb"]);
    assert_eq!(rc, 0);
    assert!(
        out.contains("e-stop ON (latched)") && out.contains("Follower2"),
        "{out}"
    );
    let (rc, out, _) = serve.ctl(&["release"]);
    assert_eq!((rc, out.trim()), (0, "released: emb, ext"));

    // ctl's exit codes: refused 2, unreachable 1.
    let (rc, _, err) = serve.ctl(&["stop", "ghost"]);
    assert_eq!(rc, 2);
    assert!(err.contains("no convoy named \"ghost\""), "{err}");
    let o = convoy()
        .args(["ctl", "--socket"])
        .arg(d.join("nobody.sock"))
        .arg("list")
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("cannot reach the daemon"));

    // Stop: the rovers get STOP, the summary comes back, the convoy is gone.
    let (rc, out, err) = serve.ctl(&["stop", "ext"]);
    assert_eq!(rc, 0, "{err}");
    assert!(
        out.contains("stopped ext after") && out.contains("Rover"),
        "{out}"
    );
    assert!(last_commands(&cmd_log, &["Rover", "Follower2"])
        .iter()
        .all(Cmd::is_stop));
    assert!(d.join("out/ext/summary.csv").exists());
    let (rc, _, _) = serve.ctl(&["stop", "emb"]);
    assert_eq!(rc, 0);
    // The embedded convoy has no command log: its records show the e-stop, every held
    // tick marked and commanded (0, 0).
    let (h, rows) = read_csv(&d.join("out/emb/records/Follower2.csv"));
    let (w, l, r) = (
        col(&h, "watchdog"),
        col(&h, "left_wheel_velocity"),
        col(&h, "right_wheel_velocity"),
    );
    let held: Vec<&Vec<String>> = rows.iter().filter(|row| row[w] == "estop").collect();
    assert!(held.len() >= 3, "{} held ticks", held.len());
    assert!(held.iter().all(|row| row[l] == "0" && row[r] == "0"));
    assert!(rows.iter().any(|row| row[w].is_empty() && row[l] != "0"));
    let (_, out, _) = serve.ctl(&["list"]);
    assert_eq!(out.trim(), "no convoys");

    // SIGTERM: exit 0, the socket file gone.
    let mut serve = serve;
    sigterm(serve.child.id());
    let status = wait_exit(&mut serve.child, Duration::from_secs(10));
    assert!(status.success(), "{status:?}\n{}", serve.log());
    assert!(!serve.socket.exists());
}

#[test]
fn a_non_loopback_tcp_address_is_refused_at_start() {
    let dir = tempfile::tempdir().unwrap();
    let o = convoy()
        .args(["serve", "--tcp", "0.0.0.0:7400", "--socket"])
        .arg(dir.path().join("c.sock"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("--tcp 0.0.0.0:7400: the control API listens on loopback only"),
        "{err}"
    );
    assert!(!dir.path().join("c.sock").exists());
}

#[test]
fn sighup_applies_the_band_at_once_and_refuses_an_invalid_file() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (sim, cfg, cmd_log) = external(d, 1, "");
    let serve = Serve::start(d, &[cfg.to_str().unwrap()]);
    let rovers = followers(1);
    wait_all(&cmd_log, &rovers, 0.0, |c| !c.is_stop());
    let original = std::fs::read_to_string(&cfg).unwrap();
    let hup = |pid: u32| {
        // SAFETY: kill(2) on a child we spawned.
        assert_eq!(unsafe { libc::kill(pid as libc::pid_t, libc::SIGHUP) }, 0);
    };
    let wait_log = |what: &str| {
        let deadline = Instant::now() + Duration::from_secs(10);
        while !serve.log().contains(what) {
            assert!(
                Instant::now() < deadline,
                "no {what:?} in:\n{}",
                serve.log()
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    };
    // An invalid file: refused, logged, the convoy untouched.
    std::fs::write(
        &cfg,
        format!("{original}\n[band]\ntoo_close = 20.0\ntoo_far = 10.0\n"),
    )
    .unwrap();
    hup(serve.child.id());
    wait_log("SIGHUP: the config is refused");
    assert!(serve.log().contains("band.too_far"), "{}", serve.log());
    let (_, st) = serve.call("GET", "/convoys/ext", None);
    assert_eq!(st["state"], "running");
    // A new band: applied at the next tick, seen in the records' band columns.
    std::fs::write(
        &cfg,
        format!("{original}\n[band]\ntoo_close = 10.0\ntoo_far = 20.0\n"),
    )
    .unwrap();
    hup(serve.child.id());
    wait_log("SIGHUP: topology, gains and band applied");
    wait_log("reload: new gains and band in effect");
    let t = sim_time(&sim.addrs["Leader"]);
    wait_all(&cmd_log, &rovers, t + 0.5, |c| !c.is_stop());
    let (status, _) = serve.call("DELETE", "/convoys/ext", None);
    assert_eq!(status, 200);
    let (h, rows) = read_csv(&d.join("out/ext/records/Rover.csv"));
    let (lo, hi) = (
        col(&h, "min_follower_distance"),
        col(&h, "max_follower_distance"),
    );
    let bands: Vec<(&str, &str)> = rows
        .iter()
        .map(|r| (r[lo].as_str(), r[hi].as_str()))
        .collect();
    assert_eq!(bands.first(), Some(&("12.0", "15.0")));
    assert_eq!(bands.last(), Some(&("10.0", "20.0")));
    // Once changed it stays changed: one switch in the whole record.
    let switches = bands.windows(2).filter(|w| w[0] != w[1]).count();
    assert_eq!(switches, 1, "{bands:?}");
}

#[test]
fn the_dead_mans_switch_stops_every_rover_when_no_operator_calls() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (sim, cfg, cmd_log) = external(d, 2, "[daemon]\ndeadman_ms = 1500");
    let rovers = followers(2);
    let serve = Serve::start(d, &[cfg.to_str().unwrap()]);
    // Driving first, then stopped with no call to the API at all.
    wait_all(&cmd_log, &rovers, 0.0, |c| !c.is_stop());
    let t = sim_time(&sim.addrs["Leader"]);
    let stopped = wait_all(&cmd_log, &rovers, t, Cmd::is_stop);
    assert!(serve.log().contains("dead man's switch"), "{}", serve.log());
    // Latched: still stopped a while later; released by an operator, driving again.
    std::thread::sleep(Duration::from_millis(300));
    let last = last_commands(&cmd_log, &["Rover", "Follower2"]);
    assert!(
        last.iter().all(|c| c.is_stop() && c.time_s > stopped[0]),
        "{last:?}"
    );
    let t = sim_time(&sim.addrs["Leader"]);
    let (status, _) = serve.call("POST", "/release", None);
    assert_eq!(status, 200);
    wait_all(&cmd_log, &rovers, t, |c| !c.is_stop());
}

#[test]
fn a_convoy_that_cannot_reach_its_simulator_is_refused_with_the_reason() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let port = free_ports(2);
    let cfg = write(
        d,
        "nowhere.toml",
        &format!(
            "[simulator]\nmode = \"external\"\n{}",
            chain_rovers(
                1,
                Some(&|n: &str| if n == "Leader" { port[0] } else { port[1] })
            )
        ),
    );
    let serve = Serve::start(d, &[]);
    let (rc, out, err) = serve.ctl(&["start", cfg.to_str().unwrap()]);
    assert_eq!(rc, 2, "{out}{err}");
    assert!(
        err.contains("convoy \"nowhere\" could not start") && err.contains(&port[0].to_string()),
        "{err}"
    );
    let (_, out, _) = serve.ctl(&["list"]);
    assert_eq!(out.trim(), "no convoys");
}
