//! A `convoy serve` process for the service's process-level tests: its unix socket, its
//! token-gated loopback TCP listener and metrics endpoint, API calls, `ctl` runs, scrapes
//! and raw requests, and its log.
use std::io::{BufRead, BufReader, Read, Write};
use std::net::{Shutdown, TcpStream};
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Stdio};
use std::time::Duration;

use convoy::service::client::{self, Endpoint};
use serde_json::Value;

use super::convoy;

/// A running `convoy serve` and where it listens.
pub struct Serve {
    pub child: Child,
    pub socket: PathBuf,
    pub tcp: String,
    pub token: String,
    pub token_file: PathBuf,
    /// The metrics endpoint's `ADDR` from serve's `metrics http://ADDR/metrics` line, when
    /// start waited for it.
    pub metrics: Option<String>,
    pub log: PathBuf,
}

/// Which listener a raw request goes to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Via {
    Unix,
    Tcp,
}

impl Serve {
    /// Starts `convoy serve` with its socket, TCP listener, token and records under `dir`,
    /// logging at info to `dir/serve.log`; `extra` goes after the listener flags (a config
    /// path too). Waits for the metrics endpoint when `--metrics-addr` is among `extra`.
    pub fn start(dir: &Path, extra: &[&str]) -> Serve {
        Self::start_with(dir, extra, extra.contains(&"--metrics-addr"))
    }

    /// As `start`, waiting for the `metrics` line too when `wants_metrics` (for a metrics
    /// address named by the config rather than by a flag).
    pub fn start_with(dir: &Path, extra: &[&str], wants_metrics: bool) -> Serve {
        let run = dir.join("run");
        let log = dir.join("serve.log");
        let mut child = convoy()
            .env("RUST_LOG", "info")
            .arg("serve")
            .arg("--socket")
            .arg(run.join("control.sock"))
            .arg("--tcp")
            .arg("127.0.0.1:0")
            .arg("--token-file")
            .arg(run.join("token"))
            .arg("--out")
            .arg(dir.join("out"))
            .args(extra)
            .stdout(Stdio::piped())
            .stderr(std::fs::File::create(&log).unwrap())
            .spawn()
            .unwrap();
        let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
        let (mut socket, mut tcp, mut token_file, mut metrics) = (None, None, None, None);
        while tcp.is_none() || (wants_metrics && metrics.is_none()) {
            let Some(Ok(line)) = lines.next() else {
                panic!("serve exited:\n{}", std::fs::read_to_string(&log).unwrap());
            };
            let parts: Vec<&str> = line.split_whitespace().collect();
            match parts[..] {
                ["control", "unix", p] => socket = Some(PathBuf::from(p)),
                ["control", "tcp", a, "token", f] => {
                    tcp = Some(a.to_string());
                    token_file = Some(PathBuf::from(f));
                }
                ["metrics", url] => {
                    if let Some(a) = url.strip_prefix("http://") {
                        metrics = Some(a.trim_end_matches("/metrics").to_string());
                    }
                }
                _ => {}
            }
        }
        let token_file = token_file.unwrap();
        let token = std::fs::read_to_string(&token_file).unwrap();
        Serve {
            child,
            socket: socket.unwrap(),
            tcp: tcp.unwrap(),
            token: token.trim().to_string(),
            token_file,
            metrics,
            log,
        }
    }

    /// One API call over the unix socket through ctl's own client.
    pub fn call(&self, method: &str, path: &str, body: Option<Value>) -> (u16, Value) {
        let a = client::call(
            &Endpoint::Unix(self.socket.clone()),
            method,
            path,
            body.as_ref(),
        )
        .unwrap_or_else(|e| panic!("{method} {path}: {e}"));
        (a.status, a.body)
    }

    /// `convoy ctl --socket SOCKET ARGS...`: exit code, stdout, stderr.
    pub fn ctl(&self, args: &[&str]) -> (i32, String, String) {
        let o = convoy()
            .arg("ctl")
            .arg("--socket")
            .arg(&self.socket)
            .args(args)
            .output()
            .unwrap();
        (
            o.status.code().unwrap_or(-1),
            String::from_utf8_lossy(&o.stdout).to_string(),
            String::from_utf8_lossy(&o.stderr).to_string(),
        )
    }

    /// GET `path` on the metrics endpoint: the body of a 200, or a panic.
    pub fn scrape(&self, path: &str) -> String {
        let addr = self
            .metrics
            .as_deref()
            .expect("serve has no metrics endpoint (start it with --metrics-addr)");
        let mut s = TcpStream::connect(addr).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
        write!(
            s,
            "GET {path} HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n\r\n"
        )
        .unwrap();
        let mut text = String::new();
        s.read_to_string(&mut text).unwrap();
        assert!(text.starts_with("HTTP/1.1 200"), "{text}");
        text.split_once("\r\n\r\n").unwrap().1.to_string()
    }

    /// Writes `bytes` on a fresh connection, half-closes it when `hang_up` (a client that
    /// sent all it will), and reads whatever comes back until the daemon closes it.
    pub fn raw(&self, via: Via, bytes: &[u8], hang_up: bool) -> Vec<u8> {
        fn go<S: Read + Write>(mut s: S, bytes: &[u8], close: impl FnOnce(&S)) -> Vec<u8> {
            // A refused huge body may be cut off by the daemon: what it answered still counts.
            let _ = s.write_all(bytes);
            close(&s);
            let mut out = Vec::new();
            let _ = s.read_to_end(&mut out);
            out
        }
        let wait = Some(Duration::from_secs(10));
        match via {
            Via::Unix => {
                let s = UnixStream::connect(&self.socket).unwrap_or_else(|e| {
                    panic!("cannot connect to serve ({e}); its log:\n{}", self.log())
                });
                s.set_read_timeout(wait).unwrap();
                go(s, bytes, |s| {
                    if hang_up {
                        let _ = s.shutdown(Shutdown::Write);
                    }
                })
            }
            Via::Tcp => {
                let s = TcpStream::connect(&self.tcp).unwrap_or_else(|e| {
                    panic!("cannot connect to serve ({e}); its log:\n{}", self.log())
                });
                s.set_read_timeout(wait).unwrap();
                go(s, bytes, |s| {
                    if hang_up {
                        let _ = s.shutdown(Shutdown::Write);
                    }
                })
            }
        }
    }

    /// The process is still there.
    pub fn alive(&mut self) -> bool {
        self.child.try_wait().unwrap().is_none()
    }

    pub fn log(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }
}

impl Drop for Serve {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// An HTTP answer's status and body (whatever follows the head), or `None` for no answer.
pub fn split_answer(raw: &[u8]) -> Option<(u16, &[u8])> {
    let end = raw.windows(4).position(|w| w == b"\r\n\r\n")?;
    let head = std::str::from_utf8(&raw[..end]).ok()?;
    let status = head.split_whitespace().nth(1)?.parse().ok()?;
    Some((status, &raw[end + 4..]))
}
