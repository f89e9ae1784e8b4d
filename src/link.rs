//! One client socket to a simulator channel: request/reply with timeouts and a minimum gap between messages.
//!
//! Every read and write has a timeout, and a request never waits past the link's deadline
//! (the end of the current tick), so a thread that owns a link always gets control back.
//! Lines that are not the reply asked for are logged (within a budget), counted and skipped.
use std::io::{self, Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::time::{Duration, Instant};

use tracing::{debug, warn};

use crate::wire::{LineReader, LogBudget, ReadError, Reply, Request, WireError};

/// Causes are in the messages, not `source`s, so that `{:#}` prints each once.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    #[error("cannot connect to {addr}: {cause}")]
    Connect { addr: SocketAddr, cause: io::Error },
    #[error("write to {addr} failed: {cause}")]
    Write { addr: SocketAddr, cause: io::Error },
    #[error("no reply from {addr} to `{request}` within {timeout:?}")]
    Timeout {
        addr: SocketAddr,
        request: String,
        timeout: Duration,
    },
    #[error("{addr} closed the connection")]
    Closed { addr: SocketAddr },
    #[error("read from {addr} failed: {cause}")]
    Read { addr: SocketAddr, cause: io::Error },
}

/// Shortest socket read timeout; `set_read_timeout` refuses zero.
const MIN_READ_WAIT: Duration = Duration::from_millis(1);

pub struct Link {
    addr: SocketAddr,
    writer: TcpStream,
    reader: LineReader<TcpStream>,
    /// Real Unity mangles two messages that arrive in one read, so writes are spaced.
    min_gap: Duration,
    last_write: Option<Instant>,
    /// Longest wait for one reply.
    timeout: Duration,
    /// No request waits past this instant (the end of the tick), whatever its own timeout.
    deadline: Option<Instant>,
    /// Set when a request gave up waiting: its reply may still come, and must not be taken
    /// for the reply to the next request, so what has arrived is dropped before that one.
    desync: bool,
    /// Lines skipped since the last `take_skipped`, for the owner's counters.
    skipped: u64,
    /// Bad lines get a log line each only up to a budget.
    log_budget: LogBudget,
}

impl Link {
    /// Connects, retrying until `connect_for` has passed (an external simulator may still be starting).
    pub fn connect(
        addr: SocketAddr,
        timeout: Duration,
        min_gap: Duration,
        connect_for: Duration,
    ) -> Result<Link, LinkError> {
        let deadline = Instant::now() + connect_for;
        loop {
            match Link::connect_once(addr, timeout, min_gap, timeout) {
                Ok(link) => return Ok(link),
                Err(e) if Instant::now() >= deadline => return Err(e),
                Err(_) => std::thread::sleep(Duration::from_millis(50)),
            }
        }
    }

    /// One connection attempt that waits at most `connect_timeout`.
    pub fn connect_once(
        addr: SocketAddr,
        timeout: Duration,
        min_gap: Duration,
        connect_timeout: Duration,
    ) -> Result<Link, LinkError> {
        let err = |cause| LinkError::Connect { addr, cause };
        let stream =
            TcpStream::connect_timeout(&addr, connect_timeout.max(MIN_READ_WAIT)).map_err(err)?;
        // Connecting to a local port nobody listens on can, rarely, connect the socket to
        // itself (TCP simultaneous open) when the kernel picks that port as the source. The
        // "simulator" would then echo our own requests, and the port would be taken from the
        // simulator when it comes back.
        if stream.local_addr().ok() == Some(addr) {
            return Err(err(io::Error::new(
                io::ErrorKind::AddrInUse,
                "connected to itself: nothing listens there",
            )));
        }
        let setup = |s: &TcpStream| -> io::Result<()> {
            s.set_nodelay(true)?;
            s.set_read_timeout(Some(timeout.max(MIN_READ_WAIT)))?;
            s.set_write_timeout(Some(timeout.max(MIN_READ_WAIT)))
        };
        setup(&stream).map_err(err)?;
        let reader = stream.try_clone().map_err(err)?;
        Ok(Link {
            addr,
            writer: stream,
            reader: LineReader::new(reader),
            min_gap,
            last_write: None,
            timeout,
            deadline: None,
            desync: false,
            skipped: 0,
            log_budget: LogBudget::default(),
        })
    }

    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// No request waits past `deadline` (`None`: only each request's own timeout counts).
    pub fn set_deadline(&mut self, deadline: Option<Instant>) {
        self.deadline = deadline;
    }

    /// Lines skipped (not the reply asked for) since the last call.
    pub fn take_skipped(&mut self) -> u64 {
        std::mem::take(&mut self.skipped)
    }

    /// Sends one message (an action with no reply).
    pub fn send(&mut self, request: &Request) -> Result<(), LinkError> {
        if self.desync {
            self.drop_late_replies()?;
        }
        if let Some(last) = self.last_write {
            let since = last.elapsed();
            if since < self.min_gap {
                std::thread::sleep(self.min_gap - since);
            }
        }
        let line = request.to_line();
        self.writer
            .write_all(line.as_bytes())
            .map_err(|cause| LinkError::Write {
                addr: self.addr,
                cause,
            })?;
        self.last_write = Some(Instant::now());
        Ok(())
    }

    /// Sends a request and waits for the reply of the same instance; other lines are logged,
    /// counted and skipped. Waits at most the link's timeout, and never past its deadline.
    pub fn request(&mut self, request: &Request) -> Result<Reply, LinkError> {
        let own = Instant::now() + self.timeout;
        let deadline = self.deadline.map_or(own, |d| d.min(own));
        // Out of time already: asking would only leave a reply behind for the next request.
        if Instant::now() >= deadline {
            return Err(self.timed_out(request));
        }
        self.send(request)?;
        self.reply(request)
    }

    /// Waits for the reply to a request already sent (callers that pipeline several requests).
    pub fn reply(&mut self, request: &Request) -> Result<Reply, LinkError> {
        self.await_reply(request)
    }

    /// Sends both requests, then waits for both replies, in order. With no gap to keep this
    /// is one round trip instead of two; with a gap the writes are spaced as ever. A
    /// connection answers in order, so each reply is the one of its request.
    pub fn request_two(
        &mut self,
        first: &Request,
        second: &Request,
    ) -> Result<(Reply, Reply), LinkError> {
        // As `request`: out of time already, asking would only leave replies behind.
        let own = Instant::now() + self.timeout;
        if Instant::now() >= self.deadline.map_or(own, |d| d.min(own)) {
            return Err(self.timed_out(first));
        }
        if self.min_gap.is_zero() {
            // Nothing to space: one write, one segment, one wake-up of the simulator.
            if self.desync {
                self.drop_late_replies()?;
            }
            let lines = first.to_line() + &second.to_line();
            self.writer
                .write_all(lines.as_bytes())
                .map_err(|cause| LinkError::Write {
                    addr: self.addr,
                    cause,
                })?;
            self.last_write = Some(Instant::now());
        } else {
            self.send(first)?;
            self.send(second)?;
        }
        let a = self.await_reply(first)?;
        let b = self.await_reply(second)?;
        Ok((a, b))
    }

    /// Waits for the reply to `request`, already sent; other lines are logged and skipped.
    fn await_reply(&mut self, request: &Request) -> Result<Reply, LinkError> {
        let instance = match request {
            Request::Call { instance, .. } => instance.as_str(),
            Request::Ready => "",
        };
        let addr = self.addr;
        let mut skipped = 0;
        let budget = &mut self.log_budget;
        let own = Instant::now() + self.timeout;
        let deadline = self.deadline.map_or(own, |d| d.min(own));
        let result = await_reply(&mut self.reader, instance, deadline, |line, why| {
            skipped += 1;
            if let Some(left_out) = budget.admit(Instant::now()) {
                warn!(rover = instance, %addr, line = %line, %why, left_out, "bad reply from the simulator; skipped");
            }
        });
        self.skipped += skipped;
        match result {
            Ok(reply) => Ok(reply),
            Err(AwaitError::Closed) => Err(LinkError::Closed { addr }),
            Err(AwaitError::Timeout) => {
                self.desync = true;
                Err(self.timed_out(request))
            }
            Err(AwaitError::Io(cause)) => Err(LinkError::Read { addr, cause }),
        }
    }

    fn timed_out(&self, request: &Request) -> LinkError {
        LinkError::Timeout {
            addr: self.addr,
            request: request.to_string(),
            timeout: self.timeout,
        }
    }

    /// Reads one raw line (the confirmation after `ready`), or `None` if none came in time
    /// (within the link's timeout, and before its deadline).
    pub fn read_raw_line(&mut self) -> Result<Option<String>, LinkError> {
        let own = Instant::now() + self.timeout;
        let deadline = self.deadline.map_or(own, |d| d.min(own));
        set_wait(self.reader.get_ref(), deadline);
        match self.reader.read_line_until(Some(deadline)) {
            Ok(line) => Ok(Some(line)),
            Err(e) if e.is_timeout() => Ok(None),
            Err(ReadError::Wire(_)) => Ok(None),
            Err(ReadError::Closed) => Err(LinkError::Closed { addr: self.addr }),
            Err(ReadError::Io(cause)) => Err(LinkError::Read {
                addr: self.addr,
                cause,
            }),
        }
    }

    /// Closes the connection gracefully: no more writes (the peer sees end of file after
    /// everything sent, the final stop included), then reads until the peer closes too,
    /// at most `within`. Closing with unread data would send a reset instead, which may
    /// make the peer drop lines it has not handled yet.
    pub fn close(mut self, within: Duration) {
        let _ = self.writer.shutdown(std::net::Shutdown::Write);
        let deadline = Instant::now() + within;
        loop {
            set_wait(self.reader.get_ref(), deadline);
            match self.reader.read_line_until(Some(deadline)) {
                Ok(_) | Err(ReadError::Wire(_)) => {}
                Err(e) if e.is_timeout() && Instant::now() < deadline => {}
                Err(_) => break,
            }
        }
    }

    /// Drops whatever has already arrived (late replies to requests that timed out).
    fn drop_late_replies(&mut self) -> Result<(), LinkError> {
        let addr = self.addr;
        let stream = self.reader.get_ref();
        stream
            .set_nonblocking(true)
            .map_err(|cause| LinkError::Read { addr, cause })?;
        let mut dropped = 0u32;
        // Bounded: a peer that streams faster than we drain must not keep us here.
        let until = Instant::now() + Duration::from_millis(5);
        let outcome = loop {
            match self.reader.read_line_until(Some(until)) {
                Ok(_) | Err(ReadError::Wire(_)) => dropped += 1,
                Err(e) if e.is_timeout() => break Ok(()),
                Err(ReadError::Closed) => break Err(LinkError::Closed { addr }),
                Err(ReadError::Io(cause)) => break Err(LinkError::Read { addr, cause }),
            }
        };
        let restored = self.reader.get_ref().set_nonblocking(false);
        outcome?;
        restored.map_err(|cause| LinkError::Read { addr, cause })?;
        if dropped > 0 {
            debug!(%addr, dropped, "dropped late replies");
        }
        self.desync = false;
        Ok(())
    }
}

/// Sets a socket's read timeout to what is left until `deadline`, so one blocking read
/// cannot outlast it.
fn set_wait(stream: &TcpStream, deadline: Instant) {
    let left = deadline
        .saturating_duration_since(Instant::now())
        .max(MIN_READ_WAIT);
    // Failing to shorten the timeout only means waiting up to the socket's own timeout.
    let _ = stream.set_read_timeout(Some(left));
}

/// A reader that can bound its next blocking read; a plain `Read` (as in tests) cannot.
pub trait Wait {
    fn wait_until(&self, deadline: Instant);
}

impl Wait for TcpStream {
    fn wait_until(&self, deadline: Instant) {
        set_wait(self, deadline);
    }
}

/// Why [`await_reply`] returned without a reply.
#[derive(Debug, thiserror::Error)]
pub enum AwaitError {
    #[error("no reply before the deadline")]
    Timeout,
    #[error("the peer closed the connection")]
    Closed,
    #[error("read failed: {0}")]
    Io(io::Error),
}

/// The daemon's reader: reads lines until one is a well-formed reply for `instance`, or the
/// deadline passes (a timeout error), or the stream ends or fails. Every other line is
/// handed to `skipped` with the reason; none of them ends the wait.
pub fn await_reply<R: Read + Wait>(
    reader: &mut LineReader<R>,
    instance: &str,
    deadline: Instant,
    mut skipped: impl FnMut(&str, &WireError),
) -> Result<Reply, AwaitError> {
    loop {
        reader.get_ref().wait_until(deadline);
        match reader.read_line_until(Some(deadline)) {
            // A confirmation of `ready` that came after its wait gave up: not a bad reply.
            Ok(line) if line == "ready" => {}
            Ok(line) => match Reply::parse(&line) {
                Ok(reply) if reply.instance == instance => return Ok(reply),
                Ok(reply) => skipped(
                    &line,
                    &WireError::WrongInstance {
                        expected: instance.to_string(),
                        got: reply.instance,
                    },
                ),
                Err(e) => skipped(&crate::wire::message::snippet(&line), &e),
            },
            Err(ReadError::Wire(e)) => skipped("", &e),
            Err(e) if e.is_timeout() => {
                if Instant::now() >= deadline {
                    return Err(AwaitError::Timeout);
                }
            }
            Err(ReadError::Closed) => return Err(AwaitError::Closed),
            Err(ReadError::Io(e)) => return Err(AwaitError::Io(e)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::net::TcpListener;

    #[test]
    fn a_late_reply_is_not_taken_for_the_next_one() -> io::Result<()> {
        let listener = TcpListener::bind("127.0.0.1:0")?;
        let addr = listener.local_addr()?;
        let mut link = Link::connect_once(
            addr,
            Duration::from_millis(50),
            Duration::ZERO,
            Duration::from_secs(1),
        )
        .unwrap();
        let (mut server, _) = listener.accept()?;
        let gps = Request::call("Rover", crate::wire::Action::Gps);
        // No reply in time.
        assert!(matches!(link.request(&gps), Err(LinkError::Timeout { .. })));
        // The reply to the first request arrives late, then the reply to the second.
        server.write_all(b"Rover,1,1;\n")?;
        std::thread::sleep(Duration::from_millis(20));
        let mut asked = [0u8; 64];
        let t = Instant::now();
        std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(10));
            let _ = server.read(&mut asked);
            let _ = server.write_all(b"Rover,2,2;\n");
            std::thread::sleep(Duration::from_millis(200));
        });
        let reply = link.request(&gps).unwrap();
        assert_eq!(reply.values, vec![2.0, 2.0], "took the late reply");
        assert!(t.elapsed() < Duration::from_millis(50));
        Ok(())
    }

    #[test]
    fn a_request_past_the_deadline_is_not_sent() -> io::Result<()> {
        let listener = TcpListener::bind("127.0.0.1:0")?;
        let mut link = Link::connect_once(
            listener.local_addr()?,
            Duration::from_millis(500),
            Duration::ZERO,
            Duration::from_secs(1),
        )
        .unwrap();
        let (server, _) = listener.accept()?;
        link.set_deadline(Some(Instant::now()));
        let t = Instant::now();
        let r = link.request(&Request::call("Rover", crate::wire::Action::Gps));
        assert!(matches!(r, Err(LinkError::Timeout { .. })), "{r:?}");
        assert!(t.elapsed() < Duration::from_millis(20));
        server.set_nonblocking(true)?;
        let mut buf = [0u8; 16];
        let read = (&server).read(&mut buf);
        assert!(
            matches!(&read, Err(e) if e.kind() == io::ErrorKind::WouldBlock),
            "{read:?}"
        );
        Ok(())
    }
}

/// Property tests of the daemon's reader: any bytes, in any chunking, before a good reply.
#[cfg(test)]
mod props {
    use super::*;
    use proptest::prelude::*;
    use std::collections::VecDeque;

    use crate::wire::line::chunked::Chunks;

    impl Wait for Chunks {
        fn wait_until(&self, _: Instant) {}
    }

    fn junk() -> impl Strategy<Value = Vec<u8>> {
        prop::collection::vec(
            prop_oneof![
                4 => any::<u8>().prop_map(|b| vec![b]),
                2 => Just(b"\n".to_vec()),
                1 => Just(b"Rover,NaN,1;\n".to_vec()),
                1 => Just(b"Rover,1,2\n".to_vec()),
                1 => Just(b"Follower2,1,2;\n".to_vec()),
                1 => Just(b"Rover,inf;\n".to_vec()),
                1 => Just(vec![b'x'; 5000]),
            ],
            0..32,
        )
        .prop_map(|v| v.concat())
    }

    proptest! {
        #![proptest_config(crate::proptest_cases::cases(512, "tests/fixtures/proptest/link.txt"))]

        /// The reader returns the first well-formed reply for the instance that framing
        /// yields, whatever came before it and however it was cut; bad lines are reported,
        /// never fatal.
        #[test]
        fn finds_the_reply_behind_any_junk(
            junk in junk(),
            sizes in prop::collection::vec(1usize..6000, 1..6),
        ) {
            let mut bytes = junk.clone();
            bytes.extend_from_slice(b"\nRover,12.5,40.25;\n");
            // What framing yields, all at once, is the oracle.
            let mut whole = crate::wire::LineBuffer::new();
            whole.push(&bytes);
            let expected = std::iter::from_fn(|| whole.next_line())
                .filter_map(|l| l.ok())
                .filter_map(|l| Reply::parse(&l).ok())
                .find(|r| r.instance == "Rover");
            let mut chunks = VecDeque::new();
            let mut rest = &bytes[..];
            let mut i = 0;
            while !rest.is_empty() {
                let n = sizes[i % sizes.len()].min(rest.len());
                chunks.push_back(rest[..n].to_vec());
                rest = &rest[n..];
                i += 1;
            }
            let mut reader = LineReader::new(Chunks(chunks));
            let mut bad = 0;
            let got = await_reply(
                &mut reader,
                "Rover",
                Instant::now() + Duration::from_secs(5),
                |_, _| bad += 1,
            );
            prop_assert_eq!(got.ok(), expected);
            prop_assert!(reader.pending_bytes() <= 2 * crate::wire::MAX_LINE_BYTES + 2);
        }
    }
}

#[cfg(test)]
mod pipelining {
    use super::*;
    use crate::wire::Action;
    use std::io::{BufRead, BufReader};
    use std::net::TcpListener;

    /// The peer reads both requests before it answers either: a client that waited for the
    /// first reply before sending the second request would time out here.
    #[test]
    fn request_two_sends_both_before_reading() {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = listener.local_addr().unwrap();
        let peer = std::thread::spawn(move || {
            let (stream, _) = listener.accept().unwrap();
            let mut w = stream.try_clone().unwrap();
            let mut lines = BufReader::new(stream).lines();
            let first = lines.next().unwrap().unwrap();
            let second = lines.next().unwrap().unwrap();
            w.write_all(b"Rover,1.5,2.5;\nRover,90;\n").unwrap();
            (first, second)
        });
        let mut link = Link::connect(
            addr,
            Duration::from_secs(2),
            Duration::ZERO,
            Duration::from_secs(2),
        )
        .unwrap();
        let (a, b) = link
            .request_two(
                &Request::call("Rover", Action::Gps),
                &Request::call("Rover", Action::GetCompass),
            )
            .unwrap();
        assert_eq!((a.values, b.values), (vec![1.5, 2.5], vec![90.0]));
        let (first, second) = peer.join().unwrap();
        assert_eq!(
            (first.as_str(), second.as_str()),
            ("Rover,GPS()", "Rover,getCompass()")
        );
    }
}
