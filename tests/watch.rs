//! `[watch]` with real processes: `convoy run` over TCP against `convoy sim`, whose scripted
//! `[[intruder]]` crosses the convoy's path at right angles in front of the last follower.
//! Watched (the default for the config's intruders), every follower's filter sees it and the
//! follower avoids it without contact; not watched (`[watch] intruders = false`), the
//! follower drives into it. And a watched name the simulator does not know is logged once,
//! never fatal.
mod common;

use std::path::Path;

use common::*;

/// The Leader drives straight up +z at 3 u/s (a scenario, so both runs see the same
/// Leader); the intruder stands at (31, 40) until 13 s, then drives west across x = 1 at
/// z = 40, where Follower2 comes by about 24 s in. Lockstep: both runs are deterministic,
/// so the difference is the watcher's and nothing else's.
const WORLD: &str = "[run]\nduration_s = 30\n\
    [scenario]\n[[scenario.segment]]\nspeed = 3.0\nturn_rate_dps = 0.0\nduration_s = 100.0\n\
    [[intruder]]\nname = \"Crosser\"\nx = 31\nz = 40\nheading_deg = 270\nspeed = 3\nstart_s = 13\n";

/// What one run left: per follower, contacts (summary.csv) and ticks the filter was active
/// on (the records' `avoid` column).
struct Outcome {
    contacts: Vec<(String, u64)>,
    avoiding: Vec<(String, usize)>,
    stderr: String,
}

impl Outcome {
    fn of(&self, rover: &str) -> (u64, usize) {
        let c = self.contacts.iter().find(|(r, _)| r == rover).unwrap().1;
        let a = self.avoiding.iter().find(|(r, _)| r == rover).unwrap().1;
        (c, a)
    }
}

/// Starts `convoy sim` on the world, runs `convoy run` against it over TCP with `watch`
/// (the daemon's `[watch]` section) and reads what the run wrote.
fn run(dir: &Path, name: &str, watch: &str) -> Outcome {
    let sim_cfg = write(
        dir,
        &format!("{name}-sim.toml"),
        &format!(
            "[simulator]\nbase_port = 0\nlockstep = true\n{WORLD}{}",
            chain_rovers(2, None)
        ),
    );
    let sim = SimProcess::start(&sim_cfg, &[]);
    let port = |n: &str| sim.port(n);
    let run_cfg = write(
        dir,
        &format!("{name}.toml"),
        &format!(
            "[simulator]\nmode = \"external\"\nlockstep = true\n{WORLD}{}[watch]\n{watch}\n",
            chain_rovers(2, Some(&port))
        ),
    );
    let out = dir.join(name);
    let o = convoy()
        .arg("run")
        .arg(&run_cfg)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr).to_string();
    assert!(o.status.success(), "{name}: {o:?}\n{stderr}");
    let (h, rows) = read_csv(&out.join("summary.csv"));
    let contacts = rows
        .iter()
        .map(|r| {
            (
                r[col(&h, "rover")].clone(),
                r[col(&h, "contacts")].parse().unwrap(),
            )
        })
        .collect();
    let avoiding = ["Rover", "Follower2"]
        .iter()
        .map(|&rover| {
            let (h, rows) = read_csv(&out.join("records").join(format!("{rover}.csv")));
            let a = col(&h, "avoid");
            (
                rover.to_string(),
                rows.iter().filter(|r| r[a] != "none").count(),
            )
        })
        .collect();
    Outcome {
        contacts,
        avoiding,
        stderr,
    }
}

#[test]
fn a_watched_intruder_is_avoided_and_an_unwatched_one_is_hit() {
    let dir = tempfile::tempdir().unwrap();
    let blind = run(dir.path(), "blind", "intruders = false");
    let seen = run(dir.path(), "seen", "");
    // Not watched: nothing makes the filter act, and the intruder runs into Follower2.
    let (blind_contacts, blind_avoid) = blind.of("Follower2");
    assert!(
        blind_contacts > 0 && blind_avoid == 0,
        "unwatched: {blind_contacts} contacts, {blind_avoid} avoiding ticks"
    );
    // Watched: the filter steers Follower2 clear, and nobody touches anything.
    let (seen_contacts, seen_avoid) = seen.of("Follower2");
    assert!(
        seen_avoid > 0,
        "watched: Follower2 never avoided: {}",
        seen.stderr
    );
    assert_eq!(
        seen.contacts.iter().map(|c| c.1).sum::<u64>(),
        0,
        "watched: {:?}",
        seen.contacts
    );
    eprintln!(
        "Follower2: unwatched {blind_contacts} contacts, {blind_avoid} avoiding ticks; \
         watched {seen_contacts} contacts, {seen_avoid} avoiding ticks"
    );
    // The replay has where the daemon saw it: scene.json's `watched` track, moving west.
    let scene = convoy::record::scene::SceneFile::read(&dir.path().join("seen"))
        .unwrap()
        .unwrap();
    let track = &scene.watched[0];
    assert_eq!(track.name, "Crosser");
    assert!(track.t.len() > 200, "{} fixes", track.t.len());
    assert_eq!(track.x[0], 31.0);
    assert!(*track.x.last().unwrap() < -10.0, "{:?}", track.x.last());
    // Unwatched, no track.
    let blind_scene = convoy::record::scene::SceneFile::read(&dir.path().join("blind"))
        .unwrap()
        .unwrap();
    assert!(blind_scene.watched.is_empty());
}

#[test]
fn a_watched_rover_the_simulator_does_not_know_is_logged_once_and_not_fatal() {
    let dir = tempfile::tempdir().unwrap();
    let sim_cfg = write(
        dir.path(),
        "sim.toml",
        &format!(
            "[simulator]\nbase_port = 0\nlockstep = true\n{}",
            chain_rovers(1, None)
        ),
    );
    // Its log has a line for every request for Ghost it cannot answer.
    let sim = SimProcess::start_with_stderr(&sim_cfg, &[], std::process::Stdio::null());
    let port = |n: &str| sim.port(n);
    // Each attempt at Ghost waits out the link's timeout (it gets no reply): 100 ms, one
    // attempt a simulated second.
    let run_cfg = write(
        dir.path(),
        "run.toml",
        &format!(
            "[simulator]\nmode = \"external\"\nlockstep = true\n[daemon]\nio_timeout_ms = 100\n\
             [run]\nduration_s = 4\n{}[watch]\nrovers = [\"Ghost\"]\n",
            chain_rovers(1, Some(&port))
        ),
    );
    let check = convoy().arg("check").arg(&run_cfg).output().unwrap();
    let described = String::from_utf8_lossy(&check.stdout);
    assert!(
        described.contains("watch: Ghost (every filter keeps clear of them; forgotten 2000 ms"),
        "{described}"
    );
    let out = dir.path().join("out");
    let o = convoy()
        .arg("run")
        .arg(&run_cfg)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{o:?}\n{stderr}");
    let warned = stderr
        .lines()
        .filter(|l| l.contains("no fix of a watched rover") && l.contains("Ghost"))
        .count();
    assert_eq!(warned, 1, "{stderr}");
    // The convoy drove all the same.
    let (h, rows) = read_csv(&out.join("summary.csv"));
    assert_eq!(rows.len(), 1);
    assert_eq!(rows[0][col(&h, "ticks")], "40", "{rows:?}");
}

#[test]
fn a_convoy_of_convoy_serve_watches_its_intruders_too() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // The same world in real time (time scale 3) on the convoy's embedded simulator, with
    // its intruder watched by default. Real time on a loaded machine acts on poses and
    // sends commands up to a tick late (load 19 on 2 cores: one contact in three runs at
    // the default 1.0, before watched poses were carried over their age): the filter
    // keeps 2 units here.
    let cfg = write(
        d,
        "served.toml",
        &format!(
            "[simulator]\nbase_port = 0\ntime_scale = 3\n{WORLD}{}[safety]\nmin_separation = 2.0\n",
            chain_rovers(2, None)
        ),
    );
    let serve = common::serve::Serve::start(d, &[]);
    let (status, body) = serve.call(
        "POST",
        "/convoys",
        Some(serde_json::json!({"config": cfg, "name": "served"})),
    );
    assert!(status < 300, "{status}: {body}");
    // A served convoy runs until stopped: stopped once 30 simulated s have passed, well
    // after the crossing (about 24 s).
    let start = std::time::Instant::now();
    loop {
        let (_, c) = serve.call("GET", "/convoys/served", None);
        assert_eq!(c["state"], "running", "{c}\n{}", serve.log());
        if c["live"]["elapsed_s"].as_f64().unwrap_or(0.0) * 3.0 > 30.0 {
            break;
        }
        assert!(
            start.elapsed() < std::time::Duration::from_secs(30),
            "still {c}"
        );
        std::thread::sleep(std::time::Duration::from_millis(200));
    }
    let (status, body) = serve.call("DELETE", "/convoys/served", None);
    assert!(status < 300, "{status}: {body}");
    // Gone from the list once it has stopped and written its summary.
    loop {
        let (status, c) = serve.call("GET", "/convoys/served", None);
        if status == 404 || c["state"] == "ended" {
            break;
        }
        assert!(
            start.elapsed() < std::time::Duration::from_secs(40),
            "never ended: {c}"
        );
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    let out = d.join("out").join("served");
    let (h, rows) = read_csv(&out.join("records/Follower2.csv"));
    let a = col(&h, "avoid");
    let avoiding = rows.iter().filter(|r| r[a] != "none").count();
    assert!(avoiding > 0, "Follower2 never avoided the intruder");
    let (h, rows) = read_csv(&out.join("summary.csv"));
    let contacts: u64 = rows
        .iter()
        .map(|r| r[col(&h, "contacts")].parse::<u64>().unwrap())
        .sum();
    assert_eq!(contacts, 0, "{rows:?}");
}
