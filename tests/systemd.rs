//! `convoy serve` under systemd: a real `convoy serve` tells a notify socket the test binds
//! (as systemd's `NOTIFY_SOCKET`) READY=1 once it serves, WATCHDOG=1 at half of
//! `WATCHDOG_USEC`, STOPPING=1 at SIGTERM; and `docs/convoy.service` passes
//! `systemd-analyze verify`.
mod common;

use std::os::unix::net::{UnixDatagram, UnixStream};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::*;

/// Datagrams received until `until` says stop, each with when it came; panics past `within`.
fn receive(
    sock: &UnixDatagram,
    within: Duration,
    until: impl Fn(&[(Instant, String)]) -> bool,
) -> Vec<(Instant, String)> {
    let start = Instant::now();
    let mut got = Vec::new();
    let mut buf = [0u8; 4096];
    sock.set_read_timeout(Some(Duration::from_millis(50)))
        .unwrap();
    while !until(&got) {
        assert!(
            start.elapsed() < within,
            "waited {within:?}; got {:?}",
            texts(&got)
        );
        if let Ok(n) = sock.recv(&mut buf) {
            got.push((
                Instant::now(),
                String::from_utf8_lossy(&buf[..n]).to_string(),
            ));
        }
    }
    got
}

fn texts(got: &[(Instant, String)]) -> Vec<&str> {
    got.iter().map(|(_, t)| t.as_str()).collect()
}

#[test]
fn serve_notifies_ready_pings_the_watchdog_and_says_stopping() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let notify = d.join("notify.sock");
    let sock = UnixDatagram::bind(&notify).unwrap();
    let cfg = write(
        d,
        "yard.toml",
        &format!("[simulator]\nbase_port = 0\n{}", chain_rovers(1, None)),
    );
    let control = d.join("control.sock");
    let mut child = convoy()
        .env("NOTIFY_SOCKET", &notify)
        // 400 ms: a ping every 200 ms.
        .env("WATCHDOG_USEC", "400000")
        .env_remove("WATCHDOG_PID")
        .arg("serve")
        .arg(&cfg)
        .arg("--socket")
        .arg(&control)
        .arg("--out")
        .arg(d.join("out"))
        .stdout(Stdio::null())
        .spawn()
        .unwrap();

    let got = receive(&sock, Duration::from_secs(20), |g| {
        g.iter().any(|(_, t)| t.contains("READY=1"))
    });
    // READY comes first, and only once the control socket answers and the config's
    // convoy drives.
    assert!(got[0].1.contains("READY=1"), "{:?}", texts(&got));
    assert!(
        UnixStream::connect(&control).is_ok(),
        "READY before the socket serves"
    );
    let o = convoy()
        .arg("ctl")
        .arg("--socket")
        .arg(&control)
        .args(["list"])
        .output()
        .unwrap();
    let list = String::from_utf8_lossy(&o.stdout);
    assert!(list.contains("yard") && list.contains("running"), "{list}");

    // Watchdog pings, about 200 ms apart.
    let got = receive(&sock, Duration::from_secs(5), |g| {
        g.iter().filter(|(_, t)| t.contains("WATCHDOG=1")).count() >= 4
    });
    let pings: Vec<Instant> = got
        .iter()
        .filter(|(_, t)| t.contains("WATCHDOG=1"))
        .map(|(at, _)| *at)
        .collect();
    let gaps: Vec<f64> = pings
        .windows(2)
        .map(|w| (w[1] - w[0]).as_secs_f64() * 1000.0)
        .collect();
    assert!(
        gaps.iter().all(|g| (150.0..350.0).contains(g)),
        "ping gaps {gaps:?} ms, want about 200"
    );

    sigterm(child.id());
    let got = receive(&sock, Duration::from_secs(5), |g| {
        g.iter().any(|(_, t)| t.contains("STOPPING=1"))
    });
    assert!(
        !texts(&got).iter().any(|t| t.contains("READY=1")),
        "{:?}",
        texts(&got)
    );
    let status = wait_exit(&mut child, Duration::from_secs(10));
    assert!(status.success(), "{status:?}");
    // STOPPING came before the convoy was stopped and its summary written.
    assert!(d.join("out/yard/summary.csv").exists());
}

#[test]
fn without_a_notify_socket_serve_runs_as_before() {
    let dir = tempfile::tempdir().unwrap();
    let control = dir.path().join("control.sock");
    let mut child = convoy()
        .env_remove("NOTIFY_SOCKET")
        .env("WATCHDOG_USEC", "100000")
        .arg("serve")
        .arg("--socket")
        .arg(&control)
        .arg("--out")
        .arg(dir.path().join("out"))
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while UnixStream::connect(&control).is_err() {
        assert!(start.elapsed() < Duration::from_secs(10), "never served");
        std::thread::sleep(Duration::from_millis(20));
    }
    sigterm(child.id());
    assert!(wait_exit(&mut child, Duration::from_secs(10)).success());
}

#[test]
fn the_unit_passes_systemd_analyze_verify() {
    let unit = Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/convoy.service");
    let text = std::fs::read_to_string(&unit).unwrap();
    assert!(
        text.contains("Type=notify") && text.contains("WatchdogSec="),
        "{text}"
    );
    assert!(
        text.contains("ExecStart=/usr/local/bin/convoy serve"),
        "{text}"
    );
    // The unit as installed names /usr/local/bin/convoy; verify checks that the command
    // exists, so the copy under test names the binary just built.
    let dir = tempfile::tempdir().unwrap();
    let copy = dir.path().join("convoy.service");
    std::fs::write(
        &copy,
        text.replace("/usr/local/bin/convoy", env!("CARGO_BIN_EXE_convoy")),
    )
    .unwrap();
    let o = Command::new("systemd-analyze")
        .args(["verify", "--man=no"])
        .arg(&copy)
        .output()
        .expect("this test needs systemd-analyze (apt-get install systemd)");
    let err = String::from_utf8_lossy(&o.stderr);
    // Verify loads every unit it names; in a container without systemd running it may
    // warn about the host's own units, but never about ours.
    let ours: Vec<&str> = err.lines().filter(|l| l.contains("convoy")).collect();
    assert!(
        o.status.success() && ours.is_empty(),
        "{:?}\n{err}",
        o.status
    );
}
