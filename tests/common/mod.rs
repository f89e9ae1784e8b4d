//! Helpers shared by the process-level tests: temp configs, the `convoy` binary, a standalone simulator.
#![allow(dead_code)]
pub mod netns;
pub mod proxy;
pub mod rows;
pub mod serve;
pub mod tmux;

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

pub fn convoy() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_convoy"));
    c.env("RUST_LOG", "warn");
    c
}

pub fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// Writes `config` as `dir/name`, runs `convoy run` on it with `--out dir/out` to the end,
/// and returns that directory and the process's output; panics with stdout and stderr if
/// the run did not exit 0.
pub fn run_to_end(dir: &Path, name: &str, config: &str) -> (PathBuf, std::process::Output) {
    let cfg = write(dir, name, config);
    let out = dir.join("out");
    let o = convoy()
        .arg("run")
        .arg(&cfg)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(
        o.status.success(),
        "convoy run exited {:?}\nstdout:\n{stdout}\nstderr:\n{}",
        o.status,
        String::from_utf8_lossy(&o.stderr)
    );
    (out, o)
}

/// Starts `convoy run CONFIG --out OUT` in the background with info-level logs going to
/// `log` (stdout discarded): for tests that act on the daemon while it runs.
pub fn spawn_run_logged(config: &Path, out: &Path, log: &Path) -> Child {
    convoy()
        .env("RUST_LOG", "info")
        .arg("run")
        .arg(config)
        .arg("--out")
        .arg(out)
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(log).unwrap())
        .spawn()
        .unwrap()
}

/// A `convoy sim` child process and the address of every rover's channel.
pub struct SimProcess {
    pub child: Child,
    pub addrs: BTreeMap<String, String>,
}

impl SimProcess {
    /// Starts `convoy sim CONFIG` with ephemeral ports and waits for its `listening` lines.
    pub fn start(config: &Path, extra: &[&str]) -> SimProcess {
        Self::start_with_stderr(config, extra, Stdio::inherit())
    }

    /// As `start`, with the simulator's stderr (its log) going to `stderr`.
    pub fn start_with_stderr(config: &Path, extra: &[&str], stderr: Stdio) -> SimProcess {
        let mut child = convoy()
            .arg("sim")
            .arg(config)
            .args(extra)
            .stdout(Stdio::piped())
            .stderr(stderr)
            .spawn()
            .unwrap();
        let stdout = child.stdout.take().unwrap();
        let mut lines = BufReader::new(stdout).lines();
        let n = std::fs::read_to_string(config)
            .unwrap()
            .matches("[[rover]]")
            .count();
        let mut addrs = BTreeMap::new();
        let deadline = Instant::now() + Duration::from_secs(10);
        while addrs.len() < n && Instant::now() < deadline {
            let Some(Ok(line)) = lines.next() else { break };
            let parts: Vec<&str> = line.split_whitespace().collect();
            if let ["listening", name, addr] = parts[..] {
                addrs.insert(name.to_string(), addr.to_string());
            }
        }
        assert_eq!(
            addrs.len(),
            n,
            "simulator did not report every channel: {addrs:?}"
        );
        SimProcess { child, addrs }
    }

    pub fn port(&self, name: &str) -> u16 {
        self.addrs[name]
            .rsplit(':')
            .next()
            .unwrap()
            .parse()
            .unwrap()
    }
}

impl Drop for SimProcess {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// `[[rover]]` entries of a chain Leader <- Rover <- Follower2 ..., with optional ports.
pub fn chain_rovers(followers: usize, ports: Option<&dyn Fn(&str) -> u16>) -> String {
    let mut names = vec!["Leader".to_string(), "Rover".to_string()];
    for i in 2..=followers {
        names.push(format!("Follower{i}"));
    }
    let mut s = String::new();
    for (i, n) in names.iter().enumerate() {
        s.push_str(&format!("[[rover]]\nname = \"{n}\"\n"));
        if i > 0 {
            s.push_str(&format!("follows = \"{}\"\n", names[i - 1]));
        }
        if let Some(p) = ports {
            s.push_str(&format!("port = {}\n", p(n)));
        }
    }
    s
}

/// Reads a CSV file into header -> column index and rows of strings.
pub fn read_csv(path: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let mut rdr =
        csv::Reader::from_path(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let headers = rdr.headers().unwrap().iter().map(String::from).collect();
    let rows = rdr
        .records()
        .map(|r| r.unwrap().iter().map(String::from).collect())
        .collect();
    (headers, rows)
}

pub fn col(headers: &[String], name: &str) -> usize {
    headers
        .iter()
        .position(|h| h == name)
        .unwrap_or_else(|| panic!("no column {name} in {headers:?}"))
}

/// SIGTERM to a child we spawned.
pub fn sigterm(pid: u32) {
    // SAFETY: kill(2) with a pid we spawned and a valid signal number has no memory effects.
    let rc = unsafe { libc::kill(pid as libc::pid_t, libc::SIGTERM) };
    assert_eq!(rc, 0, "kill failed");
}

/// Waits for a child to exit, at most `within`; panics (after killing it) if it does not.
pub fn wait_exit(child: &mut Child, within: Duration) -> std::process::ExitStatus {
    let start = Instant::now();
    loop {
        if let Some(s) = child.try_wait().unwrap() {
            return s;
        }
        if start.elapsed() > within {
            let _ = child.kill();
            panic!("still running {within:?} after being asked to stop");
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// `n` loopback ports that are free now and outside the kernel's ephemeral range, so that
/// no client's own source port can take one while the test needs it again.
pub fn free_ports(n: usize) -> Vec<u16> {
    use std::sync::atomic::{AtomicU32, Ordering};
    // Tests of one binary run in parallel: never hand out the same port twice.
    static NEXT: AtomicU32 = AtomicU32::new(0);
    let base = 20000 + (std::process::id() % 1000) * 11;
    let mut ports = Vec::new();
    while ports.len() < n {
        let p = (base + NEXT.fetch_add(1, Ordering::SeqCst) * 7) % 11000 + 20000;
        let p = p as u16;
        if std::net::TcpListener::bind(("127.0.0.1", p)).is_ok() {
            ports.push(p);
        }
    }
    ports
}

/// One line of the simulator's `--command-log`.
#[derive(Debug, Clone, PartialEq)]
pub struct Cmd {
    pub time_s: f64,
    pub rover: String,
    pub left: f64,
    pub right: f64,
}

impl Cmd {
    pub fn is_stop(&self) -> bool {
        self.left == 0.0 && self.right == 0.0
    }
}

/// The command log so far (a last line still being written is left out).
pub fn commands(path: &Path) -> Vec<Cmd> {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    text.lines()
        .skip(1)
        .filter_map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            match f[..] {
                [t, r, a, b] => Some(Cmd {
                    time_s: t.parse().ok()?,
                    rover: r.to_string(),
                    left: a.parse().ok()?,
                    right: b.parse().ok()?,
                }),
                _ => None,
            }
        })
        .collect()
}

/// Waits until `ok` holds for the command log, at most `within`.
pub fn wait_for_commands(path: &Path, within: Duration, ok: impl Fn(&[Cmd]) -> bool) {
    let start = Instant::now();
    loop {
        if ok(&commands(path)) {
            return;
        }
        assert!(
            start.elapsed() < within,
            "waited {within:?} for commands; log:\n{}",
            std::fs::read_to_string(path).unwrap_or_default()
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// The last command of each rover in the command log, once every one of them is a stop or
/// 1 s has passed. The simulator handles the daemon's last lines a moment after the daemon
/// may already have exited, so reading the log at once can miss the final stop.
pub fn last_commands(path: &Path, rovers: &[&str]) -> Vec<Cmd> {
    let start = Instant::now();
    loop {
        let cmds = commands(path);
        let last: Vec<Cmd> = rovers
            .iter()
            .map(|n| {
                cmds.iter()
                    .rev()
                    .find(|c| c.rover == *n)
                    .cloned()
                    .unwrap_or_else(|| panic!("no command for {n}"))
            })
            .collect();
        if last.iter().all(Cmd::is_stop) || start.elapsed() > Duration::from_secs(1) {
            return last;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// A test's knob from the environment (`CONVOY_...`), else `default`; a value that does not
/// parse fails the test, naming it.
pub fn env_or<T: std::str::FromStr>(key: &str, default: T) -> T {
    match std::env::var(key) {
        Ok(v) => v
            .parse()
            .unwrap_or_else(|_| panic!("{key}={v:?}: not a number")),
        Err(_) => default,
    }
}

/// Headless Chromium with the flags every browser test wants (no sandbox, GPU, network
/// chatter or first-run UI) and its own profile in `profile`; fails, saying how to install
/// it, when Debian's chromium is missing.
pub fn headless_chromium(profile: &Path, what: &str) -> Command {
    const CHROMIUM: &str = "/usr/bin/chromium";
    assert!(
        Path::new(CHROMIUM).exists(),
        "{CHROMIUM} is missing: {what} needs Debian's chromium \
         (`bash tests/run.sh` installs it: apt-get install -y chromium)"
    );
    let mut cmd = Command::new(CHROMIUM);
    cmd.args([
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--hide-scrollbars",
    ])
    .arg(format!("--user-data-dir={}", profile.display()));
    cmd
}
