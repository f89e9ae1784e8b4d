//! A `convoy serve` process for the service's fuzz and soak tests: its unix socket and its
//! token-gated loopback TCP listener, raw requests on either, and its log.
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
    /// logging at info to `dir/serve.log`; `extra` goes after the listener flags.
    pub fn start(dir: &Path, extra: &[&str]) -> Serve {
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
        let (mut socket, mut tcp, mut token_file) = (None, None, None);
        while tcp.is_none() {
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
                _ => {}
            }
        }
        let token = std::fs::read_to_string(token_file.unwrap()).unwrap();
        Serve {
            child,
            socket: socket.unwrap(),
            tcp: tcp.unwrap(),
            token: token.trim().to_string(),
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
