//! Reading one request off a connection: the head parsed by `httparse` within
//! [`HEAD_LIMIT`] bytes, then the body framed by `Content-Length` or chunked, within the
//! listener's body limit, each before its deadline. Nothing is allocated past the limits,
//! whatever the client announces.
use std::io::{self, Read, Write};
use std::time::{Duration, Instant};

use super::conn::Conn;
use super::response::Response;
use super::Limits;

/// The longest head (request line and headers) read, in bytes.
pub const HEAD_LIMIT: usize = 16 * 1024;

/// Header lines at most in one head.
pub const MAX_HEADERS: usize = 64;

/// One request, its body read whole.
#[derive(Debug)]
pub struct Request {
    /// As sent (`GET`, `post`: methods are case-sensitive and the routes decide).
    pub method: String,
    /// The request target as sent, with its query.
    pub target: String,
    /// Names as sent; values as text (bytes that are not UTF-8 replaced).
    headers: Vec<(String, String)>,
    pub body: Vec<u8>,
}

impl Request {
    /// The first header named `name` (any case).
    pub fn header(&self, name: &str) -> Option<&str> {
        self.headers
            .iter()
            .find(|(n, _)| n.eq_ignore_ascii_case(name))
            .map(|(_, v)| v.as_str())
    }

    /// The target without its query.
    pub fn path(&self) -> &str {
        self.target.split('?').next().unwrap_or("")
    }
}

/// Why a request is refused before any handler sees it; each answers with its own status
/// and a JSON message, but [`Refusal::Gone`].
#[derive(Debug, thiserror::Error)]
pub enum Refusal {
    #[error("the client went before its head was whole")]
    Gone,
    #[error("malformed head: {0}")]
    Malformed(&'static str),
    #[error("the head is over {HEAD_LIMIT} bytes")]
    HeadTooBig,
    #[error("the head has over {MAX_HEADERS} header lines")]
    TooManyHeaders,
    #[error("the {part} did not arrive within {after:?}")]
    Late { part: &'static str, after: Duration },
    #[error("bad Content-Length {0:?}: a length is decimal digits, the same in every such header")]
    BadLength(String),
    #[error("both Transfer-Encoding and Content-Length: send one")]
    TwoFramings,
    #[error("Transfer-Encoding {0:?} is not supported: send Content-Length, or chunked")]
    Coding(String),
    #[error("Expect {0:?} is not supported: only 100-continue is")]
    Expect(String),
    #[error("the body is over {limit} bytes")]
    BodyTooBig { limit: usize },
    #[error("bad chunk in a chunked body: {0}")]
    BadChunk(&'static str),
    #[error("the body ended after {got} of its {want} bytes")]
    Truncated { got: usize, want: u64 },
}

impl Refusal {
    /// The answer, or `None` where there is nobody to answer.
    pub fn response(&self) -> Option<Response> {
        let status = match self {
            Refusal::Gone => return None,
            Refusal::Malformed(_)
            | Refusal::BadLength(_)
            | Refusal::TwoFramings
            | Refusal::BadChunk(_)
            | Refusal::Truncated { .. } => 400,
            Refusal::HeadTooBig | Refusal::TooManyHeaders => 431,
            Refusal::Late { .. } => 408,
            Refusal::Coding(_) => 501,
            Refusal::Expect(_) => 417,
            Refusal::BodyTooBig { .. } => 413,
        };
        Some(Response::error(status, &self.to_string()))
    }
}

/// What `httparse` found wrong, in words naming the part.
fn describe(e: httparse::Error) -> &'static str {
    match e {
        httparse::Error::HeaderName => "a header line without a colon, or a bad header name",
        httparse::Error::HeaderValue => "a bad header value",
        httparse::Error::NewLine => "a bad line ending",
        httparse::Error::Status => "a bad status",
        httparse::Error::Token => "a bad method or request target in the request line",
        httparse::Error::TooManyHeaders => "too many header lines",
        httparse::Error::Version => "no HTTP/1.0 or HTTP/1.1 version in the request line",
    }
}

/// The connection's bytes with a deadline, some of them already read with the head.
struct Input<'a> {
    conn: &'a mut Conn,
    buf: Vec<u8>,
    pos: usize,
    deadline: Deadline,
}

impl Input<'_> {
    /// Reads more; false at the end of the stream.
    fn more(&mut self) -> Result<bool, Refusal> {
        if self.pos == self.buf.len() {
            self.buf.clear();
            self.pos = 0;
        }
        let mut chunk = [0u8; 8192];
        let n = read_before(self.conn, &mut chunk, self.deadline)?;
        self.buf.extend_from_slice(&chunk[..n]);
        Ok(n > 0)
    }

    /// Exactly `n` more bytes onto `out`; `want` is the whole length, for the message.
    fn take(&mut self, mut n: usize, out: &mut Vec<u8>, want: u64) -> Result<(), Refusal> {
        while n > 0 {
            if self.pos == self.buf.len() && !self.more()? {
                return Err(Refusal::Truncated {
                    got: out.len(),
                    want,
                });
            }
            let k = n.min(self.buf.len() - self.pos);
            out.extend_from_slice(&self.buf[self.pos..self.pos + k]);
            self.pos += k;
            n -= k;
        }
        Ok(())
    }

    /// One line ending in CRLF, without it, at most `max` bytes.
    fn line(&mut self, max: usize) -> Result<Vec<u8>, Refusal> {
        let mut line = Vec::new();
        loop {
            if self.pos == self.buf.len() && !self.more()? {
                return Err(Refusal::BadChunk("the body ended inside a chunk line"));
            }
            let b = self.buf[self.pos];
            self.pos += 1;
            if b == b'\n' {
                if line.pop() != Some(b'\r') {
                    return Err(Refusal::BadChunk("a line ends in LF, not CRLF"));
                }
                return Ok(line);
            }
            line.push(b);
            if line.len() > max + 1 {
                return Err(Refusal::BadChunk("a chunk line is too long"));
            }
        }
    }
}

/// When a part of the request must have arrived by.
#[derive(Clone, Copy)]
struct Deadline {
    at: Instant,
    after: Duration,
    part: &'static str,
}

impl Deadline {
    fn new(after: Duration, part: &'static str) -> Self {
        Self {
            at: Instant::now() + after,
            after,
            part,
        }
    }

    fn late(&self) -> Refusal {
        Refusal::Late {
            part: self.part,
            after: self.after,
        }
    }
}

/// One read before `deadline`: 0 at the end of the stream.
fn read_before(conn: &mut Conn, buf: &mut [u8], deadline: Deadline) -> Result<usize, Refusal> {
    loop {
        let left = deadline.at.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return Err(deadline.late());
        }
        conn.set_read_timeout(Some(left))
            .map_err(|_| Refusal::Gone)?;
        match conn.read(buf) {
            Ok(n) => return Ok(n),
            Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
                ) =>
            {
                return Err(deadline.late())
            }
            Err(_) => return Err(Refusal::Gone),
        }
    }
}

/// Reads one request within `limits`.
pub(super) fn read(conn: &mut Conn, limits: &Limits) -> Result<Request, Refusal> {
    let max_body = limits.max_body;
    let deadline = Deadline::new(limits.read_deadline, "head");
    let mut buf = Vec::with_capacity(1024);
    let mut chunk = [0u8; 4096];
    let (request, head_len) = loop {
        let n = read_before(conn, &mut chunk, deadline)?;
        if n == 0 {
            // A head cut short is never an error to httparse (it may yet go on): the
            // client hung up before its blank line, and there is nobody to tell.
            return Err(Refusal::Gone);
        }
        buf.extend_from_slice(&chunk[..n]);
        let mut headers = [httparse::EMPTY_HEADER; MAX_HEADERS];
        let mut parsed = httparse::Request::new(&mut headers);
        match parsed.parse(&buf) {
            Ok(httparse::Status::Complete(len)) if len <= HEAD_LIMIT => {
                let request = Request {
                    method: parsed.method.unwrap_or("").to_string(),
                    target: parsed.path.unwrap_or("").to_string(),
                    headers: parsed
                        .headers
                        .iter()
                        .map(|h| {
                            (
                                h.name.to_string(),
                                String::from_utf8_lossy(h.value).into_owned(),
                            )
                        })
                        .collect(),
                    body: Vec::new(),
                };
                break (request, len);
            }
            Ok(_) if buf.len() >= HEAD_LIMIT => return Err(Refusal::HeadTooBig),
            Ok(_) => continue,
            Err(httparse::Error::TooManyHeaders) => return Err(Refusal::TooManyHeaders),
            Err(e) => return Err(Refusal::Malformed(describe(e))),
        }
    };
    let mut request = request;
    let framing = framing(&request, max_body)?;
    let mut input = Input {
        conn,
        buf,
        pos: head_len,
        deadline: Deadline::new(limits.read_deadline, "body"),
    };
    if framing != Framing::None {
        expect(&request, input.conn)?;
    }
    match framing {
        Framing::None => {}
        Framing::Length(n) => {
            // `framing` refused any length over `max_body`.
            request.body.reserve(n as usize);
            input.take(n as usize, &mut request.body, n)?;
        }
        Framing::Chunked => request.body = chunked(&mut input, max_body)?,
    }
    Ok(request)
}

#[derive(Debug, PartialEq)]
enum Framing {
    None,
    Length(u64),
    Chunked,
}

/// How the body is framed, refusing a length over `max_body` before reading any of it.
fn framing(request: &Request, max_body: usize) -> Result<Framing, Refusal> {
    let mut length: Option<u64> = None;
    let mut coding: Option<&str> = None;
    for (name, value) in &request.headers {
        if name.eq_ignore_ascii_case("Content-Length") {
            let v = value.trim();
            let n = (!v.is_empty() && v.len() <= 19 && v.bytes().all(|b| b.is_ascii_digit()))
                .then(|| v.parse::<u64>().ok())
                .flatten()
                .filter(|n| length.is_none_or(|l| l == *n))
                .ok_or_else(|| Refusal::BadLength(value.clone()))?;
            length = Some(n);
        } else if name.eq_ignore_ascii_case("Transfer-Encoding") {
            if coding.is_some() {
                return Err(Refusal::Coding(value.clone()));
            }
            coding = Some(value);
        }
    }
    match (coding, length) {
        (Some(_), Some(_)) => Err(Refusal::TwoFramings),
        (Some(c), None) if c.trim().eq_ignore_ascii_case("chunked") => Ok(Framing::Chunked),
        (Some(c), None) => Err(Refusal::Coding(c.to_string())),
        (None, Some(n)) if n > max_body as u64 => Err(Refusal::BodyTooBig { limit: max_body }),
        (None, Some(0)) | (None, None) => Ok(Framing::None),
        (None, Some(n)) => Ok(Framing::Length(n)),
    }
}

/// `Expect: 100-continue` is told to go on (curl waits a second for it otherwise); any
/// other expectation is refused.
fn expect(request: &Request, conn: &mut Conn) -> Result<(), Refusal> {
    match request.header("Expect") {
        None => Ok(()),
        Some(v) if v.trim().eq_ignore_ascii_case("100-continue") => {
            let _ = conn
                .write_all(b"HTTP/1.1 100 Continue\r\n\r\n")
                .and_then(|()| conn.flush());
            Ok(())
        }
        Some(v) => Err(Refusal::Expect(v.to_string())),
    }
}

/// A chunked body, decoded, at most `max_body` bytes (extensions and trailers skipped).
fn chunked(input: &mut Input, max_body: usize) -> Result<Vec<u8>, Refusal> {
    let mut body = Vec::new();
    loop {
        let line = input.line(256)?;
        let size = line.split(|b| *b == b';').next().unwrap_or(&[]);
        let size = std::str::from_utf8(size).unwrap_or("").trim();
        if size.is_empty() || size.len() > 16 || !size.bytes().all(|b| b.is_ascii_hexdigit()) {
            return Err(Refusal::BadChunk("a chunk size is not hexadecimal"));
        }
        let size = u64::from_str_radix(size, 16)
            .map_err(|_| Refusal::BadChunk("a chunk size is not hexadecimal"))?;
        if size == 0 {
            let mut trailers = 0;
            while !input.line(HEAD_LIMIT)?.is_empty() {
                trailers += 1;
                if trailers > MAX_HEADERS {
                    return Err(Refusal::BadChunk("too many trailer lines"));
                }
            }
            return Ok(body);
        }
        // Compared with the room left, never summed: a size near u64::MAX would wrap.
        if size > max_body.saturating_sub(body.len()) as u64 {
            return Err(Refusal::BodyTooBig { limit: max_body });
        }
        let want = body.len() as u64 + size;
        input.take(size as usize, &mut body, want)?;
        let mut end = Vec::with_capacity(2);
        input.take(2, &mut end, 2).map_err(|e| match e {
            Refusal::Truncated { .. } => Refusal::BadChunk("the body ended after a chunk's data"),
            e => e,
        })?;
        if end != b"\r\n" {
            return Err(Refusal::BadChunk("a chunk is longer than its size"));
        }
    }
}
