//! One client socket to a simulator channel: request/reply with timeouts and a minimum gap between messages.
use std::io::{self, Write};
use std::net::{SocketAddr, TcpStream};
use std::time::{Duration, Instant};

use tracing::warn;

use crate::wire::{LineReader, ReadError, Reply, Request};

#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    #[error("cannot connect to {addr}: {source}")]
    Connect { addr: SocketAddr, source: io::Error },
    #[error("write to {addr} failed: {source}")]
    Write { addr: SocketAddr, source: io::Error },
    #[error("no reply from {addr} to `{request}` within {timeout:?}")]
    Timeout {
        addr: SocketAddr,
        request: String,
        timeout: Duration,
    },
    #[error("{addr} closed the connection")]
    Closed { addr: SocketAddr },
    #[error("read from {addr} failed: {source}")]
    Read { addr: SocketAddr, source: io::Error },
}

pub struct Link {
    addr: SocketAddr,
    writer: TcpStream,
    reader: LineReader<TcpStream>,
    /// Real Unity mangles two messages that arrive in one read, so writes are spaced.
    min_gap: Duration,
    last_write: Option<Instant>,
    /// Longest wait for one reply.
    timeout: Duration,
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
        let stream = loop {
            match TcpStream::connect_timeout(&addr, timeout) {
                Ok(s) => break s,
                Err(source) if Instant::now() >= deadline => {
                    return Err(LinkError::Connect { addr, source })
                }
                Err(_) => std::thread::sleep(Duration::from_millis(50)),
            }
        };
        let setup = |s: &TcpStream| -> io::Result<()> {
            s.set_nodelay(true)?;
            s.set_read_timeout(Some(timeout))?;
            s.set_write_timeout(Some(timeout))
        };
        setup(&stream).map_err(|source| LinkError::Connect { addr, source })?;
        let reader = stream
            .try_clone()
            .map_err(|source| LinkError::Connect { addr, source })?;
        Ok(Link {
            addr,
            writer: stream,
            reader: LineReader::new(reader),
            min_gap,
            last_write: None,
            timeout,
        })
    }

    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Sends one message (an action with no reply).
    pub fn send(&mut self, request: &Request) -> Result<(), LinkError> {
        if let Some(last) = self.last_write {
            let since = last.elapsed();
            if since < self.min_gap {
                std::thread::sleep(self.min_gap - since);
            }
        }
        let line = request.to_line();
        self.writer
            .write_all(line.as_bytes())
            .map_err(|source| LinkError::Write {
                addr: self.addr,
                source,
            })?;
        self.last_write = Some(Instant::now());
        Ok(())
    }

    /// Sends a request and waits for the reply of the same instance; other lines are logged and skipped.
    pub fn request(&mut self, request: &Request) -> Result<Reply, LinkError> {
        self.send(request)?;
        self.reply(request)
    }

    /// Waits for the reply to a request already sent (callers that pipeline several requests).
    pub fn reply(&mut self, request: &Request) -> Result<Reply, LinkError> {
        let instance = match request {
            Request::Call { instance, .. } => instance.as_str(),
            Request::Ready => "",
        };
        let deadline = Instant::now() + self.timeout;
        loop {
            match self.reader.read_line() {
                Ok(line) => match Reply::parse(&line) {
                    Ok(reply) if reply.instance == instance => return Ok(reply),
                    Ok(reply) => {
                        warn!(addr = %self.addr, expected = instance, got = %reply.instance, "reply for another instance; skipped")
                    }
                    Err(e) => warn!(addr = %self.addr, error = %e, "malformed reply; skipped"),
                },
                Err(ReadError::Wire(e)) => {
                    warn!(addr = %self.addr, error = %e, "bad line from the simulator; skipped")
                }
                Err(e) if e.is_timeout() => {}
                Err(ReadError::Closed) => return Err(LinkError::Closed { addr: self.addr }),
                Err(ReadError::Io(source)) => {
                    return Err(LinkError::Read {
                        addr: self.addr,
                        source,
                    })
                }
            }
            if Instant::now() >= deadline {
                return Err(LinkError::Timeout {
                    addr: self.addr,
                    request: request.to_string(),
                    timeout: self.timeout,
                });
            }
        }
    }

    /// Sends both requests, then waits for both replies, in order. With no gap to keep this
    /// is one round trip instead of two; with a gap the writes are spaced as ever. A
    /// connection answers in order, so each reply is the one of its request.
    pub fn request_two(
        &mut self,
        first: &Request,
        second: &Request,
    ) -> Result<(Reply, Reply), LinkError> {
        self.send(first)?;
        self.send(second)?;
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
        let deadline = Instant::now() + self.timeout;
        loop {
            match self.reader.read_line() {
                Ok(line) => match Reply::parse(&line) {
                    Ok(reply) if reply.instance == instance => return Ok(reply),
                    Ok(reply) => {
                        warn!(addr = %self.addr, expected = instance, got = %reply.instance, "reply for another instance; skipped")
                    }
                    Err(e) => warn!(addr = %self.addr, error = %e, "malformed reply; skipped"),
                },
                Err(ReadError::Wire(e)) => {
                    warn!(addr = %self.addr, error = %e, "bad line from the simulator; skipped")
                }
                Err(e) if e.is_timeout() => {}
                Err(ReadError::Closed) => return Err(LinkError::Closed { addr: self.addr }),
                Err(ReadError::Io(source)) => {
                    return Err(LinkError::Read {
                        addr: self.addr,
                        source,
                    })
                }
            }
            if Instant::now() >= deadline {
                return Err(LinkError::Timeout {
                    addr: self.addr,
                    request: request.to_string(),
                    timeout: self.timeout,
                });
            }
        }
    }

    /// Reads one raw line (the confirmation after `ready`), or `None` on timeout.
    pub fn read_raw_line(&mut self) -> Result<Option<String>, LinkError> {
        match self.reader.read_line() {
            Ok(line) => Ok(Some(line)),
            Err(e) if e.is_timeout() => Ok(None),
            Err(ReadError::Wire(_)) => Ok(None),
            Err(ReadError::Closed) => Err(LinkError::Closed { addr: self.addr }),
            Err(ReadError::Io(source)) => Err(LinkError::Read {
                addr: self.addr,
                source,
            }),
        }
    }
}

#[cfg(test)]
mod tests {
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
