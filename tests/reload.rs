//! SIGHUP's topology changes and a join that fails late, on a real `convoy serve` (its
//! unix socket) against a real `convoy sim` with a command log, time scale 5: a file that
//! adds a follower (it joins behind the rover the file names and ends in band, nobody too
//! close), one that drops one (it leaves and stops, the rover behind re-links), one that
//! puts a rover into a link (the one behind makes room), files that
//! are invalid or that join and leave cannot reach (refused whole, the convoy untouched);
//! a join whose simulator channel refuses (a 500 naming the rover, the lineup and the
//! running convoy as they were, and other API calls answered meanwhile).
mod common;

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use common::rows::rows;
use common::serve::Serve;
use common::*;
use serde_json::json;

const TIME_SCALE: f64 = 5.0;

/// A rover of a convoy file: its name and whom it follows (`None`: a standby rover).
type Place<'a> = (&'a str, Option<&'a str>);

/// The simulator's rovers: a chain of two and two spares.
const SIM_ROVERS: [&str; 5] = ["Leader", "Rover", "Follower2", "Spare1", "Spare2"];

/// A `convoy sim` with every rover of [`SIM_ROVERS`] and a command log.
fn sim(d: &Path) -> (SimProcess, std::path::PathBuf) {
    let mut text = "[simulator]\nbase_port = 0\nworld = \"perturbed\"\n".to_string();
    for (i, r) in SIM_ROVERS.iter().enumerate() {
        text += &format!("[[rover]]\nname = \"{r}\"\n");
        if i > 0 && i < 3 {
            text += &format!("follows = \"{}\"\n", SIM_ROVERS[i - 1]);
        } else if i >= 3 {
            text += "standby = true\n";
        }
    }
    let cfg = write(d, "sim.toml", &text);
    let log = d.join("commands.csv");
    let scale = TIME_SCALE.to_string();
    let sim = SimProcess::start(
        &cfg,
        &[
            "--command-log",
            log.to_str().unwrap(),
            "--time-scale",
            &scale,
        ],
    );
    (sim, log)
}

/// A convoy config on `sim`: `rovers` as (name, follows) with `None` a standby rover
/// (the Leader is always first), each on its simulator port unless `ports` says.
fn convoy_cfg(rovers: &[Place], port: impl Fn(&str) -> u16, extra: &str) -> String {
    let mut text = format!(
        "[simulator]\nmode = \"external\"\ntime_scale = {TIME_SCALE}\nworld = \"perturbed\"\n{extra}\n[[rover]]\nname = \"Leader\"\nport = {}\n",
        port("Leader")
    );
    for (name, follows) in rovers {
        text += &format!("[[rover]]\nname = \"{name}\"\nport = {}\n", port(name));
        match follows {
            Some(f) => text += &format!("follows = \"{f}\"\n"),
            None => text += "standby = true\n",
        }
    }
    text
}

fn hup(serve: &Serve) {
    // SAFETY: kill(2) on a child we spawned.
    assert_eq!(
        unsafe { libc::kill(serve.child.id() as libc::pid_t, libc::SIGHUP) },
        0
    );
}

/// Waits until the log has `what` `n` times (or more).
fn wait_log(serve: &Serve, what: &str, n: usize, within: Duration) {
    let deadline = Instant::now() + within;
    while serve.log().matches(what).count() < n {
        assert!(
            Instant::now() < deadline,
            "not {n} x {what:?} in:\n{}",
            serve.log()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Waits until `rover`'s records have a row in band behind `leader`; returns its time.
fn wait_in_band(out: &Path, rover: &str, leader: &str) -> f64 {
    rows::wait_in_band(
        out,
        rover,
        leader,
        Duration::from_secs_f64(150.0 / TIME_SCALE),
    )
}

/// Every follower still commanded, none stopped: the last command of each after `since`.
fn all_driving(cmd_log: &Path, rovers: &[&str]) {
    let seen_at = commands(cmd_log).last().map_or(0.0, |c| c.time_s);
    wait_for_commands(cmd_log, Duration::from_secs(10), |c| {
        rovers.iter().all(|r| {
            c.iter()
                .rev()
                .find(|c| c.rover == *r)
                .is_some_and(|c| c.time_s > seen_at && !c.is_stop())
        })
    });
}

/// Both tests' start: `convoy serve` on `NAME.toml` (Rover behind the Leader, Follower2
/// behind Rover, Spare1 and Spare2 standing by; each rover on the port `port` gives), once
/// both followers are commanded. Gives the server, its config file and the convoy's records.
fn serve_chain(
    d: &Path,
    name: &str,
    port: &impl Fn(&str) -> u16,
    cmd_log: &Path,
) -> (Serve, PathBuf, PathBuf) {
    let start = [
        ("Rover", Some("Leader")),
        ("Follower2", Some("Rover")),
        ("Spare1", None),
        ("Spare2", None),
    ];
    let cfg = write(d, &format!("{name}.toml"), &convoy_cfg(&start, port, ""));
    let serve = Serve::start(d, &[cfg.to_str().unwrap()]);
    let out = d.join("out").join(name);
    all_driving(cmd_log, &["Rover", "Follower2"]);
    (serve, cfg, out)
}

#[test]
fn sighup_joins_a_follower_the_file_adds_and_leaves_one_it_drops_and_refuses_what_it_cannot() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (sim, cmd_log) = sim(d);
    // A rover the simulator does not have gets a port nobody uses (never reached).
    let port = |n: &str| {
        if SIM_ROVERS.contains(&n) {
            sim.port(n)
        } else {
            9
        }
    };
    let (serve, cfg, out) = serve_chain(d, "rl", &port, &cmd_log);

    // Refused whole, logged, nothing changed: an invalid file, then valid files that join
    // and leave cannot reach (a new Leader, a re-ordered chain, a branch, a new rover).
    let refusals: [(&[Place], &str); 4] = [
        (&[("Rover", Some("Nosuch"))], "names no rover"),
        (
            &[
                ("Follower2", Some("Leader")),
                ("Rover", Some("Follower2")),
                ("Spare1", None),
            ],
            "join and leave cannot re-order a running chain",
        ),
        (
            &[
                ("Rover", Some("Leader")),
                ("Follower2", Some("Rover")),
                ("Spare1", Some("Rover")),
            ],
            "never beside a rover",
        ),
        (
            &[
                ("Rover", Some("Leader")),
                ("Follower2", Some("Rover")),
                ("Spare9", Some("Follower2")),
            ],
            "\"Spare9\" is not a rover of the running convoy",
        ),
    ];
    let mut refused = 0;
    for (rovers, says) in refusals {
        std::fs::write(&cfg, convoy_cfg(rovers, port, "")).unwrap();
        hup(&serve);
        refused += 1;
        wait_log(
            &serve,
            "SIGHUP: the config is refused",
            refused,
            Duration::from_secs(10),
        );
        assert!(
            serve.log().contains(says),
            "no {says:?} in:\n{}",
            serve.log()
        );
    }
    // A new Leader (`convoy_cfg` always puts "Leader" first, so this one is by hand).
    std::fs::write(
        &cfg,
        format!(
            "[simulator]\nmode = \"external\"\ntime_scale = {TIME_SCALE}\nworld = \"perturbed\"\n\
             [[rover]]\nname = \"Rover\"\nport = {}\n[[rover]]\nname = \"Leader\"\nport = {}\nfollows = \"Rover\"\n",
            port("Rover"),
            port("Leader")
        ),
    )
    .unwrap();
    hup(&serve);
    refused += 1;
    wait_log(
        &serve,
        "SIGHUP: the config is refused",
        refused,
        Duration::from_secs(10),
    );
    assert!(
        serve
            .log()
            .contains("a new Leader takes a stop and a start"),
        "{}",
        serve.log()
    );
    assert!(
        !serve.log().contains("join: a Supervisor added"),
        "{}",
        serve.log()
    );
    assert!(
        !serve.log().contains("leave: pulling out"),
        "{}",
        serve.log()
    );
    assert!(rows(&out, "Spare1").is_empty() && rows(&out, "Spare2").is_empty());
    let (status, st) = serve.call("GET", "/convoys/rl", None);
    assert_eq!(
        (status, st["state"].as_str()),
        (200, Some("running")),
        "{st}"
    );
    all_driving(&cmd_log, &["Rover", "Follower2"]);

    // Added: Spare1 behind Follower2 (at the back), with a new band in the same file.
    let added = [
        ("Rover", Some("Leader")),
        ("Follower2", Some("Rover")),
        ("Spare1", Some("Follower2")),
        ("Spare2", None),
    ];
    std::fs::write(&cfg, convoy_cfg(&added, port, "")).unwrap();
    hup(&serve);
    wait_log(&serve, "reload: joined", 1, Duration::from_secs(10));
    wait_log(
        &serve,
        "SIGHUP: topology, gains and band applied",
        1,
        Duration::from_secs(10),
    );
    let joined_in_band = wait_in_band(&out, "Spare1", "Follower2");
    eprintln!("Spare1 in band behind Follower2 at {joined_in_band:.1} s");

    // Dropped: Follower2 leaves (the file parks it), Spare1 re-links to Rover. A rover
    // still settling after its join refuses the leave whole (busy): tried until taken.
    let dropped = [
        ("Rover", Some("Leader")),
        ("Spare1", Some("Rover")),
        ("Follower2", None),
        ("Spare2", None),
    ];
    std::fs::write(&cfg, convoy_cfg(&dropped, port, "")).unwrap();
    let deadline = Instant::now() + Duration::from_secs_f64(150.0 / TIME_SCALE);
    let mut hups = 0;
    while !serve.log().contains("reload: left") {
        assert!(
            Instant::now() < deadline,
            "the leave never taken:\n{}",
            serve.log()
        );
        hup(&serve);
        hups += 1;
        std::thread::sleep(Duration::from_millis(500));
    }
    let left_at = rows(&out, "Spare1").last().unwrap().0;
    let back = wait_in_band(&out, "Spare1", "Rover");
    assert!(
        back - left_at <= 20.0,
        "Spare1 in band {:.1} s after the leave",
        back - left_at
    );
    eprintln!(
        "{hups} SIGHUPs until the leave was taken; Spare1 in band behind Rover {:.1} s after",
        back - left_at
    );
    // The leaver's last command is STOP.
    wait_for_commands(&cmd_log, Duration::from_secs(30), |c| {
        c.iter()
            .rev()
            .find(|c| c.rover == "Follower2")
            .is_some_and(|c| c.is_stop())
    });

    // Into a link: Spare2 between Rover and Spare1 (join --after Rover, Spare1 makes room).
    let between = [
        ("Rover", Some("Leader")),
        ("Spare2", Some("Rover")),
        ("Spare1", Some("Spare2")),
        ("Follower2", None),
    ];
    std::fs::write(&cfg, convoy_cfg(&between, port, "")).unwrap();
    let deadline = Instant::now() + Duration::from_secs_f64(150.0 / TIME_SCALE);
    while serve.log().matches("reload: joined").count() < 2 {
        assert!(
            Instant::now() < deadline,
            "the join never taken:\n{}",
            serve.log()
        );
        hup(&serve);
        std::thread::sleep(Duration::from_millis(500));
    }
    assert!(
        serve.log().contains("making_room=Some(\"Spare1\")"),
        "{}",
        serve.log()
    );
    wait_in_band(&out, "Spare2", "Rover");
    wait_in_band(&out, "Spare1", "Spare2");
    let (status, _) = serve.call("DELETE", "/convoys/rl", None);
    assert_eq!(status, 200);

    // Nobody too close, no contact, in any record (the leaver before it left).
    for r in ["Rover", "Follower2", "Spare1", "Spare2"] {
        let rs = rows(&out, r);
        assert!(!rs.is_empty(), "no records of {r}");
        let bad: Vec<_> = rs
            .iter()
            .filter(|x| {
                let leaving = r == "Follower2" && x.0 >= left_at;
                (x.2 == "too_close" && !leaving) || (!x.3.is_empty() && x.3 != "0")
            })
            .collect();
        assert!(bad.is_empty(), "{r}: {:?}", &bad[..bad.len().min(5)]);
    }
    assert!(!serve.log().contains("panicked"), "{}", serve.log());
}

#[test]
fn a_join_whose_simulator_refuses_leaves_the_lineup_and_the_convoy_as_they_were() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (sim, cmd_log) = sim(d);
    // Spare1's channel: a port nobody listens on (bound, then let go), so every connect is
    // refused; the daemon retries it for its 5 s connect window, then gives up.
    let refusing = {
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        l.local_addr().unwrap().port()
    };
    let port = |n: &str| if n == "Spare1" { refusing } else { sim.port(n) };
    let (serve, cfg, out) = serve_chain(d, "lf", &port, &cmd_log);

    // Spare1's join connects on a thread of its own; meanwhile the API answers, and a
    // join that takes none of the rovers it holds goes through.
    std::thread::scope(|s| {
        let failing = s.spawn(|| {
            let t = Instant::now();
            let a = serve.call("POST", "/convoys/lf/join", Some(json!({"rover": "Spare1"})));
            (a, t.elapsed())
        });
        std::thread::sleep(Duration::from_millis(500));
        let t = Instant::now();
        let (status, st) = serve.call("GET", "/convoys/lf", None);
        assert_eq!(status, 200, "{st}");
        // The tail (Follower2) is held by Spare1's join: a leave of it is refused at once.
        let (status, b) = serve.call(
            "POST",
            "/convoys/lf/leave",
            Some(json!({"rover": "Follower2"})),
        );
        assert_eq!(status, 409, "{b}");
        assert!(
            b["error"]
                .as_str()
                .unwrap()
                .contains("\"Follower2\" is still joining"),
            "{b}"
        );
        let (status, b) = serve.call(
            "POST",
            "/convoys/lf/join",
            Some(json!({"rover": "Spare2", "after": "Leader"})),
        );
        assert_eq!(status, 200, "{b}");
        assert_eq!(
            (b["leader"].as_str(), b["relinked"].as_str()),
            (Some("Leader"), Some("Rover"))
        );
        let answered = t.elapsed();
        let ((status, b), took) = failing.join().unwrap();
        assert!(
            answered < Duration::from_secs(2) && answered < took,
            "the API waited for the joiner's connect: {answered:?} (the join took {took:?})"
        );
        assert_eq!(status, 500, "{b}");
        assert!(
            b["error"]
                .as_str()
                .unwrap()
                .contains("cannot connect \"Spare1\""),
            "{b}"
        );
    });
    // The lineup as it was: Spare1 still a standby rover (the same refusal again, not
    // "already in the convoy"), the tail still Follower2; no records of it, never
    // commanded; and every follower drove on.
    let (status, b) = serve.call("POST", "/convoys/lf/join", Some(json!({"rover": "Spare1"})));
    assert_eq!(status, 500, "{b}");
    assert!(rows(&out, "Spare1").is_empty());
    assert!(!out.join("records/Spare1.csv").exists());
    all_driving(&cmd_log, &["Rover", "Follower2", "Spare2"]);

    // The same through SIGHUP: the file adds Spare1 and a new band; the join fails late,
    // so neither is applied.
    let added = [
        ("Spare2", Some("Leader")),
        ("Rover", Some("Spare2")),
        ("Follower2", Some("Rover")),
        ("Spare1", Some("Follower2")),
    ];
    std::fs::write(
        &cfg,
        convoy_cfg(&added, port, "[band]\ntoo_close = 10.0\ntoo_far = 20.0\n"),
    )
    .unwrap();
    hup(&serve);
    wait_log(
        &serve,
        "reload: the topology could not be applied",
        1,
        Duration::from_secs(15),
    );
    let (status, st) = serve.call("GET", "/convoys/lf", None);
    assert_eq!(status, 200);
    assert_eq!(st["band"]["too_close"], json!(12.0), "{st}");
    all_driving(&cmd_log, &["Rover", "Follower2", "Spare2"]);
    assert!(commands(&cmd_log).iter().all(|c| c.rover != "Spare1"));
    assert!(!serve.log().contains("panicked"), "{}", serve.log());
}
