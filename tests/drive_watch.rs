//! A human at the wheel, watched: `convoy drive Human` in tmux drives a rover of `convoy sim`
//! into the path of a convoy that `convoy run` drives over TCP with `[watch] rovers =
//! ["Human"]`; the follower that comes up to it avoids it (its `avoid` column) and nobody
//! touches anybody (summary.csv's `contacts`).
mod common;

use std::io::{BufRead, BufReader, Write};
use std::net::TcpStream;
use std::process::Stdio;
use std::time::{Duration, Instant};

use common::tmux::Tmux;
use common::*;
use convoy::wire::Reply;

/// Simulated seconds per wall second, for the simulator and the daemon alike.
const TIME_SCALE: f64 = 3.0;
/// Where the human's rover waits beside the convoy's line (x = 1, heading +z), and the
/// line's z it is driven onto.
const HUMAN_X: f64 = 4.5;
const CROSS_Z: f64 = 32.0;

/// One client of the simulator of the test's own, asking GPS fixes.
struct Gps {
    stream: TcpStream,
    reader: BufReader<TcpStream>,
}

impl Gps {
    fn connect(addr: &str) -> Gps {
        let stream = TcpStream::connect(addr).unwrap();
        stream
            .set_read_timeout(Some(Duration::from_secs(5)))
            .unwrap();
        let reader = BufReader::new(stream.try_clone().unwrap());
        Gps { stream, reader }
    }

    fn of(&mut self, rover: &str) -> (f64, f64) {
        self.stream
            .write_all(format!("{rover},GPS()\n").as_bytes())
            .unwrap();
        let mut line = String::new();
        self.reader.read_line(&mut line).unwrap();
        let r = Reply::parse(&line).unwrap_or_else(|e| panic!("{line:?}: {e}"));
        (r.values[0], r.values[1])
    }

    /// Polls `rover` until `ok` holds of its fix, or panics after `within`.
    fn wait(&mut self, rover: &str, within: Duration, ok: impl Fn((f64, f64)) -> bool) {
        let start = Instant::now();
        loop {
            let p = self.of(rover);
            if ok(p) {
                return;
            }
            assert!(
                start.elapsed() < within,
                "{rover} at {p:?}: never got there"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

#[test]
fn the_follower_avoids_a_rover_a_human_drives_into_its_path() {
    let dir = tempfile::tempdir().unwrap();
    let ports = free_ports(3);
    // The simulator's world: a Leader driving straight up x = 1 at 2 u/s, its follower,
    // and the human's rover parked beside the line facing it (standby: nobody drives it).
    let world = format!(
        "[simulator]\nmode = \"external\"\ntime_scale = {TIME_SCALE}\n\
         [scenario]\n[[scenario.segment]]\nspeed = 2.0\nturn_rate_dps = 0.0\nduration_s = 100.0\n"
    );
    let convoy_rovers = format!(
        "[[rover]]\nname = \"Leader\"\nport = {}\n[[rover]]\nname = \"Rover\"\nfollows = \"Leader\"\nport = {}\n",
        ports[0], ports[1]
    );
    let sim_cfg = write(
        dir.path(),
        "sim.toml",
        &format!(
            "{world}{convoy_rovers}[[rover]]\nname = \"Human\"\nstandby = true\nport = {}\nstart = [{HUMAN_X}, {CROSS_Z}, 270]\n",
            ports[2]
        ),
    );
    let sim = SimProcess::start_with_stderr(&sim_cfg, &[], Stdio::null());
    let mut gps = Gps::connect(&sim.addrs["Human"]);
    assert_eq!(gps.of("Human"), (HUMAN_X, CROSS_Z));

    // The daemon knows only its convoy, and watches the human's rover by name.
    let run_cfg = write(
        dir.path(),
        "run.toml",
        &format!("{world}[run]\nduration_s = 30\n{convoy_rovers}[watch]\nrovers = [\"Human\"]\n"),
    );
    let out = dir.path().join("out");
    let log = dir.path().join("run.log");
    let mut daemon = spawn_run_logged(&run_cfg, &out, &log);

    let tmux = Tmux::start(
        "drive-watch",
        100,
        12,
        &format!(
            "RUST_LOG=warn {} drive Human {}",
            env!("CARGO_BIN_EXE_convoy"),
            sim_cfg.display()
        ),
    );
    tmux.wait_for_text("convoy drive: Human", Duration::from_secs(10));

    // Once the Leader is past, the human drives onto the line between it and Rover and
    // stops there, square in Rover's path.
    gps.wait("Leader", Duration::from_secs(20), |(_, z)| {
        z > CROSS_Z + 3.0
    });
    tmux.keys(&["Up"; 8]);
    gps.wait("Human", Duration::from_secs(10), |(x, _)| x < 1.6);
    tmux.keys(&["Space"]);
    tmux.wait_for_text("power L 0 R 0", Duration::from_secs(5));
    let (_, rover_z) = gps.of("Rover");
    let (human_x, _) = gps.of("Human");
    assert!(
        rover_z < CROSS_Z - 3.0,
        "Rover (z = {rover_z}) was already past when the human stood in its path"
    );
    assert!((human_x - 1.0).abs() < 1.5, "Human at x = {human_x}");

    let status = wait_exit(&mut daemon, Duration::from_secs(60));
    let run_log = std::fs::read_to_string(&log).unwrap_or_default();
    assert!(status.success(), "{status:?}\n{run_log}");
    tmux.keys(&["q"]);
    tmux.wait_gone(Duration::from_secs(5));

    let (h, rows) = read_csv(&out.join("records/Rover.csv"));
    let (a, z) = (col(&h, "avoid"), col(&h, "follower_world_cs_z"));
    let avoiding = rows.iter().filter(|r| r[a] != "none").count();
    assert!(
        avoiding > 0,
        "Rover never avoided the human's rover\n{run_log}"
    );
    // And it went round, rather than standing behind it for good.
    let passed = rows
        .iter()
        .any(|r| r[z].parse::<f64>().unwrap() > CROSS_Z + 3.0);
    assert!(passed, "Rover never got past the human's rover\n{run_log}");
    let (sh, srows) = read_csv(&out.join("summary.csv"));
    let contacts: u64 = srows[0][col(&sh, "contacts")].parse().unwrap();
    assert_eq!(contacts, 0, "Rover touched the human's rover\n{run_log}");
    eprintln!("Rover: {avoiding} ticks avoiding, then past the human's rover, 0 contacts");
    // The replay has the human's rover where the daemon saw it.
    let scene = convoy::record::scene::SceneFile::read(&out)
        .unwrap()
        .unwrap();
    assert_eq!(scene.watched[0].name, "Human");
    assert!(scene.watched[0].x.iter().any(|&x| x < 1.6));
}
