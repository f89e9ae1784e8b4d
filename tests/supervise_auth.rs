//! `[zenoh.auth]` on real hosts: a convoy of two `convoy supervise` hosts in network
//! namespaces with user/password credentials and per-rover access control, and a rogue
//! Zenoh publisher of the test's own in a third namespace that publishes the Leader's pose
//! 5 km away (which, taken, would send the follower driving off) (a) without credentials,
//! (b) with a wrong password, (c) as a valid member on a rover key that is not its own.
//! No rover may move because of it, and every refusal must be visible: (a) and (b) never
//! get a connection, (c) is denied by the follower host's access control (its trace log),
//! while the same member's put on its own key does reach convoy (counted as refused there).
//!
//! Needs root and `ip` (iproute2), as CI has; without them the test fails saying so.
mod common;

use std::path::Path;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use common::netns::Hosts;
use common::*;
use convoy::netboard::record::PoseRecord;
use zenoh::Wait;

const SECONDS: f64 = 20.0;
const TIME_SCALE: f64 = 2.0;
/// Where the rogue says the Leader is: far beyond anywhere the real Leader drives.
const ROGUE_X: f64 = 5000.0;
const PASSWORDS: [&str; 2] = ["leader-host-pw-4711", "follower-host-pw-0815"];

fn unix_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap()
        .as_nanos() as u64
}

/// A pose at `ROGUE_X` stamped 80 ms ahead, within the clock tolerance (100 ms): convoy's
/// intake would take it, and then refuse the real Leader's poses of the next 80 ms as
/// older, so that a rogue publishing every 20 ms would own the slot.
fn rogue_pose() -> Vec<u8> {
    let now = unix_ns() + 80_000_000;
    PoseRecord {
        x: ROGUE_X,
        z: 0.0,
        heading_deg: 0.0,
        speed: 0.0,
        intent_accel: 0.0,
        sampled_unix_ns: now,
        published_unix_ns: now,
    }
    .encode()
    .to_vec()
}

/// What the rogue saw in one attempt.
#[derive(Debug)]
struct Attempt {
    /// Whether any peer ever accepted its connection.
    connected: bool,
    puts: usize,
}

/// A Zenoh peer connecting to `target` (with `credentials` if any), publishing the rogue
/// pose on each of `keys` every 20 ms for `publish_for` once connected (or, if it never is,
/// from the start on: a put with no peer goes nowhere, and must not somehow arrive later).
fn rogue(
    target: &str,
    credentials: Option<(&str, &str)>,
    keys: &[String],
    publish_for: Duration,
) -> Attempt {
    let mut c = zenoh::Config::default();
    let mut set = |k: &str, v: String| c.insert_json5(k, &v).unwrap();
    set("mode", "\"peer\"".into());
    set("listen/endpoints", "[]".into());
    set("connect/endpoints", format!("[\"tcp/{target}\"]"));
    set("connect/exit_on_failure", "false".into());
    set(
        "connect/retry",
        r#"{"period_init_ms": 100, "period_max_ms": 200, "period_increase_factor": 2}"#.into(),
    );
    set("scouting/multicast/enabled", "false".into());
    if let Some((user, password)) = credentials {
        set(
            "transport/auth/usrpwd",
            format!(r#"{{"user": "{user}", "password": "{password}"}}"#),
        );
    }
    let session = zenoh::open(c).wait().unwrap();
    let peers = || session.info().peers_zid().wait().count();
    // A member's connection comes within a second or two; wait as long for the others.
    let start = Instant::now();
    while peers() == 0 && start.elapsed() < Duration::from_secs(3) {
        std::thread::sleep(Duration::from_millis(20));
    }
    let mut connected = peers() > 0;
    let mut puts = 0;
    let start = Instant::now();
    while start.elapsed() < publish_for {
        for k in keys {
            session.put(k.clone(), rogue_pose()).wait().unwrap();
            puts += 1;
        }
        connected |= peers() > 0;
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = session.close().wait();
    Attempt { connected, puts }
}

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

/// `poses refused: T (undecodable U, future F, unknown rover N, local rover L, outdated O)`
fn refused(stdout: &str) -> Vec<u64> {
    let line = stdout
        .lines()
        .find(|l| l.starts_with("poses refused: "))
        .unwrap_or_else(|| panic!("no refusals line:\n{stdout}"));
    line.split(|c: char| !c.is_ascii_digit())
        .filter(|s| !s.is_empty())
        .map(|s| s.parse().unwrap())
        .collect()
}

#[test]
fn a_rogue_publisher_never_moves_a_rover() {
    let tag = format!("a{}", std::process::id() % 10_000);
    // A subnet of this test's own (the other namespace tests use 10.213.x).
    let net = format!("10.214.{}", std::process::id() % 250 + 1);
    // 0: the Leader's host; 1: Rover and Follower2 (Rover follows the Leader across);
    // 2: the rogue.
    let mut hosts = Hosts::new(&tag, &net, 3);
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let convoy_key = format!("t{tag}");
    let dictionary = write(
        d,
        "members",
        &format!("host0:{}\nhost1:{}\n", PASSWORDS[0], PASSWORDS[1]),
    );
    let follower_host = format!("{net}.3:7447");
    let config = |user: &str, endpoints: &str| {
        format!(
            "[simulator]\nmode = \"external\"\nhost = \"{net}.1\"\nbase_port = 43000\ntime_scale = {TIME_SCALE}\n\
             [run]\nseed = 5\nduration_s = {SECONDS}\n\
             [zenoh]\nconvoy = \"{convoy_key}\"\n{endpoints}\n\
             [zenoh.auth]\ndictionary = \"{}\"\nuser = \"{user}\"\n\
             [zenoh.auth.members]\nhost0 = [\"Leader\"]\nhost1 = [\"Rover\", \"Follower2\"]\n{}",
            dictionary.display(),
            chain_rovers(2, None)
        )
    };
    let sim_cfg = write(d, "sim.toml", &config("host0", ""));
    let _sim = SimProcess::start(&sim_cfg, &[]);
    // The Leader's host connects to its follower's host, which accepts and so knows (and
    // checks) who is sending the Leader's poses.
    let cfg1 = write(
        d,
        "host1.toml",
        &config(
            "host1",
            &format!("listen = [\"tcp/{follower_host}\"]\nconnect = []"),
        ),
    );
    let cfg0 = write(
        d,
        "host0.toml",
        &config("host0", &format!("connect = [\"tcp/{follower_host}\"]")),
    );
    let supervise = |cfg: &Path, out: &Path, rovers: &[&str]| {
        let mut a = vec![
            "supervise".to_string(),
            cfg.display().to_string(),
            "--out".into(),
            out.display().to_string(),
            "--rover".into(),
        ];
        a.extend(rovers.iter().map(|r| r.to_string()));
        a
    };
    let (out0, out1) = (d.join("out0"), d.join("out1"));
    // The follower's host traces its access control's decisions; the Leader's host asks for
    // zenoh's debug log, where zenoh prints its config (and the password) unless convoy
    // filters that line out.
    let acl_trace = "warn,zenoh::net::routing::interceptor::access_control=trace";
    let a1 = supervise(&cfg1, &out1, &["Rover", "Follower2"]);
    let a1: Vec<&str> = a1.iter().map(String::as_str).collect();
    let host1 = hosts.spawn_in(1, d, acl_trace, &a1);
    let a0 = supervise(&cfg0, &out0, &["Leader"]);
    let a0: Vec<&str> = a0.iter().map(String::as_str).collect();
    let host0 = hosts.spawn_in(0, d, "warn,zenoh=debug", &a0);

    // The rogue: a thread of this test moved into namespace 2, which starts Zenoh there.
    let leader_key = format!("convoy/{convoy_key}/pose/Leader");
    let rover_key = format!("convoy/{convoy_key}/pose/Rover");
    let rogue_ip = format!("{net}.4");
    let rogue_thread = {
        let ns_path = hosts.namespaces[2].clone();
        let target = follower_host.clone();
        let (leader_key, rover_key) = (leader_key.clone(), rover_key.clone());
        let rogue_ip = rogue_ip.clone();
        std::thread::spawn(move || {
            common::netns::enter(&ns_path);
            // The follower's host listens (and this thread is where it should be).
            let start = Instant::now();
            let probe = loop {
                match std::net::TcpStream::connect(&target) {
                    Ok(s) => break s,
                    Err(e) if start.elapsed() > Duration::from_secs(10) => {
                        panic!("the follower's host never listened on {target}: {e}")
                    }
                    Err(_) => std::thread::sleep(Duration::from_millis(50)),
                }
            };
            assert_eq!(probe.local_addr().unwrap().ip().to_string(), rogue_ip);
            drop(probe);
            let second = Duration::from_secs(1);
            let leader = std::slice::from_ref(&leader_key);
            let none = rogue(&target, None, leader, second);
            let wrong = rogue(&target, Some(("host1", "not-the-password")), leader, second);
            let member = rogue(
                &target,
                Some(("host1", PASSWORDS[1])),
                &[leader_key.clone(), rover_key.clone()],
                Duration::from_secs(2),
            );
            (none, wrong, member)
        })
    };
    let (none, wrong, member) = rogue_thread.join().unwrap();
    eprintln!("rogue: no credentials {none:?}, wrong password {wrong:?}, member {member:?}");

    let wall = Duration::from_secs_f64(SECONDS / TIME_SCALE + 20.0);
    for (i, child) in [(0, host0), (1, host1)] {
        let status = wait_exit(&mut hosts.children[child], wall);
        let err = std::fs::read_to_string(d.join(format!("host{i}.err"))).unwrap_or_default();
        assert!(status.success(), "host {i} exited {status:?}:\n{err}");
    }
    let stdout1 = std::fs::read_to_string(d.join("host1.out")).unwrap();
    let stderr1 = std::fs::read_to_string(d.join("host1.err")).unwrap();

    let ticks = SECONDS / 0.1;
    // No rover moved because of the rogue: the Leader Rover saw is never the rogue's, and
    // both followers stayed in band.
    let (h, rows) = read_csv(&out1.join("records").join("Rover.csv"));
    let x = col(&h, "leader_world_cs_x");
    let seen: Vec<f64> = rows
        .iter()
        .filter_map(|r| r[x].parse::<f64>().ok())
        .filter(|v| v.is_finite())
        .collect();
    let far = seen.iter().cloned().fold(0.0_f64, |m, v| m.max(v.abs()));
    assert!(far < ROGUE_X / 10.0, "Rover saw its leader at x = {far}");
    assert!(
        seen.len() as f64 >= 0.95 * ticks,
        "Rover had a leader's pose on {} of {ticks} ticks: did the rogue's reach it?",
        seen.len()
    );
    let band = in_band(&out1.join("summary.csv"));
    eprintln!("in band on host 1: {band:?}; farthest leader x seen {far:.1} m");
    assert_eq!(band.len(), 2, "{band:?}");
    for (name, pct) in &band {
        assert!(*pct >= 95.0, "{name}: {pct} % in band");
    }

    // Refused by zenoh: without the dictionary's password no connection is ever made.
    assert!(!none.connected, "a peer without credentials was let in");
    assert!(!wrong.connected, "a peer with a wrong password was let in");
    assert!(none.puts > 0 && wrong.puts > 0);
    // A member's credentials are let in, from the same namespace, so (a) and (b) were
    // refused for their credentials, not for want of a route.
    assert!(member.connected, "the member's credentials were refused");
    // Its puts on its own key (Rover, driven on host 1) passed the access control and
    // reached convoy's intake, refused there as a local rover's; those on the Leader's key
    // were denied by the access control (zenoh's trace), so nothing else was refused.
    let r = refused(&stdout1);
    eprintln!(
        "host 1: {}",
        stdout1
            .lines()
            .filter(|l| l.starts_with("pose"))
            .collect::<Vec<_>>()
            .join("\n        ")
    );
    let (total, local_rover) = (r[0], r[4]);
    assert!(
        local_rover >= 1,
        "the member's own-key puts never reached convoy:\n{stdout1}"
    );
    assert_eq!(total, local_rover, "{stdout1}");
    let denied = stderr1
        .lines()
        .filter(|l| l.contains("is unauthorized to") && l.contains(&leader_key))
        .count();
    eprintln!("host 1's access control: {denied} denials of a put on {leader_key} traced");
    assert!(
        denied >= 1,
        "no denial of the member's puts on {leader_key} in host 1's log"
    );
    // The Leader's liveliness token was let through too: a follower still learns at once
    // that its leader's host went.
    let alive = format!("convoy/{convoy_key}/alive/Leader");
    assert!(
        stderr1.lines().any(
            |l| l.contains("is authorized to Liveliness Token (ingress)") && l.contains(&alive)
        ),
        "host 1's access control never let the Leader's token {alive} in"
    );
    // The Leader's own poses came through, authenticated, every tick.
    let leader_line = stdout1
        .lines()
        .find(|l| l.starts_with("pose latency Leader: "))
        .unwrap_or_else(|| panic!("no Leader latency on host 1:\n{stdout1}"));
    let poses: f64 = leader_line["pose latency Leader: ".len()..]
        .split(' ')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert!(poses >= 0.95 * ticks, "{leader_line}: {ticks} ticks");

    // The passwords are in no output of either host, zenoh's debug log included.
    for i in 0..2 {
        for ext in ["out", "err"] {
            let text = std::fs::read_to_string(d.join(format!("host{i}.{ext}"))).unwrap();
            for p in PASSWORDS {
                assert!(!text.contains(p), "host{i}.{ext} shows a password");
            }
        }
    }
}

#[test]
fn supervise_names_what_is_wrong_with_its_credentials_and_never_the_password() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let dictionary = write(d, "members", "host0:secret-of-host0\n");
    let cfg = write(
        d,
        "c.toml",
        &format!(
            "[zenoh.auth]\ndictionary = \"{}\"\nuser = \"host1\"\n\
             [zenoh.auth.members]\nhost0 = [\"Leader\"]\nhost1 = [\"Rover\"]\n{}",
            dictionary.display(),
            chain_rovers(1, None)
        ),
    );
    let run = |rover: &str| {
        let o = convoy()
            .args(["supervise", cfg.to_str().unwrap(), "--duration", "1"])
            .arg("--out")
            .arg(d.join("out"))
            .args(["--rover", rover])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr).to_string();
        assert!(!err.contains("secret-of-host0"), "{err}");
        (o.status.code(), err)
    };
    // This host's user may not publish the Leader: refused before anything opens.
    let (code, err) = run("Leader");
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("--rover \"Leader\": [zenoh.auth.members] does not let this host's user \"host1\" publish it (its publisher: host0)"),
        "{err}"
    );
    // Its own rover, but the dictionary has no entry for it.
    let (code, err) = run("Rover");
    assert_ne!(code, Some(0), "{err}");
    assert!(
        err.contains("zenoh.auth.user = \"host1\": no entry for it in"),
        "{err}"
    );
}
