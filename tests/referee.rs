//! Simulator, daemon and referee as three processes: the referee, watching from outside,
//! agrees with the daemon's own summary within 2 points per follower.
mod common;

use std::process::Stdio;

use common::*;

const FOLLOWERS: usize = 3;

/// Not Unity's 4 Hz: at 4 Hz the Leader's GPS refreshes in step with the daemon's 10 Hz
/// ticks, which then see it at only five fixed phases of its refresh. Which five depends on
/// where the tick grid falls in that run, and it biases the daemon's figure for the first
/// follower by up to 2.6 points (measured against a 10 Hz and a 50 Hz referee, which agreed
/// with each other within 0.9). At 4.1 Hz the ticks sweep every phase and that bias, which
/// is the daemon's and not what this test is about, averages out; see docs/analysis.md.
const LEADER_GPS: &str = "[leader]\ngps_hz = 4.1\n";

fn external_config(sim: &SimProcess, extra: &str) -> String {
    let ports = |n: &str| sim.port(n);
    format!(
        "[simulator]\nmode = \"external\"\ntime_scale = 20\n{LEADER_GPS}{extra}{}",
        chain_rovers(FOLLOWERS, Some(&ports))
    )
}

#[test]
fn referee_agrees_with_the_daemon_within_two_points() {
    let dir = tempfile::tempdir().unwrap();
    let sim_cfg = write(
        dir.path(),
        "sim.toml",
        &format!(
            "[simulator]\nbase_port = 0\ntime_scale = 20\n{LEADER_GPS}[run]\nseed = 4\n{}",
            chain_rovers(FOLLOWERS, None)
        ),
    );
    let sim = SimProcess::start(&sim_cfg, &["--time-scale", "20"]);
    let cfg = write(
        dir.path(),
        "external.toml",
        &external_config(&sim, "[run]\nduration_s = 60\n"),
    );
    let out = dir.path().join("out");
    let verdict_path = dir.path().join("verdict.json");
    let samples_path = dir.path().join("samples.csv");
    // The referee first: its window opens when the daemon's `ready` sets the Leader moving.
    let referee = convoy()
        .arg("referee")
        .arg(&cfg)
        .arg("--out")
        .arg(&verdict_path)
        .arg("--samples")
        .arg(&samples_path)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let run = convoy()
        .arg("run")
        .arg(&cfg)
        .arg("--out")
        .arg(&out)
        .arg("--no-replay")
        .output()
        .unwrap();
    let referee = referee.wait_with_output().unwrap();
    let table = String::from_utf8_lossy(&referee.stdout).to_string();
    assert!(
        run.status.success(),
        "convoy run: {}",
        String::from_utf8_lossy(&run.stderr)
    );
    assert!(
        referee.status.success(),
        "convoy referee: {}\n{table}",
        String::from_utf8_lossy(&referee.stderr)
    );
    assert!(
        table.contains("in band") && table.contains("Follower3"),
        "{table}"
    );
    assert!(
        !out.join("replay.html").exists(),
        "--no-replay wrote a replay"
    );

    let verdict: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&verdict_path).unwrap()).unwrap();
    let samples = verdict["samples"].as_f64().unwrap();
    assert!(
        (samples - 600.0).abs() <= 30.0,
        "the referee took {samples} samples in 60 s at 10 Hz"
    );
    // The raw samples: one row per poll, each at a random instant of its 0.1 s slot, so
    // their phase within the slot spreads over it (a fixed grid would give one phase).
    let (sh, polls) = read_csv(&samples_path);
    assert_eq!(polls.len() as f64, samples);
    for name in ["Leader_x", "Rover_z", "Follower3_x"] {
        col(&sh, name);
    }
    let phases: Vec<f64> = polls
        .iter()
        .map(|r| (r[col(&sh, "time_s")].parse::<f64>().unwrap() * 10.0).fract())
        .collect();
    let mean = phases.iter().sum::<f64>() / phases.len() as f64;
    let sd = (phases.iter().map(|p| (p - mean).powi(2)).sum::<f64>() / phases.len() as f64).sqrt();
    assert!(
        sd > 0.2,
        "poll phases within their slot: sd {sd} (uniform: 0.29)"
    );

    let (h, rows) = read_csv(&out.join("summary.csv"));
    let followers = verdict["followers"].as_array().unwrap();
    assert_eq!(followers.len(), rows.len());
    let mut report = String::new();
    for (row, judged) in rows.iter().zip(followers) {
        let rover = &row[col(&h, "rover")];
        assert_eq!(judged["rover"].as_str(), Some(rover.as_str()));
        assert_eq!(
            judged["leader"].as_str(),
            Some(row[col(&h, "leader")].as_str())
        );
        let daemon: f64 = row[col(&h, "in_band_pct")].parse().unwrap();
        let outside = judged["in_band_pct"].as_f64().unwrap();
        report.push_str(&format!(
            "{rover}: daemon {daemon:.1} %, referee {outside:.1} %\n"
        ));
        let min_d: f64 = row[col(&h, "min_distance")].parse().unwrap();
        let min_r = judged["min_distance_to_leader"].as_f64().unwrap();
        // The daemon measures to the leader's pose on the board, which can be a few ticks
        // old when a thread was held up (wall ms at time scale 20): the leader travels at
        // most its top speed (4.2 units/s) meanwhile. A unit, or that much more.
        let age_max_s: f64 = row[col(&h, "leader_pose_age_max_ms")]
            .parse::<f64>()
            .unwrap()
            / 1000.0
            * 20.0;
        let tolerance = 1.0_f64.max(0.5 + 4.2 * age_max_s);
        assert!(
            (min_d - min_r).abs() < tolerance,
            "{rover}: min distance daemon {min_d}, referee {min_r} (tolerance {tolerance:.2}, leader pose up to {age_max_s:.3} s old)"
        );
    }
    println!("{report}");
    // The simulator counts contacts, and this chain keeps its distance: none.
    let contacts = verdict["contacts"].as_array().unwrap();
    assert_eq!(contacts.len(), FOLLOWERS + 1);
    assert!(contacts.iter().all(|c| c["contacts"].as_u64() == Some(0)));
    for (row, judged) in rows.iter().zip(followers) {
        let daemon: f64 = row[col(&h, "in_band_pct")].parse().unwrap();
        let outside = judged["in_band_pct"].as_f64().unwrap();
        assert!(
            (daemon - outside).abs() <= 2.0,
            "in-band shares disagree by more than 2 points:\n{report}"
        );
    }
    // Regression: Supervisors used to read the previous tick's leader pose about half the
    // time (every thread wakes at once), which alone put the daemon up to 5 points above
    // the referee. A pose of the previous tick is at least a period (5 ms here) old; one of
    // this tick is younger, unless the machine stalls the threads (on a machine whose two
    // cores were both busy with other work, 90 % were still younger than 4.1 ms). So a
    // quarter of the poses a period old or more can only be the old bug.
    for r in &rows {
        let rover = &r[col(&h, "rover")];
        let (rh, ticks) = read_csv(&out.join("records").join(format!("{rover}.csv")));
        let ages: Vec<f64> = ticks
            .iter()
            .map(|t| t[col(&rh, "leader_pose_age_ms")].parse().unwrap())
            .collect();
        let old = ages.iter().filter(|&&a| a >= 5.0).count() as f64 / ages.len() as f64;
        assert!(
            old < 0.25,
            "{rover}: {:.0} % of leader poses a period old or more",
            old * 100.0
        );
    }
}

/// A chain told to keep 1.75 units, without the safety filter, runs into itself: the referee reads the simulator's
/// contact counts, which a daemon driving an external simulator in real time does not ask
/// for (it cannot tell ours from Unity): its records leave the column empty.
#[test]
fn referee_reports_the_simulators_contacts() {
    let dir = tempfile::tempdir().unwrap();
    let band = "[band]\ntoo_close = 1.0\ntoo_far = 2.5\n";
    let sim_cfg = write(
        dir.path(),
        "sim.toml",
        &format!(
            "[simulator]\nbase_port = 0\ntime_scale = 20\n{LEADER_GPS}{band}[run]\nseed = 4\n{}",
            chain_rovers(FOLLOWERS, None)
        ),
    );
    let sim = SimProcess::start(&sim_cfg, &["--time-scale", "20"]);
    let cfg = write(
        dir.path(),
        "external.toml",
        // Without the safety filter: it would keep them apart.
        &external_config(
            &sim,
            &format!("{band}[safety]\nenabled = false\n[run]\nduration_s = 30\n"),
        ),
    );
    let out = dir.path().join("out");
    let verdict_path = dir.path().join("verdict.json");
    let referee = convoy()
        .arg("referee")
        .arg(&cfg)
        .arg("--out")
        .arg(&verdict_path)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let run = convoy()
        .arg("run")
        .arg(&cfg)
        .arg("--out")
        .arg(&out)
        .arg("--no-replay")
        .output()
        .unwrap();
    let referee = referee.wait_with_output().unwrap();
    let table = String::from_utf8_lossy(&referee.stdout).to_string();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    assert!(
        referee.status.success(),
        "{}",
        String::from_utf8_lossy(&referee.stderr)
    );
    let verdict: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&verdict_path).unwrap()).unwrap();
    let counts: Vec<u64> = verdict["contacts"]
        .as_array()
        .unwrap_or_else(|| panic!("no contact counts: {table}"))
        .iter()
        .map(|c| c["contacts"].as_u64().unwrap())
        .collect();
    assert_eq!(counts.len(), FOLLOWERS + 1);
    assert!(counts.iter().sum::<u64>() > 0, "{table}");
    assert!(table.contains("CONTACTS"), "{table}");
    let (rh, ticks) = read_csv(&out.join("records").join("Rover.csv"));
    assert!(ticks.iter().all(|t| t[col(&rh, "contacts")].is_empty()));
}

#[test]
fn referee_refuses_bad_input_with_exit_two() {
    let dir = tempfile::tempdir().unwrap();
    let ephemeral = write(
        dir.path(),
        "embedded.toml",
        &format!("[simulator]\nbase_port = 0\n{}", chain_rovers(1, None)),
    );
    let o = convoy().arg("referee").arg(&ephemeral).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("port 0"), "{err}");
    let o = convoy()
        .args(["referee", "config/pair.toml", "--rate", "0"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--rate 0"));
    let o = convoy()
        .args(["referee", "/nonexistent.toml"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
}
