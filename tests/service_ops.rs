//! `convoy serve` as an operator lives with it, over real sockets and processes: `ctl set`
//! (validated as the config is, taken at the next tick: seen in the records), the service's
//! one metrics endpoint (every series labelled `convoy`, the e-stop latch as a gauge),
//! `ctl status --watch` at a real terminal (tmux) and into a pipe.
mod common;

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::{Duration, Instant};

use common::serve::Serve;
use common::tmux::Tmux;
use common::*;
use serde_json::Value;

fn embedded(dir: &Path, name: &str, followers: usize) -> PathBuf {
    write(
        dir,
        name,
        &format!(
            "[simulator]\nbase_port = 0\n[band]\ntoo_close = 12\ntoo_far = 15\n{}",
            chain_rovers(followers, None)
        ),
    )
}

/// The value of the sample line `series VALUE`.
fn sample(text: &str, series: &str) -> Option<f64> {
    text.lines()
        .find_map(|l| l.strip_prefix(series)?.strip_prefix(' ')?.parse().ok())
}

#[test]
fn set_changes_the_band_and_gains_at_the_next_tick_and_refuses_as_the_config_does() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let cfg = embedded(d, "yard.toml", 2);
    let serve = Serve::start(d, &[]);
    let (rc, out, err) = serve.ctl(&["start", cfg.to_str().unwrap()]);
    assert_eq!(rc, 0, "{out}{err}");

    // Refused: each exit 2 with the key and value named, in the config's own words.
    for (args, says) in [
        (
            &["band.too_close=20"][..],
            "yard: band.too_close = 20: must be less than band.too_far (15)",
        ),
        (
            &["too_far=-1"],
            "yard: band.too_far = -1: must be a finite number greater than 0",
        ),
        (
            &["period_ms=50"],
            "yard: control.period_ms = 50: the period cannot change while the convoy runs",
        ),
        (&["k_nope=1"], "control.predictive.k_nope: unknown key"),
        (&["k_e"], "yard: \"k_e\": not KEY=VALUE"),
    ] {
        let mut a = vec!["set", "yard"];
        a.extend_from_slice(args);
        let (rc, out, err) = serve.ctl(&a);
        assert_eq!(rc, 2, "{args:?}: {out}{err}");
        assert!(err.contains(says), "{args:?}: {err}");
    }
    let (rc, _, err) = serve.ctl(&["set", "ghost", "too_far=16"]);
    assert_eq!(rc, 2);
    assert!(err.contains("no convoy named \"ghost\""), "{err}");

    let (rc, out, err) = serve.ctl(&[
        "set",
        "yard",
        "band.too_far=16.5",
        "too_close=11",
        "k_e=0.45",
    ]);
    assert_eq!(rc, 0, "{out}{err}");
    assert!(
        out.contains("band.too_far = 16.5")
            && out.contains("band.too_close = 11")
            && out.contains("control.predictive.k_e = 0.45"),
        "{out}"
    );
    let (_, out, _) = serve.ctl(&["status", "yard"]);
    assert!(out.contains("band 11.0..16.5"), "{out}");
    // A few ticks with the new band, then stop: every record after the change has it.
    std::thread::sleep(Duration::from_millis(600));
    let (rc, out, err) = serve.ctl(&["stop", "yard"]);
    assert_eq!(rc, 0, "{out}{err}");
    for rover in ["Rover", "Follower2"] {
        let (h, rows) = read_csv(&d.join("out/yard/records").join(format!("{rover}.csv")));
        let (far, close) = (
            col(&h, "max_follower_distance"),
            col(&h, "min_follower_distance"),
        );
        let bands: Vec<(&str, &str)> = rows
            .iter()
            .map(|r| (r[close].as_str(), r[far].as_str()))
            .collect();
        let first_new = bands
            .iter()
            .position(|b| *b == ("11.0", "16.5"))
            .unwrap_or_else(|| {
                panic!("{rover}: the new band never reached the records: {bands:?}")
            });
        assert!(first_new > 0, "{rover}: no tick before the set");
        assert!(
            bands[..first_new].iter().all(|b| *b == ("12.0", "15.0")),
            "{rover}: {bands:?}"
        );
        assert!(
            bands[first_new..].iter().all(|b| *b == ("11.0", "16.5")),
            "{rover}: {bands:?}"
        );
        assert!(
            rows.len() - first_new >= 3,
            "{rover}: {} ticks after the set",
            rows.len() - first_new
        );
    }
    assert!(
        std::fs::read_to_string(&serve.log)
            .unwrap()
            .contains("set: taken at the next tick"),
        "no log of the set"
    );
}

#[test]
fn one_metrics_endpoint_labels_every_series_with_its_convoy_and_shows_the_latch() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let serve = Serve::start(d, &["--metrics-addr", "127.0.0.1:0"]);
    for (file, followers) in [("east.toml", 1), ("west.toml", 2)] {
        let cfg = embedded(d, file, followers);
        let (rc, out, err) = serve.ctl(&["start", cfg.to_str().unwrap()]);
        assert_eq!(rc, 0, "{out}{err}");
    }
    let (rc, _, err) = serve.ctl(&["estop", "west"]);
    assert_eq!(rc, 0, "{err}");

    let text = serve.scrape("/metrics");
    assert_eq!(sample(&text, "convoy_convoys"), Some(2.0), "{text}");
    assert_eq!(
        sample(&text, "convoy_estop_latched{convoy=\"east\"}"),
        Some(0.0),
        "{text}"
    );
    assert_eq!(
        sample(&text, "convoy_estop_latched{convoy=\"west\"}"),
        Some(1.0),
        "{text}"
    );
    assert_eq!(
        sample(&text, "convoy_state{convoy=\"east\",state=\"running\"}"),
        Some(1.0),
        "{text}"
    );
    assert_eq!(
        sample(&text, "convoy_state{convoy=\"east\",state=\"failed\"}"),
        Some(0.0),
        "{text}"
    );
    assert_eq!(
        sample(&text, "convoy_followers{convoy=\"west\"}"),
        Some(2.0),
        "{text}"
    );
    let commands = sample(
        &text,
        "convoy_follower_commands_total{convoy=\"west\",rover=\"Follower2\",leader=\"Rover\"}",
    );
    assert!(commands.is_some_and(|c| c > 0.0), "{text}");
    // Every sample but the service's own count carries a convoy; each family declared once.
    for line in text.lines().filter(|l| !l.starts_with('#')) {
        assert!(
            line.starts_with("convoy_convoys ") || line.contains("convoy=\""),
            "no convoy label: {line}"
        );
    }
    for family in [
        "convoy_follower_distance",
        "convoy_estop_latched",
        "convoy_run_seconds",
    ] {
        assert_eq!(
            text.matches(&format!("# TYPE {family} ")).count(),
            1,
            "{family} declared more than once:\n{text}"
        );
    }

    let status: Value = serde_json::from_str(&serve.scrape("/status")).unwrap();
    let convoys = status["convoys"].as_array().unwrap();
    let names: Vec<(&str, bool)> = convoys
        .iter()
        .map(|c| (c["name"].as_str().unwrap(), c["estop"].as_bool().unwrap()))
        .collect();
    assert_eq!(names, [("east", false), ("west", true)]);
    assert_eq!(convoys[1]["live"]["followers"][1]["rover"], "Follower2");

    // Released, the gauge says so at the next scrape; a stopped convoy leaves the page.
    serve.ctl(&["release", "west"]);
    serve.ctl(&["stop", "east"]);
    let text = serve.scrape("/metrics");
    assert_eq!(
        sample(&text, "convoy_estop_latched{convoy=\"west\"}"),
        Some(0.0),
        "{text}"
    );
    assert!(!text.contains("convoy=\"east\""), "{text}");
}

#[test]
fn a_metrics_address_off_loopback_is_refused_at_start() {
    let dir = tempfile::tempdir().unwrap();
    let o = convoy()
        .args(["serve", "--socket"])
        .arg(dir.path().join("s.sock"))
        .args(["--metrics-addr", "0.0.0.0:9464"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "{o:?}");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("--metrics-addr = \"0.0.0.0:9464\": must be a loopback address"),
        "{err}"
    );
}

/// `running 3.0 s` on a status screen: the convoy's elapsed time.
fn elapsed_on(screen: &str) -> Option<f64> {
    screen
        .split("running ")
        .nth(1)?
        .split(' ')
        .next()?
        .parse()
        .ok()
}

#[test]
fn status_watch_redraws_each_second_at_a_terminal_and_prints_lines_into_a_pipe() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let cfg = embedded(d, "yard.toml", 2);
    let serve = Serve::start(d, &[]);
    let (rc, out, err) = serve.ctl(&["start", cfg.to_str().unwrap()]);
    assert_eq!(rc, 0, "{out}{err}");

    let cmd = format!(
        "RUST_LOG=warn {} ctl --socket {} status yard --watch",
        env!("CARGO_BIN_EXE_convoy"),
        serve.socket.display()
    );
    let tmux = Tmux::start("watch", 100, 14, &cmd);
    let first = tmux.wait_for(
        |s| s.contains("yard: running") && s.contains("Follower2") && elapsed_on(s).is_some(),
        "the status view",
        Duration::from_secs(10),
    );
    let t0 = elapsed_on(&first).unwrap();
    // Redrawn in place: a later elapsed time on the same screen, the table once.
    let later = tmux.wait_for(
        |s| elapsed_on(s).is_some_and(|t| t >= t0 + 0.9),
        "a redraw",
        Duration::from_secs(5),
    );
    assert_eq!(later.matches("yard: running").count(), 1, "{later}");
    assert!(later.contains("q quits"), "{later}");
    // An e-stop shows on the next redraw.
    serve.ctl(&["estop", "yard"]);
    tmux.wait_for(
        |s| s.contains("e-stop ON"),
        "the e-stop",
        Duration::from_secs(5),
    );
    tmux.keys(&["q"]);
    tmux.wait_gone(Duration::from_secs(5));

    // Into a pipe: one line a second, each with the time and every follower (and whom it
    // follows).
    let mut child = convoy()
        .arg("ctl")
        .arg("--socket")
        .arg(&serve.socket)
        .args(["status", "yard", "--watch"])
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    let started = Instant::now();
    let got: Vec<String> = (0..3).map(|_| lines.next().unwrap().unwrap()).collect();
    let took = started.elapsed();
    let _ = child.kill();
    let _ = child.wait();
    for l in &got {
        assert!(
            l.starts_with("yard running estop=on t=")
                && l.contains(" Rover>Leader=")
                && l.contains(" Follower2>Rover="),
            "{l}"
        );
    }
    assert!(
        (Duration::from_millis(1800)..Duration::from_millis(4000)).contains(&took),
        "three lines in {took:?}: not one a second"
    );
    // A convoy that is gone ends the watch with the daemon's refusal, exit 2.
    serve.ctl(&["stop", "yard"]);
    let o = convoy()
        .arg("ctl")
        .arg("--socket")
        .arg(&serve.socket)
        .args(["status", "yard", "--watch"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "{o:?}");
}

#[test]
fn a_served_convoy_at_time_scale_20_rotates_its_records_and_keeps_the_newest() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let cfg = write(
        d,
        "long.toml",
        &format!(
            "[simulator]\nbase_port = 0\ntime_scale = 20\n[records]\nmax_mb = 0.02\nkeep = 2\n{}",
            chain_rovers(2, None)
        ),
    );
    let serve = Serve::start(d, &[]);
    let (rc, out, err) = serve.ctl(&["start", cfg.to_str().unwrap()]);
    assert_eq!(rc, 0, "{out}{err}");
    let records = d.join("out/long/records");
    let gz = |rover: &str| -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(&records)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
            .filter(|n| n.starts_with(&format!("{rover}.")) && n.ends_with(".csv.gz"))
            .collect();
        v.sort();
        v
    };
    // At 20x a follower writes 200 rows of about 450 bytes a wall second: a 20 kB file
    // rotates several times a second; the oldest rotations are pruned.
    let start = Instant::now();
    let rotated_four = || {
        gz("Follower2")
            .last()
            .is_some_and(|n| n.as_str() >= "Follower2.000004.csv.gz")
    };
    while !rotated_four() {
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "rotations: {:?}",
            gz("Follower2")
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    let (rc, out, err) = serve.ctl(&["stop", "long"]);
    assert_eq!(rc, 0, "{out}{err}");
    for rover in ["Rover", "Follower2"] {
        let kept = gz(rover);
        assert_eq!(kept.len(), 2, "{rover}: {kept:?}");
        assert!(records.join(format!("{rover}.csv")).exists());
    }
    assert!(d.join("out/long/summary.csv").exists());
}

#[test]
fn the_config_given_to_serve_can_name_the_metrics_address() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let cfg = write(
        d,
        "depot.toml",
        &format!(
            "[simulator]\nbase_port = 0\n[daemon]\nmetrics_addr = \"127.0.0.1:0\"\n{}",
            chain_rovers(1, None)
        ),
    );
    let serve = Serve::start_with(d, &[cfg.to_str().unwrap()], true);
    // The service's endpoint, with the config's convoy under it (which has none of its own).
    let text = serve.scrape("/metrics");
    assert_eq!(
        sample(&text, "convoy_followers{convoy=\"depot\"}"),
        Some(1.0),
        "{text}"
    );
}
