//! What a handler answers: a whole [`Response`] (status, headers, body, sent with its
//! `Content-Length`), or a head and a body written as it goes (server-sent events).
use std::io::{self, Write};
use std::sync::atomic::AtomicBool;

use serde_json::json;

/// One answer, sent whole.
#[derive(Debug, Clone)]
pub struct Response {
    pub status: u16,
    headers: Vec<(&'static str, String)>,
    body: Vec<u8>,
}

/// Writes a streamed body; the flag is set when the server stops, and the body should end
/// soon after. The body ends when the connection does (there is no length to give).
pub type StreamBody = Box<dyn FnOnce(&mut dyn Write, &AtomicBool) + Send>;

/// What a handler gives back for one request.
pub enum Reply {
    Whole(Response),
    /// `head`'s status and headers, then whatever `body` writes, unbuffered.
    Stream {
        head: Response,
        body: StreamBody,
    },
}

impl From<Response> for Reply {
    fn from(r: Response) -> Self {
        Reply::Whole(r)
    }
}

impl Response {
    pub fn new(status: u16, content_type: &str, body: impl Into<Vec<u8>>) -> Self {
        Self {
            status,
            headers: vec![("Content-Type", content_type.to_string())],
            body: body.into(),
        }
    }

    /// `value` and a newline, as `application/json`.
    pub fn json(status: u16, value: &serde_json::Value) -> Self {
        Self::new(status, "application/json", format!("{value}\n"))
    }

    /// `{"error": message}`: every refusal, the server's own as the handlers'.
    pub fn error(status: u16, message: &str) -> Self {
        Self::json(status, &json!({ "error": message }))
    }

    pub fn with_header(mut self, name: &'static str, value: impl Into<String>) -> Self {
        self.headers.push((name, value.into()));
        self
    }

    pub fn body(&self) -> &[u8] {
        &self.body
    }

    /// The status line and headers; `length` is `None` for a stream (ended by the close).
    /// Every answer closes its connection: one request per connection is all the callers
    /// (`convoy ctl`, curl, a browser, Prometheus) need, and keeps the server a loop.
    fn head(&self, length: Option<usize>) -> String {
        let mut h = format!("HTTP/1.1 {} {}\r\n", self.status, reason(self.status));
        for (name, value) in &self.headers {
            // Values are made by this crate; a line break in one would forge a header.
            let value: String = value
                .chars()
                .filter(|c| !matches!(c, '\r' | '\n'))
                .collect();
            h.push_str(&format!("{name}: {value}\r\n"));
        }
        if let Some(n) = length {
            h.push_str(&format!("Content-Length: {n}\r\n"));
        }
        h.push_str("Connection: close\r\n\r\n");
        h
    }

    /// Sends it whole; `head_only` for a `HEAD` request (the length, no body).
    pub(super) fn write_to(&self, w: &mut dyn Write, head_only: bool) -> io::Result<()> {
        w.write_all(self.head(Some(self.body.len())).as_bytes())?;
        if !head_only {
            w.write_all(&self.body)?;
        }
        w.flush()
    }

    /// Sends the head of a stream (its body, if any, is ignored).
    pub(super) fn write_stream_head(&self, w: &mut dyn Write) -> io::Result<()> {
        w.write_all(self.head(None).as_bytes())?;
        w.flush()
    }
}

fn reason(status: u16) -> &'static str {
    match status {
        100 => "Continue",
        200 => "OK",
        201 => "Created",
        202 => "Accepted",
        204 => "No Content",
        303 => "See Other",
        400 => "Bad Request",
        401 => "Unauthorized",
        403 => "Forbidden",
        404 => "Not Found",
        405 => "Method Not Allowed",
        408 => "Request Timeout",
        409 => "Conflict",
        411 => "Length Required",
        413 => "Content Too Large",
        417 => "Expectation Failed",
        422 => "Unprocessable Content",
        431 => "Request Header Fields Too Large",
        500 => "Internal Server Error",
        501 => "Not Implemented",
        503 => "Service Unavailable",
        _ => "",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_whole_answer_has_its_length_and_closes() {
        let r = Response::error(413, "too big").with_header("X-A", "b\r\nSet-Cookie: x");
        let mut out = Vec::new();
        r.write_to(&mut out, false).unwrap();
        let text = String::from_utf8(out).unwrap();
        assert!(
            text.starts_with("HTTP/1.1 413 Content Too Large\r\n"),
            "{text}"
        );
        assert!(
            text.contains("Content-Type: application/json\r\n"),
            "{text}"
        );
        assert!(text.contains("X-A: bSet-Cookie: x\r\n"), "{text}");
        assert!(
            text.contains("Content-Length: 20\r\nConnection: close\r\n\r\n"),
            "{text}"
        );
        assert!(
            text.ends_with("\r\n\r\n{\"error\":\"too big\"}\n"),
            "{text}"
        );
        let mut head = Vec::new();
        r.write_to(&mut head, true).unwrap();
        assert!(head.ends_with(b"Connection: close\r\n\r\n"));
    }
}
