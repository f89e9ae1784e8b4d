//! One accepted connection, TCP or unix, behind one type, and the listeners that make them.
use std::io::{self, Read, Write};
use std::net::{Shutdown, SocketAddr, TcpListener, TcpStream};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::PathBuf;
use std::time::Duration;

/// What a [`super::Server`] accepts on.
pub enum Bind {
    Tcp(TcpListener),
    Unix(UnixListener),
}

/// Where to connect to wake a listener blocked in `accept` (so that it sees its stop flag).
pub(super) enum Wake {
    Tcp(SocketAddr),
    Unix(PathBuf),
    /// The address could not be read: the accept thread is left to end at its next accept.
    None,
}

impl Bind {
    pub(super) fn wake(&self) -> Wake {
        match self {
            Bind::Tcp(l) => l.local_addr().map_or(Wake::None, Wake::Tcp),
            Bind::Unix(l) => l
                .local_addr()
                .ok()
                .and_then(|a| a.as_pathname().map(PathBuf::from))
                .map_or(Wake::None, Wake::Unix),
        }
    }

    pub(super) fn accept(&self) -> io::Result<Conn> {
        let conn = match self {
            Bind::Tcp(l) => Conn::Tcp(l.accept()?.0),
            Bind::Unix(l) => Conn::Unix(l.accept()?.0),
        };
        // Blocking reads with deadlines, whatever the listener's own mode.
        match &conn {
            Conn::Tcp(s) => s.set_nonblocking(false)?,
            Conn::Unix(s) => s.set_nonblocking(false)?,
        }
        Ok(conn)
    }
}

impl Wake {
    /// Connects once and lets go; true if the listener was reached.
    pub(super) fn poke(&self) -> bool {
        match self {
            Wake::Tcp(a) => TcpStream::connect_timeout(a, Duration::from_secs(1)).is_ok(),
            Wake::Unix(p) => UnixStream::connect(p).is_ok(),
            Wake::None => false,
        }
    }
}

pub enum Conn {
    Tcp(TcpStream),
    Unix(UnixStream),
}

impl Conn {
    pub(super) fn set_read_timeout(&self, t: Option<Duration>) -> io::Result<()> {
        match self {
            Conn::Tcp(s) => s.set_read_timeout(t),
            Conn::Unix(s) => s.set_read_timeout(t),
        }
    }

    pub(super) fn set_write_timeout(&self, t: Option<Duration>) -> io::Result<()> {
        match self {
            Conn::Tcp(s) => s.set_write_timeout(t),
            Conn::Unix(s) => s.set_write_timeout(t),
        }
    }

    pub(super) fn set_nonblocking(&self, yes: bool) -> io::Result<()> {
        match self {
            Conn::Tcp(s) => s.set_nonblocking(yes),
            Conn::Unix(s) => s.set_nonblocking(yes),
        }
    }

    pub(super) fn shutdown_write(&self) {
        let _ = match self {
            Conn::Tcp(s) => s.shutdown(Shutdown::Write),
            Conn::Unix(s) => s.shutdown(Shutdown::Write),
        };
    }
}

impl Read for Conn {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        match self {
            Conn::Tcp(s) => s.read(buf),
            Conn::Unix(s) => s.read(buf),
        }
    }
}

impl Write for Conn {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        match self {
            Conn::Tcp(s) => s.write(buf),
            Conn::Unix(s) => s.write(buf),
        }
    }

    fn flush(&mut self) -> io::Result<()> {
        match self {
            Conn::Tcp(s) => s.flush(),
            Conn::Unix(s) => s.flush(),
        }
    }
}
