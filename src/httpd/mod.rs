//! A small blocking HTTP/1.1 server for the daemon's own endpoints: the control API and its
//! live view (`convoy serve`, on a unix socket and a loopback TCP address) and the metrics
//! (`convoy run`'s `/metrics`). `httparse` parses the head; this module owns the limits
//! around it, which a general server left unbounded (tiny_http 0.12 drained an unread body
//! into a buffer of the length the client announced, so one `Content-Length` aborted the
//! daemon):
//!
//! - one thread per connection, at most [`Limits::max_connections`] at once; past that a
//!   connection is answered 503 (JSON) at once from the accept thread and closed;
//! - the head within [`HEAD_LIMIT`] bytes and [`READ_DEADLINE`], the body within the
//!   listener's [`Limits::max_body`] and the same deadline again; a `Content-Length` over
//!   the limit is answered 413 without reading or allocating it; a chunked body is decoded
//!   under the same limit;
//! - every refusal of its own (a malformed head: 400; too long: 431; too slow: 408; a bad
//!   `Expect`: 417) is a JSON `{"error": ...}` naming what was wrong, as the routes' are;
//! - one request per connection (`Connection: close` on every answer): the callers need
//!   no more, and a connection then holds its place only while it is being answered;
//! - a streamed answer ([`Reply::Stream`]) for server-sent events, written unbuffered.
mod conn;
mod request;
mod response;

use std::io::Read;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use tracing::{debug, warn};

pub use conn::{Bind, Conn};
pub use request::{Refusal, Request, HEAD_LIMIT, MAX_HEADERS};
pub use response::{Reply, Response, StreamBody};

/// How long the head may take to arrive from the accept, and the body from the head's end,
/// for the daemon's listeners: a slow or silent client holds its place no longer.
pub const READ_DEADLINE: Duration = Duration::from_secs(5);

/// How long an answer may take to write: a client that stops reading is let go.
pub const WRITE_DEADLINE: Duration = Duration::from_secs(5);

/// After an answer, what is still coming is read and dropped, at most this much for at most
/// [`LINGER`]: closing on unread bytes resets the connection, and the client may lose the
/// answer (a 413 sent before the body it refuses).
const LINGER_BYTES: usize = 1 << 20;
const LINGER: Duration = Duration::from_secs(1);

/// What one listener lets in.
#[derive(Debug, Clone, Copy)]
pub struct Limits {
    /// Connections being read or answered at once.
    pub max_connections: usize,
    /// The longest body read, in bytes.
    pub max_body: usize,
    /// For the head from the accept, then for the body from the head's end.
    pub read_deadline: Duration,
}

/// Answers one request on the connection's thread.
pub type Handler = dyn Fn(Request) -> Reply + Send + Sync;

/// A running server; dropping it stops accepting (removing a unix socket's file), and
/// tells streams to end.
pub struct Server {
    stop: Arc<AtomicBool>,
    wake: conn::Wake,
    thread: Option<JoinHandle<()>>,
}

impl Server {
    /// Accepts on `bind` on a thread named `name` until dropped.
    pub fn start(
        bind: Bind,
        name: &str,
        limits: Limits,
        handler: Arc<Handler>,
    ) -> std::io::Result<Server> {
        let stop = Arc::new(AtomicBool::new(false));
        let wake = bind.wake();
        let (s, conn_name) = (Arc::clone(&stop), format!("{name}-conn"));
        let thread = crate::thread::spawn_named(name.to_string(), move || {
            accept_until_stopped(&bind, &conn_name, limits, &handler, &s)
        })?;
        Ok(Server {
            stop,
            wake,
            thread: Some(thread),
        })
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        // The accept thread blocks in `accept`: one connection wakes it to see the flag.
        // If it cannot be reached it is left to end at its next connection.
        if self.wake.poke() {
            if let Some(t) = self.thread.take() {
                let _ = t.join();
            }
        }
        // A unix socket's file outlives its listener: nobody answers on it any more.
        if let conn::Wake::Unix(path) = &self.wake {
            let _ = std::fs::remove_file(path);
        }
    }
}

/// Holds one connection's place until dropped, however its thread ends.
struct Slot(Arc<AtomicUsize>);

impl Drop for Slot {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::SeqCst);
    }
}

fn accept_until_stopped(
    bind: &Bind,
    name: &str,
    limits: Limits,
    handler: &Arc<Handler>,
    stop: &Arc<AtomicBool>,
) {
    let open = Arc::new(AtomicUsize::new(0));
    while !stop.load(Ordering::SeqCst) {
        let conn = match bind.accept() {
            Ok(c) => c,
            Err(e) => {
                if !stop.load(Ordering::SeqCst) {
                    // Out of descriptors, say: wait rather than spin.
                    warn!(error = %e, "{name}: accept failed");
                    std::thread::sleep(Duration::from_millis(100));
                }
                continue;
            }
        };
        if stop.load(Ordering::SeqCst) {
            break;
        }
        if open.fetch_add(1, Ordering::SeqCst) >= limits.max_connections {
            open.fetch_sub(1, Ordering::SeqCst);
            busy(conn, limits.max_connections);
            continue;
        }
        let slot = Slot(Arc::clone(&open));
        let (handler, stop) = (Arc::clone(handler), Arc::clone(stop));
        let spawned = crate::thread::spawn_named(name.to_string(), move || {
            let _slot = slot;
            serve(conn, limits, &*handler, &stop);
        });
        if let Err(e) = spawned {
            warn!(error = %e, "{name}: cannot start a connection thread");
        }
    }
}

/// Past the bound: 503 from the accept thread, without waiting for the request. What has
/// arrived already is read first (without blocking) so that the close does not reset the
/// connection before the client reads the answer.
fn busy(mut conn: Conn, max: usize) {
    if conn.set_nonblocking(true).is_ok() {
        let mut sink = [0u8; 4096];
        let mut drained = 0;
        while drained < HEAD_LIMIT {
            match conn.read(&mut sink) {
                Ok(n) if n > 0 => drained += n,
                _ => break,
            }
        }
        let _ = conn.set_nonblocking(false);
    }
    let _ = conn.set_write_timeout(Some(Duration::from_millis(200)));
    let r = Response::error(
        503,
        &format!("{max} connections are open on this listener already; try again"),
    );
    let _ = r.write_to(&mut conn, false);
    conn.shutdown_write();
}

/// Reads one request, answers it, and closes.
fn serve(mut conn: Conn, limits: Limits, handler: &Handler, stop: &AtomicBool) {
    let _ = conn.set_write_timeout(Some(WRITE_DEADLINE));
    let (reply, head_only) = match request::read(&mut conn, &limits) {
        Ok(request) => {
            let head_only = request.method == "HEAD";
            (handler(request), head_only)
        }
        Err(refusal) => match refusal.response() {
            Some(r) => {
                debug!(error = %refusal, "HTTP: refused");
                (Reply::Whole(r), false)
            }
            None => return,
        },
    };
    let sent = match reply {
        Reply::Whole(r) => r.write_to(&mut conn, head_only),
        Reply::Stream { head, body } => head.write_stream_head(&mut conn).map(|()| {
            // No deadline but the write's: a stream lasts as long as it is read.
            body(&mut conn, stop)
        }),
    };
    if let Err(e) = sent {
        debug!(error = %e, "HTTP: the client went away");
        return;
    }
    linger(conn);
}

/// Closes our side, then drops what the client still sends, within bounds.
fn linger(mut conn: Conn) {
    conn.shutdown_write();
    let deadline = Instant::now() + LINGER;
    let mut sink = [0u8; 8192];
    let mut drained = 0;
    while drained < LINGER_BYTES {
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() || conn.set_read_timeout(Some(left)).is_err() {
            break;
        }
        match conn.read(&mut sink) {
            Ok(n) if n > 0 => drained += n,
            _ => break,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;
    use std::net::{Shutdown, SocketAddr, TcpListener, TcpStream};

    /// A server that answers every request with its method, target and body length.
    fn echo(limits: Limits) -> (Server, SocketAddr) {
        let l = TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = l.local_addr().unwrap();
        let handler: Arc<Handler> = Arc::new(|r: Request| {
            if r.path() == "/slow" {
                std::thread::sleep(Duration::from_millis(500));
            }
            let text = format!("{} {} {}", r.method, r.target, r.body.len());
            Response::new(200, "text/plain", text).into()
        });
        (
            Server::start(Bind::Tcp(l), "test-http", limits, handler).unwrap(),
            addr,
        )
    }

    const LIMITS: Limits = Limits {
        max_connections: 4,
        max_body: 1000,
        read_deadline: Duration::from_millis(300),
    };

    /// Sends `bytes`, hangs up its side if `hang_up`, and reads the answer: status and body.
    fn ask(addr: SocketAddr, bytes: &[u8], hang_up: bool) -> (u16, String) {
        answer(send(addr, bytes, hang_up))
    }

    /// A connection with `bytes` sent on it (the request, as far as the test writes it).
    fn send(addr: SocketAddr, bytes: &[u8], hang_up: bool) -> TcpStream {
        let mut s = TcpStream::connect(addr).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        let _ = s.write_all(bytes);
        if hang_up {
            s.shutdown(Shutdown::Write).unwrap();
        }
        s
    }

    /// The status and body the server answers on `s`.
    fn answer(mut s: TcpStream) -> (u16, String) {
        let mut out = Vec::new();
        let _ = s.read_to_end(&mut out);
        let text = String::from_utf8_lossy(&out).into_owned();
        let status = text
            .split_whitespace()
            .nth(1)
            .and_then(|s| s.parse().ok())
            .unwrap_or(0);
        let body = text
            .split_once("\r\n\r\n")
            .map_or("", |(_, b)| b)
            .to_string();
        (status, body)
    }

    fn error_of(body: &str) -> String {
        let v: serde_json::Value =
            serde_json::from_str(body).unwrap_or_else(|e| panic!("{e}: {body:?}"));
        v["error"]
            .as_str()
            .unwrap_or_else(|| panic!("{v}"))
            .to_string()
    }

    #[test]
    fn a_length_past_memory_is_refused_unread_and_the_server_goes_on() {
        let (_server, addr) = echo(LIMITS);
        let (status, body) = ask(
            addr,
            b"POST /x HTTP/1.1\r\nContent-Length: 4981505845524803987\r\n\r\n{}",
            true,
        );
        assert_eq!(status, 413, "{body}");
        assert!(error_of(&body).contains("over 1000 bytes"), "{body}");
        // Announced and sent, past the limit, the client not hanging up: still answered.
        let mut big = b"POST /x HTTP/1.1\r\nContent-Length: 300000\r\n\r\n".to_vec();
        big.resize(big.len() + 300_000, b'x');
        assert_eq!(ask(addr, &big, false).0, 413);
        let (status, body) = ask(
            addr,
            b"POST /y?q HTTP/1.1\r\nContent-Length: 3\r\n\r\nabc",
            false,
        );
        assert_eq!((status, body.as_str()), (200, "POST /y?q 3"));
    }

    #[test]
    fn chunked_bodies_are_decoded_under_the_same_limit() {
        let (_server, addr) = echo(LIMITS);
        let (status, body) = ask(
            addr,
            b"POST /c HTTP/1.1\r\nTransfer-Encoding: chunked\r\n\r\n5;x=1\r\nhello\r\n10\r\n0123456789abcdef\r\n0\r\nT: 1\r\n\r\n",
            false,
        );
        assert_eq!((status, body.as_str()), (200, "POST /c 21"));
        let mut big = b"POST /c HTTP/1.1\r\nTransfer-Encoding: chunked\r\n\r\n".to_vec();
        for _ in 0..3 {
            big.extend_from_slice(b"190\r\n");
            big.resize(big.len() + 400, b'x');
            big.extend_from_slice(b"\r\n");
        }
        big.extend_from_slice(b"0\r\n\r\n");
        let (status, body) = ask(addr, &big, false);
        assert_eq!(status, 413, "{body}");
        // A chunk size near u64::MAX after a first chunk: refused, not wrapped past the limit.
        let (status, body) = ask(
            addr,
            b"POST /c HTTP/1.1\r\nTransfer-Encoding: chunked\r\n\r\n1\r\nx\r\nffffffffffffffff\r\nyyyy",
            true,
        );
        assert_eq!(status, 413, "{body}");
        for (bad, why) in [
            (&b"zz\r\n"[..], "chunk size"),
            (b"3\r\nabcdef\r\n0\r\n\r\n", "longer than its size"),
        ] {
            let mut req = b"POST /c HTTP/1.1\r\nTransfer-Encoding: chunked\r\n\r\n".to_vec();
            req.extend_from_slice(bad);
            let (status, body) = ask(addr, &req, true);
            assert_eq!(status, 400, "{body}");
            assert!(error_of(&body).contains(why), "{body}");
        }
    }

    #[test]
    fn malformed_heads_get_a_json_message_naming_what_is_wrong() {
        let (_server, addr) = echo(LIMITS);
        for (req, status, why) in [
            (&b"GET /x\r\nHost: a\r\n\r\n"[..], 400, "request line"),
            (
                b"GET /x HTTP/1.1\r\nno colon here\r\n\r\n",
                400,
                "without a colon",
            ),
            (
                b"GET /x HTTP/1.1\r\nContent-Length: 12abc\r\n\r\n",
                400,
                "Content-Length",
            ),
            (
                b"GET /x HTTP/1.1\r\nContent-Length: 1\r\nContent-Length: 2\r\n\r\nab",
                400,
                "Content-Length",
            ),
            (
                b"POST /x HTTP/1.1\r\nTransfer-Encoding: chunked\r\nContent-Length: 5\r\n\r\n",
                400,
                "both",
            ),
            (
                b"POST /x HTTP/1.1\r\nTransfer-Encoding: gzip\r\n\r\n",
                501,
                "gzip",
            ),
            (
                b"POST /x HTTP/1.1\r\nExpect: 200-ok\r\nContent-Length: 1\r\n\r\nx",
                417,
                "200-ok",
            ),
            (
                b"POST /x HTTP/1.1\r\nContent-Length: 10\r\n\r\nabc",
                400,
                "after 3 of its 10",
            ),
        ] {
            let (got, body) = ask(addr, req, true);
            assert_eq!(got, status, "{}: {body}", String::from_utf8_lossy(req));
            assert!(error_of(&body).contains(why), "{body}");
        }
        let mut long = b"GET /x HTTP/1.1\r\nX: ".to_vec();
        long.resize(HEAD_LIMIT + 10, b'a');
        assert_eq!(ask(addr, &long, true).0, 431);
        // Cut short before the blank line: nobody to answer.
        assert_eq!(
            ask(addr, b"GET /x HTTP/1.1\r\nHo", true),
            (0, String::new())
        );
        // Bytes past ASCII in a value are let through (obs-text), not a reason to refuse.
        assert_eq!(
            ask(addr, "GET /e HTTP/1.1\r\nX: café\r\n\r\n".as_bytes(), true).0,
            200
        );
    }

    #[test]
    fn a_slow_client_is_answered_408_at_its_deadline() {
        let (_server, addr) = echo(LIMITS);
        let t = Instant::now();
        let mut s = TcpStream::connect(addr).unwrap();
        s.write_all(b"POST /x HTTP/1.1\r\nContent-Length: 5\r\n\r\nab")
            .unwrap();
        let mut out = String::new();
        s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        let _ = s.read_to_string(&mut out);
        assert!(out.starts_with("HTTP/1.1 408"), "{out}");
        assert!(
            out.contains("the body did not arrive within 300ms"),
            "{out}"
        );
        assert!(t.elapsed() < Duration::from_secs(2), "{:?}", t.elapsed());
    }

    #[test]
    fn past_the_connection_bound_a_503_at_once_then_room_again() {
        let (_server, addr) = echo(LIMITS);
        // Four requests being answered (half a second each) hold the four places. They
        // connect first, from this thread: the listener accepts in the order the kernel
        // queued the connections, so the fifth is counted after them however slow the
        // machine is to run the threads that read their answers.
        let held: Vec<_> = (0..4)
            .map(|_| send(addr, b"GET /slow HTTP/1.1\r\n\r\n", false))
            .map(|s| std::thread::spawn(move || answer(s)))
            .collect();
        let (status, body) = ask(addr, b"GET /x HTTP/1.1\r\n\r\n", false);
        assert_eq!(status, 503, "{body}");
        assert!(error_of(&body).contains("4 connections"), "{body}");
        for h in held {
            assert_eq!(h.join().unwrap().0, 200);
        }
        assert_eq!(ask(addr, b"GET /x HTTP/1.1\r\n\r\n", false).0, 200);
    }

    #[test]
    fn expect_100_continue_is_told_to_go_on() {
        let (_server, addr) = echo(LIMITS);
        let mut s = TcpStream::connect(addr).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        s.write_all(b"POST /x HTTP/1.1\r\nExpect: 100-continue\r\nContent-Length: 2\r\n\r\n")
            .unwrap();
        let mut interim = [0u8; 25];
        s.read_exact(&mut interim).unwrap();
        assert_eq!(&interim, b"HTTP/1.1 100 Continue\r\n\r\n");
        s.write_all(b"ok").unwrap();
        let mut out = String::new();
        let _ = s.read_to_string(&mut out);
        assert!(
            out.starts_with("HTTP/1.1 200") && out.ends_with("POST /x 2"),
            "{out}"
        );
    }

    #[test]
    fn dropping_the_server_stops_it() {
        let (server, addr) = echo(LIMITS);
        drop(server);
        // The listener went with the accept thread, which the drop joined.
        assert!(TcpStream::connect(addr).is_err());
    }
}
