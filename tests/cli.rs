//! Exit codes and messages of the command line: 0 success, 2 bad input, 1 runtime failure.
mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Output;

use common::*;

#[test]
fn shipped_configs_check() {
    for (cfg, law) in [
        ("config/convoy.toml", "law: predictive"),
        ("config/pair.toml", "law: predictive"),
        ("config/seed-pair.toml", "law: seed"),
        ("config/seed-convoy.toml", "law: seed"),
    ] {
        let out = convoy().args(["check", cfg]).output().unwrap();
        assert!(
            out.status.success(),
            "{cfg}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(text.contains("Rover follows Leader"), "{text}");
        assert!(text.contains(law), "{cfg}: {text}");
    }
    let out = convoy()
        .args(["check", "config/convoy.toml"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("Follower4 follows Follower3"), "{text}");
    // The formations (run in tests/formation.rs).
    for (cfg, line) in [
        (
            "config/wedge.toml",
            "Left2 follows Left1 in slot { behind = 13.5, lateral = -6 }",
        ),
        (
            "config/column-of-pairs.toml",
            "Pair2R follows Leader in slot { behind = 27, lateral = 3 }",
        ),
    ] {
        let out = convoy().args(["check", cfg]).output().unwrap();
        assert!(out.status.success(), "{cfg}");
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(text.contains(line), "{cfg}: {text}");
    }
}

/// `run --threading` overrides `[daemon] threading` either way; another value is refused
/// with the two it could be.
#[test]
fn threading_flag_overrides_the_config() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = write(
        dir.path(),
        "t.toml",
        &format!(
            "[simulator]\nbase_port = 0\n[daemon]\nthreading = \"sequential\"\n{}",
            chain_rovers(2, None)
        ),
    );
    for (flag, says) in [
        (None, "threading=Sequential"),
        (Some("threaded"), "threading=Threaded"),
        (Some("sequential"), "threading=Sequential"),
    ] {
        let mut c = convoy();
        c.env("RUST_LOG", "info")
            .arg("run")
            .arg(&cfg)
            .args([
                "--lockstep",
                "--duration",
                "1",
                "--no-replay",
                "--quiet",
                "--out",
            ])
            .arg(dir.path().join("out"));
        if let Some(f) = flag {
            c.args(["--threading", f]);
        }
        let out = c.output().unwrap();
        assert!(out.status.success(), "{flag:?}");
        let log = String::from_utf8_lossy(&out.stderr);
        assert!(log.contains(says), "{flag:?}: {log}");
    }
    let out = convoy()
        .arg("run")
        .arg(&cfg)
        .args(["--threading", "both"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("threaded") && err.contains("sequential"),
        "{err}"
    );
}

#[test]
fn bad_config_exits_two_naming_file_key_and_value() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "bad.toml", "[band]\ntoo_close = 16\n");
    for sub in ["check", "run", "sim"] {
        let out = convoy().arg(sub).arg(&p).output().unwrap();
        assert_eq!(out.status.code(), Some(2), "{sub}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains("bad.toml: band.too_close = 16: must be less than band.too_far (15)"),
            "{sub}: {err}"
        );
    }
}

#[test]
fn missing_file_and_bad_flags_exit_two() {
    let out = convoy()
        .args(["check", "/nonexistent/x.toml"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("/nonexistent/x.toml: cannot read the file")
    );
    let out = convoy()
        .args(["run", "config/pair.toml", "--time-scale", "0"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--time-scale must be > 0, got 0"));
    let out = convoy().args(["run", "--bogus"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn unreachable_simulator_is_a_runtime_failure() {
    let dir = tempfile::tempdir().unwrap();
    // A port nothing listens on, outside the ephemeral range so that no other test's
    // simulator (bound to port 0) can be listening there by the time we connect.
    let port = free_ports(1)[0];
    let p = write(
        dir.path(),
        "ext.toml",
        &format!("[simulator]\nmode = \"external\"\n[[rover]]\nname = \"Leader\"\nport = {port}\n[[rover]]\nname = \"Rover\"\nfollows = \"Leader\"\nport = {}\n", port),
    );
    // Two rovers on one port needs shared_port; this must be a config error first.
    let out = convoy().arg("run").arg(&p).output().unwrap();
    assert_eq!(
        out.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let p = write(
        dir.path(),
        "ext2.toml",
        &format!("[simulator]\nmode = \"external\"\nshared_port = true\nbase_port = {port}\n[convoy]\nfollowers = 1\n"),
    );
    let out = convoy()
        .arg("run")
        .arg(&p)
        .arg("--out")
        .arg(dir.path().join("o"))
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("cannot connect"), "{err}");
    // Refused in external mode: the error says what to start.
    assert!(err.contains("Connection refused"), "{err}");
    assert!(
        err.contains("start the simulator first, `convoy sim CONFIG`"),
        "{err}"
    );
    assert_eq!(err.matches("os error 111").count(), 1, "{err}");
}

/// A pair on ephemeral ports with the predictive law, 2 s long, as a config file in `dir`.
fn pair_config(dir: &Path, name: &str) -> PathBuf {
    write(
        dir,
        name,
        "[simulator]\nbase_port = 0\n[control]\nlaw = \"predictive\"\n[convoy]\nfollowers = 1\n[run]\nduration_s = 2\n",
    )
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).to_string()
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).to_string()
}

#[test]
fn default_paths_work_from_another_directory() {
    let dir = tempfile::tempdir().unwrap();
    // No CONFIG, from a directory with no config/: the shipped one is found in the source tree.
    let out = convoy()
        .arg("check")
        .current_dir(dir.path())
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        stdout(&out).contains("Follower4 follows Follower3"),
        "{}",
        stdout(&out)
    );
    // A scenario by name, next to a config that has no scenarios/ beside it.
    let cfg = pair_config(dir.path(), "mine.toml");
    let out = convoy()
        .arg("eval")
        .arg(&cfg)
        .args(["--scenario", "straight", "--seeds", "1", "--duration", "2"])
        .current_dir(dir.path())
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    // The calibration records default to ../shared/unity-records/master of the source tree.
    let out = convoy()
        .args(["calibrate", "--json"])
        .current_dir(dir.path())
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
}

#[test]
fn unknown_scenario_lists_the_valid_names() {
    let out = convoy()
        .args(["run", "config/pair.toml", "--scenario", "nope"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = stderr(&out);
    for name in [
        "straight",
        "sharp-turns",
        "brake-and-go",
        "zigzag",
        "slalom-slow",
        "sinusoid",
        "emergency-stop",
    ] {
        assert!(err.contains(name), "{err}");
    }
    assert!(!err.contains("os error"), "{err}");
}

#[test]
fn missing_config_prints_the_os_error_once() {
    let out = convoy()
        .args(["check", "/nonexistent/x.toml"])
        .output()
        .unwrap();
    let err = stderr(&out);
    assert_eq!(err.matches("No such file or directory").count(), 1, "{err}");
}

#[test]
fn busy_port_prints_the_os_error_once() {
    // Hold a port, then ask the embedded simulator to listen on it.
    let held = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = held.local_addr().unwrap().port();
    let dir = tempfile::tempdir().unwrap();
    let cfg = write(
        dir.path(),
        "busy.toml",
        &format!(
            "[simulator]\nbase_port = {port}\n[convoy]\nfollowers = 1\n[run]\nduration_s = 1\n"
        ),
    );
    let out = convoy()
        .arg("run")
        .arg(&cfg)
        .arg("--out")
        .arg(dir.path().join("o"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    let err = stderr(&out);
    assert_eq!(err.matches("Address already in use").count(), 1, "{err}");
    assert_eq!(err.matches("os error").count(), 1, "{err}");
    assert!(err.contains(&format!("127.0.0.1:{port}")), "{err}");
    assert!(err.contains("base_port = 0"), "{err}");
    drop(held);
}

#[test]
fn run_prints_its_law_first() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = pair_config(dir.path(), "p.toml");
    let out = convoy()
        .arg("run")
        .arg(&cfg)
        .args(["--lockstep", "--no-replay", "--out"])
        .arg(dir.path().join("o"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
    let first = text.lines().next().unwrap_or_default();
    assert!(first.starts_with("law: predictive (time gap "), "{text}");
    // The same line `check` prints.
    let check = convoy().arg("check").arg(&cfg).output().unwrap();
    assert!(
        stdout(&check).lines().any(|l| l == first),
        "{}",
        stdout(&check)
    );
}

#[test]
fn tune_writes_a_command_line_that_runs() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = pair_config(dir.path(), "p.toml");
    let snippet = dir.path().join("tuned.toml");
    let out = convoy()
        .arg("tune")
        .arg(&cfg)
        .args(["--budget", "2", "--seeds", "1..2", "--holdout", "3..3"])
        .args([
            "--scenarios",
            "none",
            "--quiet",
            "--method",
            "random",
            "--out",
        ])
        .arg(&snippet)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        stdout(&out).contains("higher is better"),
        "{}",
        stdout(&out)
    );
    let text = std::fs::read_to_string(&snippet).unwrap();
    let first = text.lines().next().unwrap();
    let line = first
        .strip_prefix("# convoy ")
        .unwrap_or_else(|| panic!("{text}"));
    assert!(line.contains("--method random"), "{line}");
    // The line as written, run again: the CLI accepts it and finds the same gains.
    let again = convoy()
        .args(line.split_whitespace())
        .arg("--quiet")
        .output()
        .unwrap();
    assert!(again.status.success(), "{line}: {}", stderr(&again));
    let law = |t: &str| {
        t.lines()
            .skip_while(|l| *l != "[control]")
            .collect::<Vec<_>>()
            .join("\n")
    };
    assert_eq!(law(&stdout(&again)), law(&text), "{line}");
    // And the snippet itself is a config `run` accepts.
    let check = convoy().arg("check").arg(&snippet).output().unwrap();
    assert!(check.status.success(), "{}", stderr(&check));
}

#[test]
fn run_followers_reused_out_and_json() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = pair_config(dir.path(), "p.toml");
    let out_dir = dir.path().join("o");
    let run = |extra: &[&str]| {
        convoy()
            .env("RUST_LOG", "info")
            .arg("run")
            .arg(&cfg)
            .args(["--lockstep", "--no-replay", "--out"])
            .arg(&out_dir)
            .args(extra)
            .output()
            .unwrap()
    };
    let three = run(&["--followers", "3"]);
    assert!(three.status.success(), "{}", stderr(&three));
    assert!(out_dir.join("records/Follower3.csv").exists());
    // Reused with one follower: the other two records go, and the log says so.
    let one = run(&["--json"]);
    assert!(one.status.success(), "{}", stderr(&one));
    let names: Vec<String> = std::fs::read_dir(out_dir.join("records"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .collect();
    assert_eq!(names, vec!["Rover.csv".to_string()]);
    let log = stderr(&one);
    assert_eq!(
        log.matches("removed the record of a rover not in this run")
            .count(),
        2,
        "{log}"
    );
    assert!(log.contains("Follower3.csv"), "{log}");
    // --json: one object, with the summary of the one follower.
    let v: serde_json::Value =
        serde_json::from_slice(&one.stdout).unwrap_or_else(|e| panic!("{e}: {}", stdout(&one)));
    assert_eq!(v["followers"].as_array().map(Vec::len), Some(1), "{v}");
    assert_eq!(v["followers"][0]["rover"], "Rover");
    assert_eq!(v["removed_stale_records"].as_array().map(Vec::len), Some(2));
    assert!(v["law"]
        .as_str()
        .unwrap_or_default()
        .starts_with("law: predictive"));
    assert!(
        (v["sim_seconds"].as_f64().unwrap_or(0.0) - 2.0).abs() < 0.2,
        "{v}"
    );
}

#[test]
fn run_refuses_an_out_dir_it_cannot_write_before_starting() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = pair_config(dir.path(), "p.toml");
    let file = write(dir.path(), "plain", "not a directory");
    let out = convoy()
        .arg("run")
        .arg(&cfg)
        .arg("--out")
        .arg(file.join("o"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    let err = stderr(&out);
    assert!(
        err.contains("output directory") && err.contains("cannot write"),
        "{err}"
    );
    // Refused before anything started: no law line, no simulator.
    assert!(stdout(&out).is_empty(), "{}", stdout(&out));
}

#[test]
fn negative_numbers_get_our_message() {
    for (args, message) in [
        (&["--duration", "-5"][..], "--duration must be >= 0, got -5"),
        (&["--time-scale", "-2"], "--time-scale must be > 0, got -2"),
        (&["--followers", "-5"], "must be >= 0, got -5"),
        (&["--seed", "-1"], "must be >= 0, got -1"),
    ] {
        let out = convoy()
            .args(["run", "config/pair.toml"])
            .args(args)
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = stderr(&out);
        assert!(err.contains(message), "{args:?}: {err}");
        assert!(!err.contains("-- -"), "{args:?}: {err}");
    }
    let out = convoy()
        .args(["eval", "config/pair.toml", "--seeds", "-3..4"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("seeds must be >= 0"),
        "{}",
        stderr(&out)
    );
}

#[test]
fn eval_leader_spread_is_checked_and_changes_the_drive() {
    for bad in ["-0.1", "1", "NaN", "1e300"] {
        let out = convoy()
            .args([
                "eval",
                "config/pair.toml",
                "--seeds",
                "1",
                "--leader-spread",
                bad,
            ])
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{bad}");
        assert!(
            stderr(&out).contains("must be at least 0 and less than 1"),
            "{bad}: {}",
            stderr(&out)
        );
    }
    let eval = |extra: &[&str]| -> serde_json::Value {
        let out = convoy()
            .args([
                "eval",
                "config/pair.toml",
                "--seeds",
                "1..4",
                "--duration",
                "20",
            ])
            .args(extra)
            .args(["--json"])
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", stderr(&out));
        serde_json::from_slice(&out.stdout).unwrap()
    };
    let plain = eval(&[]);
    assert!(plain.get("leader_spread").is_none() && plain.get("world").is_none());
    let spread = eval(&["--leader-spread", "0.3"]);
    assert_eq!(spread["leader_spread"], 0.3);
    assert_ne!(plain["followers"], spread["followers"]);
    assert_eq!(spread, eval(&["--leader-spread", "0.3"]));
    let perturbed = eval(&["--perturb"]);
    assert_eq!(perturbed["perturbed"], true);
    assert_eq!(perturbed["world"]["lag_spread"], 0.2);
}

#[test]
fn completions_and_man_page_name_the_subcommands() {
    for shell in ["bash", "zsh", "fish"] {
        let out = convoy().args(["completions", shell]).output().unwrap();
        assert!(out.status.success(), "{shell}: {}", stderr(&out));
        let text = stdout(&out);
        for sub in ["run", "sim", "tune", "calibrate", "referee"] {
            assert!(text.contains(sub), "{shell}: no {sub}");
        }
    }
    let out = convoy().arg("man").output().unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
    assert!(
        text.contains(".TH convoy 1"),
        "{}",
        &text[..200.min(text.len())]
    );
    for page in ["convoy-run", "convoy-tune", "convoy-bench"] {
        assert!(text.contains(&format!(".TH {page}")), "no page {page}");
    }
    assert!(text.contains("\\-\\-duration"), "no --duration in the page");
}

/// The tick labels of one axis of `paths.svg`: (min, max) of the numbers drawn along it.
fn axis_labels(svg: &str) -> ((f64, f64), (f64, f64)) {
    // plotters writes each label as <text x=".." y="..">VALUE</text>; the z labels share
    // one x (the left axis), the x labels one y (the bottom axis).
    let mut by_x: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    let mut by_y: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    for chunk in svg.split("<text ").skip(1) {
        let attr = |name: &str| {
            chunk
                .split(&format!("{name}=\""))
                .nth(1)
                .and_then(|s| s.split('"').next())
                .map(str::to_string)
        };
        let Some(body) = chunk.split('>').nth(1) else {
            continue;
        };
        let Ok(v) = body
            .split('<')
            .next()
            .unwrap_or_default()
            .trim()
            .parse::<f64>()
        else {
            continue;
        };
        if let (Some(x), Some(y)) = (attr("x"), attr("y")) {
            by_x.entry(x).or_default().push(v);
            by_y.entry(y).or_default().push(v);
        }
    }
    let longest = |m: BTreeMap<String, Vec<f64>>| {
        let v = m.into_values().max_by_key(Vec::len).unwrap_or_default();
        (
            v.iter().copied().fold(f64::MAX, f64::min),
            v.iter().copied().fold(f64::MIN, f64::max),
        )
    };
    (longest(by_y), longest(by_x))
}

#[test]
fn paths_svg_axes_fit_a_small_run() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = pair_config(dir.path(), "p.toml");
    let out_dir = dir.path().join("o");
    let out = convoy()
        .arg("run")
        .arg(&cfg)
        .args(["--lockstep", "--out"])
        .arg(&out_dir)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    let (h, rows) = read_csv(&out_dir.join("records/Rover.csv"));
    let mut xs = Vec::new();
    let mut zs = Vec::new();
    for r in &rows {
        for (x, z) in [
            ("follower_world_cs_x", "follower_world_cs_z"),
            ("leader_world_cs_x", "leader_world_cs_z"),
        ] {
            xs.push(r[col(&h, x)].parse::<f64>().unwrap());
            zs.push(r[col(&h, z)].parse::<f64>().unwrap());
        }
    }
    let span = |v: &[f64]| {
        (
            v.iter().copied().fold(f64::MAX, f64::min),
            v.iter().copied().fold(f64::MIN, f64::max),
        )
    };
    let ((lx0, lx1), (lz0, lz1)) =
        axis_labels(&std::fs::read_to_string(out_dir.join("paths.svg")).unwrap());
    let ((x0, x1), (z0, z1)) = (span(&xs), span(&zs));
    // The data's longer side (z, the 14 units between the two) fills its axis: the labels
    // reach to within one tick step (5 units) plus the padding of the data.
    assert!(
        lz0 <= z0 + 5.0 && lz1 >= z1 - 5.0,
        "z labels {lz0}..{lz1}, data {z0}..{z1}"
    );
    assert!(
        lz1 - lz0 <= (z1 - z0) + 20.0,
        "z labels {lz0}..{lz1}, data {z0}..{z1}"
    );
    // The narrower side is widened to square units only: about (z range) * 926 / 698 px.
    assert!(
        lx0 <= x0 && lx1 >= x1,
        "x labels {lx0}..{lx1}, data {x0}..{x1}"
    );
    assert!(
        lx1 - lx0 <= 2.0 * (z1 - z0 + 20.0),
        "x labels {lx0}..{lx1}, data {x0}..{x1}"
    );
}

/// Runs `convoy ARGS` with stdout on a pseudo-terminal (and stdin, stderr elsewhere) and
/// returns everything written to the terminal.
fn on_a_terminal(args: &[&str]) -> (std::process::ExitStatus, String) {
    use std::io::Read;
    use std::os::fd::{FromRawFd, OwnedFd};
    let (mut master, mut slave) = (-1, -1);
    let size = libc::winsize {
        ws_row: 24,
        ws_col: 160,
        ws_xpixel: 0,
        ws_ypixel: 0,
    };
    // SAFETY: openpty writes two new descriptors into the two ints; the name and termios
    // pointers may be null.
    let rc = unsafe {
        libc::openpty(
            &mut master,
            &mut slave,
            std::ptr::null_mut(),
            std::ptr::null(),
            &size,
        )
    };
    assert_eq!(rc, 0, "openpty: {}", std::io::Error::last_os_error());
    // SAFETY: both descriptors were just opened and are owned by nobody else.
    let (master, slave) = unsafe { (OwnedFd::from_raw_fd(master), OwnedFd::from_raw_fd(slave)) };
    let mut child = convoy()
        .args(args)
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::from(slave))
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // The child holds the only slave end now: reading the master ends (EIO) when it exits.
    let mut screen = Vec::new();
    let mut f = std::fs::File::from(master);
    let mut buf = [0u8; 4096];
    loop {
        match f.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => screen.extend_from_slice(&buf[..n]),
            Err(e) if e.raw_os_error() == Some(libc::EIO) => break,
            Err(e) => panic!("reading the terminal: {e}"),
        }
    }
    let status = child.wait().unwrap();
    (status, String::from_utf8_lossy(&screen).to_string())
}

#[test]
fn a_real_time_run_on_a_terminal_shows_a_live_status_line() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = pair_config(dir.path(), "p.toml");
    let out = dir.path().join("o").display().to_string();
    let cfg = cfg.display().to_string();
    // 20 simulated seconds at time scale 10: 2 s of wall time, some 8 redraws.
    let args = [
        "run",
        &cfg,
        "--duration",
        "20",
        "--time-scale",
        "10",
        "--no-replay",
        "--out",
        &out,
    ];
    let (status, screen) = on_a_terminal(&args);
    assert!(status.success(), "{screen}");
    let lines: Vec<&str> = screen
        .split(['\r', '\n'])
        .filter(|l| l.contains(" / 20.0 s  worst Rover at "))
        .collect();
    assert!(
        lines.len() >= 2,
        "no live status line refreshed on the terminal:\n{screen}"
    );
    assert!(lines.iter().any(|l| l.contains("(in band)")), "{lines:?}");
    // The summary still follows, after the line was cleared.
    assert!(screen.contains("20.0 s simulated"), "{screen}");
    // With --quiet, or when stdout is not a terminal, nothing of the kind.
    let mut quiet = args.to_vec();
    quiet.push("--quiet");
    let (status, screen) = on_a_terminal(&quiet);
    assert!(status.success(), "{screen}");
    assert!(!screen.contains("worst Rover"), "{screen}");
    let piped = convoy().args(args).output().unwrap();
    assert!(piped.status.success(), "{}", stderr(&piped));
    assert!(
        !stdout(&piped).contains("worst Rover"),
        "{}",
        stdout(&piped)
    );
}
