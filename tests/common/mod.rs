//! Helpers shared by the process-level tests: temp configs, the `convoy` binary, a standalone simulator.
#![allow(dead_code)]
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

/// A `convoy sim` child process and the address of every rover's channel.
pub struct SimProcess {
    pub child: Child,
    pub addrs: BTreeMap<String, String>,
}

impl SimProcess {
    /// Starts `convoy sim CONFIG` with ephemeral ports and waits for its `listening` lines.
    pub fn start(config: &Path, extra: &[&str]) -> SimProcess {
        let mut child = convoy()
            .arg("sim")
            .arg(config)
            .args(extra)
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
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
