//! `convoy drive` at a real terminal: tmux runs it against a real `convoy sim`, the test
//! types arrow keys with send-keys and reads the screen with capture-pane.
mod common;

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use common::tmux::Tmux;
use common::{chain_rovers, commands, free_ports, wait_for_commands, write, Cmd, SimProcess};

fn last_of(log: &Path, rover: &str) -> Option<Cmd> {
    commands(log).into_iter().rev().find(|c| c.rover == rover)
}

/// A `convoy sim` (a Leader and Rover, real time, its command log in `dir`) and `convoy
/// drive Rover` at a tmux terminal named `session`, its screen up: the simulator, the
/// config, the command log and the terminal.
fn drive_rover(dir: &Path, session: &'static str) -> (SimProcess, PathBuf, PathBuf, Tmux) {
    let ports = free_ports(2);
    let port = |n: &str| if n == "Leader" { ports[0] } else { ports[1] };
    let cfg = write(
        dir,
        "drive.toml",
        &format!(
            "[simulator]\nmode = \"external\"\ntime_scale = 1\n{}",
            chain_rovers(1, Some(&port))
        ),
    );
    let log = dir.join("commands.csv");
    let sim = SimProcess::start(&cfg, &["--command-log", log.to_str().unwrap()]);
    let cmd = format!(
        "RUST_LOG=warn {} drive Rover {}",
        env!("CARGO_BIN_EXE_convoy"),
        cfg.display()
    );
    let tmux = Tmux::start(session, 100, 12, &cmd);
    tmux.wait_for_text("convoy drive: Rover", Duration::from_secs(10));
    (sim, cfg, log, tmux)
}

#[test]
fn arrow_keys_drive_the_rover_and_q_leaves_it_stopped() {
    let dir = tempfile::tempdir().unwrap();
    let (_sim, _cfg, log, tmux) = drive_rover(dir.path(), "drive");

    // Five presses of Up: forward power 50 on both wheels.
    tmux.keys(&["Up", "Up", "Up", "Up", "Up"]);
    wait_for_commands(&log, Duration::from_secs(5), |c| {
        c.iter()
            .any(|c| c.rover == "Rover" && c.left == 50.0 && c.right == 50.0)
    });
    tmux.wait_for_text("power L 50 R 50", Duration::from_secs(5));

    // Two presses of Right: the left wheel faster, the rover turns clockwise.
    tmux.keys(&["Right", "Right"]);
    let screen = tmux.wait_for_text("power L 60 R 40", Duration::from_secs(5));
    assert!(screen.contains("nearest rover: Leader at"), "{screen}");

    // It moves: the speed on the screen becomes positive within a few seconds.
    let start = Instant::now();
    let moving = loop {
        let s = tmux.screen();
        let speed = s
            .split("speed ")
            .nth(1)
            .and_then(|t| t.split(' ').next())
            .and_then(|v| v.parse::<f64>().ok());
        if speed.is_some_and(|v| v > 0.5) {
            break s;
        }
        assert!(
            start.elapsed() < Duration::from_secs(8),
            "never moved:\n{s}"
        );
        std::thread::sleep(Duration::from_millis(100));
    };
    let heading_shown = moving.contains(" deg");
    assert!(heading_shown, "{moving}");

    // Space stops, Up again, then q quits and leaves the rover stopped.
    tmux.keys(&["Space"]);
    tmux.wait_for_text("power L 0 R 0", Duration::from_secs(5));
    tmux.keys(&["Up"]);
    tmux.wait_for_text("power L 10 R 10", Duration::from_secs(5));
    tmux.keys(&["q"]);
    tmux.wait_gone(Duration::from_secs(5));
    // The rover was driving at 10 when q came: quitting sent it a stop.
    wait_for_commands(&log, Duration::from_secs(3), |_| {
        last_of(&log, "Rover").is_some_and(|c| c.is_stop())
    });
}

#[test]
fn drive_refuses_an_unknown_rover_and_a_pipe() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = write(
        dir.path(),
        "d.toml",
        &format!(
            "[simulator]\nmode = \"external\"\n{}",
            chain_rovers(
                1,
                Some(&|n: &str| if n == "Leader" { 20998 } else { 20999 })
            )
        ),
    );
    let o = common::convoy()
        .args(["drive", "Nobody"])
        .arg(&cfg)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "{o:?}");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("no rover named \"Nobody\"") && err.contains("Leader, Rover"),
        "{err}"
    );
    // Not a terminal: refused before it connects anywhere.
    let o = common::convoy()
        .args(["drive", "Rover"])
        .arg(&cfg)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "{o:?}");
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("needs a terminal"),
        "{o:?}"
    );
}

/// The processes whose command line holds `marker` (a test's own temporary path).
fn processes_with(marker: &str) -> Vec<u32> {
    let mut found = Vec::new();
    for entry in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let cmdline = std::fs::read(entry.path().join("cmdline")).unwrap_or_default();
        let text = String::from_utf8_lossy(&cmdline).replace('\0', " ");
        if text.contains(" drive ") && text.contains(marker) {
            found.push(pid);
        }
    }
    found
}

/// Its window closed (the tmux server killed: the terminal hangs up) while driving at 30:
/// `convoy drive` ends and the rover's last command is a stop. (crossterm's poll, on a
/// hung-up terminal, read end-of-file forever at full CPU and never returned.)
#[test]
fn a_terminal_that_hangs_up_stops_the_rover_and_ends_drive() {
    let dir = tempfile::tempdir().unwrap();
    let (_sim, cfg, log, tmux) = drive_rover(dir.path(), "drive-hangup");
    tmux.keys(&["Up", "Up", "Up"]);
    tmux.wait_for_text("power L 30 R 30", Duration::from_secs(5));
    let marker = cfg.to_string_lossy().to_string();
    assert!(
        !processes_with(&marker).is_empty(),
        "no drive process found"
    );

    let _ = tmux.run(&["kill-server"]);
    let start = Instant::now();
    while !processes_with(&marker).is_empty() {
        assert!(
            start.elapsed() < Duration::from_secs(3),
            "convoy drive still runs 3 s after its terminal hung up"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    wait_for_commands(&log, Duration::from_secs(3), |_| {
        last_of(&log, "Rover").is_some_and(|c| c.is_stop())
    });
}
