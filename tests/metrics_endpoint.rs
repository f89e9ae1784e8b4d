//! The metrics endpoint of a running `convoy run`, scraped over a real TCP socket while the run is live.
mod common;

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::process::Stdio;
use std::time::{Duration, Instant};

use common::*;

fn get(addr: &str, path: &str) -> String {
    get_with(addr, path, "")
}

/// A GET with extra header lines (each ending in CRLF).
fn get_with(addr: &str, path: &str, headers: &str) -> String {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    write!(
        s,
        "GET {path} HTTP/1.1\r\nHost: {addr}\r\n{headers}Connection: close\r\n\r\n"
    )
    .unwrap();
    let mut text = String::new();
    s.read_to_string(&mut text).unwrap();
    text
}

/// The value of one sample line `NAME{LABELS} VALUE`.
fn sample(text: &str, series: &str) -> Option<f64> {
    text.lines()
        .find_map(|l| l.strip_prefix(series)?.strip_prefix(' ')?.parse().ok())
}

#[test]
fn metrics_endpoint_serves_every_follower_while_the_run_is_live() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = write(
        dir.path(),
        "chain.toml",
        &format!(
            "[simulator]\nbase_port = 0\ntime_scale = 20\n[daemon]\nmetrics_addr = \"127.0.0.1:0\"\n[run]\nduration_s = 0\n{}",
            chain_rovers(3, None)
        ),
    );
    let mut run = convoy()
        .arg("run")
        .arg(&cfg)
        .arg("--out")
        .arg(dir.path().join("out"))
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(run.stdout.take().unwrap()).lines();
    let addr = loop {
        let line = lines
            .next()
            .expect("the run ended before announcing the endpoint")
            .unwrap();
        if let Some(url) = line.strip_prefix("metrics http://") {
            break url.trim_end_matches("/metrics").to_string();
        }
    };
    assert!(addr.starts_with("127.0.0.1:"), "{addr}");

    // Scrape until every follower has been commanded a few times.
    let followers = ["Rover", "Follower2", "Follower3"];
    let leaders = ["Leader", "Rover", "Follower2"];
    let deadline = Instant::now() + Duration::from_secs(20);
    let text = loop {
        let response = get(&addr, "/metrics");
        assert!(response.starts_with("HTTP/1.1 200"), "{response}");
        let done = followers.iter().zip(leaders).all(|(f, l)| {
            sample(
                &response,
                &format!("convoy_follower_commands_total{{rover=\"{f}\",leader=\"{l}\"}}"),
            )
            .is_some_and(|n| n >= 5.0)
        });
        if done {
            break response;
        }
        assert!(
            Instant::now() < deadline,
            "followers not commanded in 20 s:\n{response}"
        );
        std::thread::sleep(Duration::from_millis(100));
    };
    for (f, l) in followers.iter().zip(leaders) {
        let labels = format!("rover=\"{f}\",leader=\"{l}\"");
        for name in [
            "convoy_follower_distance",
            "convoy_follower_in_band_ratio",
            "convoy_follower_deadline_misses_total",
            "convoy_follower_stale_stops_total",
            "convoy_follower_reconnects_total",
            "convoy_follower_leader_pose_age_seconds_count",
            "convoy_follower_tick_latency_seconds_count",
            "convoy_follower_command_interval_seconds_count",
        ] {
            let v = sample(&text, &format!("{name}{{{labels}}}"));
            assert!(v.is_some(), "no {name} for {f}:\n{text}");
        }
        let d = sample(&text, &format!("convoy_follower_distance{{{labels}}}")).unwrap();
        assert!(d > 5.0 && d < 30.0, "{f} at distance {d}");
        let inf = format!("convoy_follower_leader_pose_age_seconds_bucket{{{labels},le=\"+Inf\"}}");
        assert!(sample(&text, &inf).unwrap() >= 4.0, "{inf}:\n{text}");
    }
    for family in [
        "convoy_follower_leader_pose_age_seconds histogram",
        "convoy_follower_tick_latency_seconds histogram",
        "convoy_follower_deadline_misses_total counter",
    ] {
        assert!(text.contains(&format!("# TYPE {family}")), "{family}");
    }

    // A Prometheus server asks for OpenMetrics first: counters are typed without `_total`
    // there, their samples keep it, and the exposition ends with `# EOF`.
    let om = get_with(
        &addr,
        "/metrics",
        "Accept: application/openmetrics-text;version=1.0.0;q=0.5,text/plain;version=0.0.4;q=0.3\r\n",
    );
    assert!(om.contains("application/openmetrics-text"), "{om}");
    assert!(om.ends_with("# EOF\n"), "{om}");
    assert!(
        om.contains("# TYPE convoy_follower_deadline_misses counter\n"),
        "{om}"
    );
    for (f, l) in followers.iter().zip(leaders) {
        let series = format!("convoy_follower_commands_total{{rover=\"{f}\",leader=\"{l}\"}}");
        assert!(
            sample(&om, &series).is_some_and(|n| n >= 5.0),
            "{series}:\n{om}"
        );
    }

    let status = get(&addr, "/status");
    let body = status.split("\r\n\r\n").nth(1).unwrap();
    let v: serde_json::Value = serde_json::from_str(body).unwrap();
    let names: Vec<&str> = v["followers"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["rover"].as_str().unwrap())
        .collect();
    assert_eq!(names, followers);

    // SAFETY: kill(2) with a pid we spawned and a valid signal number has no memory effects.
    assert_eq!(
        unsafe { libc::kill(run.id() as libc::pid_t, libc::SIGTERM) },
        0
    );
    let status = run.wait().unwrap();
    assert_eq!(status.code(), Some(0));
    // The endpoint went away with the run.
    assert!(TcpStream::connect(&addr).is_err());
}

#[test]
fn metrics_addr_beyond_loopback_is_bad_input() {
    let out = convoy()
        .args(["run", "config/pair.toml", "--metrics-addr", "0.0.0.0:9464"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("must be a loopback address"));
}
