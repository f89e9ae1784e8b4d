//! `convoy ctl`'s side of the control API: one HTTP/1.1 request per connection over the
//! unix socket or the loopback TCP address (with the bearer token), the JSON answer back.
//! Hand-written because the HTTP clients on crates.io speak TCP only (or need an async
//! runtime for unix sockets), and one request with `Connection: close` is all ctl needs.
use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::time::Duration;

use serde_json::Value;

/// Long enough for a `stop` that writes a long run's records.
const ANSWER_WAIT: Duration = Duration::from_secs(60);
/// A daemon's answer is a small JSON object; past this it is not one.
const MAX_ANSWER: u64 = 16 * 1024 * 1024;

#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    #[error("cannot reach the daemon on {at}: {cause} (is `convoy serve` running?)")]
    Unreachable { at: String, cause: std::io::Error },
    #[error("cannot read the token file {path}: {cause}")]
    Token {
        path: PathBuf,
        cause: std::io::Error,
    },
    #[error("the daemon on {at} answered something that is not HTTP with JSON: {why}")]
    BadAnswer { at: String, why: String },
}

/// Where the daemon listens.
#[derive(Debug, Clone)]
pub enum Endpoint {
    Unix(PathBuf),
    Tcp { addr: SocketAddr, token: String },
}

impl Endpoint {
    /// The TCP endpoint with the token read from `token_file`.
    pub fn tcp(addr: SocketAddr, token_file: &Path) -> Result<Endpoint, ClientError> {
        let token = std::fs::read_to_string(token_file).map_err(|cause| ClientError::Token {
            path: token_file.to_path_buf(),
            cause,
        })?;
        Ok(Endpoint::Tcp {
            addr,
            token: token.trim().to_string(),
        })
    }

    fn at(&self) -> String {
        match self {
            Endpoint::Unix(p) => p.display().to_string(),
            Endpoint::Tcp { addr, .. } => addr.to_string(),
        }
    }
}

/// An answer: the HTTP status and the JSON body.
#[derive(Debug, Clone)]
pub struct Answer {
    pub status: u16,
    pub body: Value,
}

/// Sends one request and reads the answer.
pub fn call(
    endpoint: &Endpoint,
    method: &str,
    path: &str,
    body: Option<&Value>,
) -> Result<Answer, ClientError> {
    let at = endpoint.at();
    let unreachable = |cause| ClientError::Unreachable {
        at: at.clone(),
        cause,
    };
    let body = body.map(Value::to_string).unwrap_or_default();
    let mut head = format!(
        "{method} {path} HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\nContent-Type: application/json\r\nContent-Length: {}\r\n",
        body.len()
    );
    if let Endpoint::Tcp { token, .. } = endpoint {
        head.push_str(&format!("Authorization: Bearer {token}\r\n"));
    }
    head.push_str("\r\n");
    let mut raw = Vec::new();
    match endpoint {
        Endpoint::Unix(p) => {
            let mut s = UnixStream::connect(p).map_err(unreachable)?;
            s.set_read_timeout(Some(ANSWER_WAIT)).map_err(unreachable)?;
            exchange(&mut s, &head, &body, &mut raw).map_err(unreachable)?;
        }
        Endpoint::Tcp { addr, .. } => {
            let mut s =
                TcpStream::connect_timeout(addr, Duration::from_secs(5)).map_err(unreachable)?;
            s.set_read_timeout(Some(ANSWER_WAIT)).map_err(unreachable)?;
            exchange(&mut s, &head, &body, &mut raw).map_err(unreachable)?;
        }
    }
    parse(&raw).map_err(|why| ClientError::BadAnswer { at, why })
}

fn exchange<S: Read + Write>(
    s: &mut S,
    head: &str,
    body: &str,
    raw: &mut Vec<u8>,
) -> std::io::Result<()> {
    s.write_all(head.as_bytes())?;
    s.write_all(body.as_bytes())?;
    s.flush()?;
    s.take(MAX_ANSWER).read_to_end(raw)?;
    Ok(())
}

/// The status line and the JSON body of an HTTP/1.1 answer (with a Content-Length, as the
/// daemon sends; or to the end of the stream).
fn parse(raw: &[u8]) -> Result<Answer, String> {
    let split = raw
        .windows(4)
        .position(|w| w == b"\r\n\r\n")
        .ok_or("no end of the headers")?;
    let head = std::str::from_utf8(&raw[..split]).map_err(|e| e.to_string())?;
    let mut lines = head.split("\r\n");
    let status_line = lines.next().unwrap_or("");
    let status: u16 = status_line
        .split_whitespace()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .ok_or_else(|| format!("bad status line {status_line:?}"))?;
    let length = lines.find_map(|l| {
        let (k, v) = l.split_once(':')?;
        k.trim()
            .eq_ignore_ascii_case("content-length")
            .then(|| v.trim().parse::<usize>().ok())
            .flatten()
    });
    let rest = &raw[split + 4..];
    let body = match length {
        Some(n) if n <= rest.len() => &rest[..n],
        Some(n) => return Err(format!("a body of {} bytes, {n} announced", rest.len())),
        None => rest,
    };
    let body = serde_json::from_slice(body).map_err(|e| format!("{e}"))?;
    Ok(Answer { status, body })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn answers_parse_and_bad_ones_say_why() {
        let a =
            parse(b"HTTP/1.1 404 Not Found\r\nContent-Length: 15\r\n\r\n{\"error\":\"no\"}\nextra")
                .unwrap();
        assert_eq!((a.status, a.body["error"].as_str()), (404, Some("no")));
        assert!(parse(b"HTTP/1.1 200 OK\r\n")
            .unwrap_err()
            .contains("no end of the headers"));
        assert!(parse(b"garbage\r\n\r\n{}")
            .unwrap_err()
            .contains("bad status line"));
        assert!(parse(b"HTTP/1.1 200 OK\r\nContent-Length: 99\r\n\r\n{}")
            .unwrap_err()
            .contains("99 announced"));
    }
}
