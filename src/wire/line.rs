//! Framing: turning a byte stream (with reads that split or coalesce messages) into
//! newline-terminated lines, with bounded memory, and a blocking reader that survives
//! read timeouts.

use std::collections::VecDeque;
use std::io::{self, Read};

use super::message::{snippet, WireError, MAX_LINE_BYTES};

/// How much a [`LineReader`] asks of its inner reader at once.
const READ_CHUNK_BYTES: usize = 4096;

/// Incremental framer: bytes in, lines out. Correct under coalesced and split reads.
///
/// Bytes are framed as they are pushed, so an over-long line is dropped while it arrives
/// instead of after it has been buffered whole.
#[derive(Debug, Default)]
pub struct LineBuffer {
    /// Lines (or bad-line errors) already framed and not yet handed out, in arrival order.
    ready: VecDeque<Result<String, WireError>>,
    /// Total length of the lines in `ready`, so `pending_bytes` is O(1).
    ready_bytes: usize,
    /// The unfinished line so far. At most `MAX_LINE_BYTES + 1` bytes: the extra byte is
    /// room for a `\r` whose `\n` has not arrived yet.
    partial: Vec<u8>,
    /// Set after an over-long line has been reported, until its `\n` arrives: those bytes
    /// are dropped unseen.
    discarding: bool,
}

impl LineBuffer {
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds bytes from the stream, in order.
    pub fn push(&mut self, bytes: &[u8]) {
        let mut rest = bytes;
        while let Some(newline) = rest.iter().position(|&b| b == b'\n') {
            if self.discarding {
                // This newline ends the over-long line that was already reported.
                self.discarding = false;
                self.partial.clear();
            } else {
                self.finish_line(&rest[..newline]);
            }
            rest = &rest[newline + 1..];
        }
        if !self.discarding && !rest.is_empty() {
            self.extend_partial(rest);
        }
    }

    /// Next complete line without its '\n' (a trailing '\r' is stripped too), or an error
    /// for a bad line.
    ///
    /// A line longer than [`MAX_LINE_BYTES`] yields `Err(TooLong)` exactly once and the rest
    /// of that line (up to and including its '\n') is discarded; the buffer never holds more
    /// than `MAX_LINE_BYTES + 1` bytes of an unfinished line. Invalid UTF-8 yields
    /// `Err(InvalidUtf8)` for that line only. An empty line yields `Ok("")` (the parsers
    /// reject it). Returns `None` when no complete line is buffered.
    pub fn next_line(&mut self) -> Option<Result<String, WireError>> {
        let item = self.ready.pop_front()?;
        if let Ok(line) = &item {
            self.ready_bytes -= line.len();
        }
        Some(item)
    }

    /// Bytes held and not yet handed out: framed lines waiting in the queue plus the
    /// unfinished line. Bytes of a discarded over-long line are not held, so not counted.
    pub fn pending_bytes(&self) -> usize {
        self.ready_bytes + self.partial.len()
    }

    /// Ends the current line with `tail`, the bytes before its '\n'.
    fn finish_line(&mut self, tail: &[u8]) {
        let total = self.partial.len() + tail.len();
        let ends_with_cr = tail.last().or(self.partial.last()) == Some(&b'\r');
        let len = if ends_with_cr { total - 1 } else { total };
        // Checked before joining so a long line in one push is never copied.
        if len > MAX_LINE_BYTES {
            self.partial.clear();
            self.ready.push_back(Err(WireError::TooLong { len }));
            return;
        }
        let mut bytes = Vec::with_capacity(total);
        bytes.extend_from_slice(&self.partial);
        bytes.extend_from_slice(tail);
        bytes.truncate(len);
        // Cleared rather than taken so the next line reuses its allocation.
        self.partial.clear();
        match String::from_utf8(bytes) {
            Ok(line) => {
                self.ready_bytes += line.len();
                self.ready.push_back(Ok(line));
            }
            Err(err) => {
                let lossy = String::from_utf8_lossy(err.as_bytes());
                self.ready
                    .push_back(Err(WireError::InvalidUtf8(snippet(&lossy))));
            }
        }
    }

    /// Adds bytes of a line whose '\n' has not arrived yet.
    fn extend_partial(&mut self, bytes: &[u8]) {
        let len = self.partial.len() + bytes.len();
        if len > MAX_LINE_BYTES + 1 {
            // Report now rather than at the '\n': a peer that never sends one must still
            // be noticed, and must not make us buffer it.
            self.partial.clear();
            self.discarding = true;
            self.ready.push_back(Err(WireError::TooLong { len }));
        } else {
            self.partial.extend_from_slice(bytes);
        }
    }
}

/// Why [`LineReader::read_line`] returned without a line.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// The inner reader failed. With a read timeout this is `WouldBlock` or `TimedOut`
    /// (see [`ReadError::is_timeout`]); partial data stays buffered and the next call
    /// carries on.
    #[error("read failed: {0}")]
    Io(#[from] io::Error),
    /// The peer closed the stream (end of file). An unterminated last line is dropped:
    /// every message ends with '\n'.
    #[error("connection closed by peer")]
    Closed,
    /// One bad line; the stream is still usable.
    #[error("bad line: {0}")]
    Wire(#[from] WireError),
}

impl ReadError {
    /// Whether this is a read timeout, i.e. nothing is wrong and the caller should check
    /// its shutdown flag and call again.
    pub fn is_timeout(&self) -> bool {
        matches!(
            self,
            ReadError::Io(e) if matches!(e.kind(), io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut)
        )
    }
}

/// Blocking line reader over any `Read` (typically a `TcpStream` with a read timeout).
/// Keeps partial data across timeouts.
#[derive(Debug)]
pub struct LineReader<R> {
    inner: R,
    /// Outlives every call so a line split across a timeout is not lost.
    buffer: LineBuffer,
    /// Reused read buffer, boxed so the reader stays small to move.
    chunk: Box<[u8]>,
}

impl<R: Read> LineReader<R> {
    pub fn new(inner: R) -> Self {
        LineReader {
            inner,
            buffer: LineBuffer::new(),
            chunk: vec![0; READ_CHUNK_BYTES].into_boxed_slice(),
        }
    }

    pub fn get_ref(&self) -> &R {
        &self.inner
    }

    pub fn get_mut(&mut self) -> &mut R {
        &mut self.inner
    }

    /// Bytes received and not yet returned as lines.
    pub fn pending_bytes(&self) -> usize {
        self.buffer.pending_bytes()
    }

    /// Reads until one line (or one bad-line error) is available. Lines already buffered
    /// are returned without touching the inner reader.
    pub fn read_line(&mut self) -> Result<String, ReadError> {
        loop {
            if let Some(item) = self.buffer.next_line() {
                return item.map_err(ReadError::Wire);
            }
            match self.inner.read(&mut self.chunk) {
                Ok(0) => return Err(ReadError::Closed),
                Ok(n) => self.buffer.push(&self.chunk[..n]),
                // A signal interrupted the read; nothing was lost, so try again.
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(ReadError::Io(e)),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::message::Request;

    fn drain(buffer: &mut LineBuffer) -> Vec<Result<String, WireError>> {
        std::iter::from_fn(|| buffer.next_line()).collect()
    }

    fn ok(line: &str) -> Result<String, WireError> {
        Ok(line.to_string())
    }

    #[test]
    fn one_line_in_one_push() {
        let mut b = LineBuffer::new();
        assert_eq!(b.next_line(), None);
        b.push(b"Rover,GPS()\n");
        assert_eq!(b.pending_bytes(), "Rover,GPS()".len());
        assert_eq!(b.next_line(), Some(ok("Rover,GPS()")));
        assert_eq!(b.next_line(), None);
        assert_eq!(b.pending_bytes(), 0);
    }

    #[test]
    fn crlf_is_accepted() {
        let mut b = LineBuffer::new();
        b.push(b"Rover,GPS()\r\nready\r\n");
        assert_eq!(drain(&mut b), vec![ok("Rover,GPS()"), ok("ready")]);
        // Only one trailing '\r' belongs to the line ending; an inner one is content.
        b.push(b"a\rb\r\r\n");
        assert_eq!(drain(&mut b), vec![ok("a\rb\r")]);
    }

    #[test]
    fn crlf_split_between_pushes() {
        let mut b = LineBuffer::new();
        b.push(b"ready\r");
        assert_eq!(b.next_line(), None);
        b.push(b"\n");
        assert_eq!(b.next_line(), Some(ok("ready")));
    }

    #[test]
    fn coalesced_lines_come_out_in_order() {
        let mut b = LineBuffer::new();
        b.push(b"Rover,setLRPower(100,-100)\nRover,GPS()\n\nLeader,Distance()\nRov");
        assert_eq!(
            drain(&mut b),
            vec![
                ok("Rover,setLRPower(100,-100)"),
                ok("Rover,GPS()"),
                ok(""),
                ok("Leader,Distance()"),
            ]
        );
        assert_eq!(b.pending_bytes(), 3);
        b.push(b"er,break(30)\n");
        assert_eq!(drain(&mut b), vec![ok("Rover,break(30)")]);
    }

    #[test]
    fn split_line_pushed_byte_by_byte() {
        let mut b = LineBuffer::new();
        let text = b"Rover,setLRPower(100,-100)\r\nLeader,GPS()\n";
        let mut lines = Vec::new();
        for byte in text {
            b.push(std::slice::from_ref(byte));
            lines.extend(drain(&mut b));
        }
        assert_eq!(
            lines,
            vec![ok("Rover,setLRPower(100,-100)"), ok("Leader,GPS()")]
        );
        assert_eq!(b.pending_bytes(), 0);
    }

    #[test]
    fn empty_line_is_an_empty_string() {
        let mut b = LineBuffer::new();
        b.push(b"\n\r\n");
        assert_eq!(drain(&mut b), vec![ok(""), ok("")]);
        assert_eq!(Request::parse(""), Err(WireError::Empty));
    }

    #[test]
    fn line_of_exactly_max_bytes_is_accepted() {
        let mut b = LineBuffer::new();
        let line = "x".repeat(MAX_LINE_BYTES);
        b.push(line.as_bytes());
        b.push(b"\r");
        assert_eq!(b.pending_bytes(), MAX_LINE_BYTES + 1);
        b.push(b"\n");
        assert_eq!(drain(&mut b), vec![Ok(line)]);
    }

    #[test]
    fn over_long_line_in_one_push_then_good_line() {
        let mut b = LineBuffer::new();
        let mut input = b"before\n".to_vec();
        input.extend_from_slice(&[b'x'; MAX_LINE_BYTES + 1]);
        input.extend_from_slice(b"\nRover,GPS()\n");
        b.push(&input);
        assert_eq!(
            drain(&mut b),
            vec![
                ok("before"),
                Err(WireError::TooLong {
                    len: MAX_LINE_BYTES + 1
                }),
                ok("Rover,GPS()"),
            ]
        );
    }

    #[test]
    fn over_long_line_in_pieces_is_reported_once_then_good_line() {
        let mut b = LineBuffer::new();
        let piece = vec![b'y'; 1000];
        let mut errors = 0;
        for _ in 0..20 {
            b.push(&piece);
            for item in drain(&mut b) {
                assert_eq!(item, Err(WireError::TooLong { len: 5000 }));
                errors += 1;
            }
        }
        assert_eq!(errors, 1);
        b.push(b"tail of the long line\nLeader,GPS()\n");
        assert_eq!(drain(&mut b), vec![ok("Leader,GPS()")]);
    }

    #[test]
    fn one_megabyte_without_newline_keeps_memory_bounded() {
        let mut b = LineBuffer::new();
        let megabyte = vec![b'z'; 1 << 20];
        b.push(&megabyte);
        assert!(b.pending_bytes() <= MAX_LINE_BYTES + 1);
        assert_eq!(
            b.next_line(),
            Some(Err(WireError::TooLong { len: 1 << 20 }))
        );
        for chunk in megabyte.chunks(777) {
            b.push(chunk);
            assert!(b.pending_bytes() <= MAX_LINE_BYTES + 1);
        }
        assert_eq!(b.next_line(), None);
        assert!(b.partial.capacity() <= 2 * (MAX_LINE_BYTES + 1));
        b.push(b"\nready\n");
        assert_eq!(drain(&mut b), vec![ok("ready")]);
    }

    #[test]
    fn invalid_utf8_spoils_only_its_own_line() {
        let mut b = LineBuffer::new();
        b.push(b"ok1\nRo\xffver,GPS()\nok2\n");
        assert_eq!(
            drain(&mut b),
            vec![
                ok("ok1"),
                Err(WireError::InvalidUtf8("Ro\u{fffd}ver,GPS()".into())),
                ok("ok2"),
            ]
        );
    }

    #[test]
    fn multibyte_char_split_across_pushes_is_fine() {
        let mut b = LineBuffer::new();
        let text = "Rövér\n".as_bytes();
        b.push(&text[..2]);
        b.push(&text[2..]);
        assert_eq!(b.next_line(), Some(ok("Rövér")));
    }

    /// A reader that plays back a script of reads, then reports end of file.
    struct Scripted(VecDeque<io::Result<Vec<u8>>>);

    impl Scripted {
        fn new(steps: Vec<io::Result<&[u8]>>) -> Self {
            Scripted(steps.into_iter().map(|s| s.map(<[u8]>::to_vec)).collect())
        }
    }

    impl Read for Scripted {
        fn read(&mut self, out: &mut [u8]) -> io::Result<usize> {
            match self.0.pop_front() {
                None => Ok(0),
                Some(Err(e)) => Err(e),
                Some(Ok(bytes)) => {
                    assert!(bytes.len() <= out.len(), "script step larger than a read");
                    out[..bytes.len()].copy_from_slice(&bytes);
                    Ok(bytes.len())
                }
            }
        }
    }

    fn would_block() -> io::Result<&'static [u8]> {
        Err(io::ErrorKind::WouldBlock.into())
    }

    #[test]
    fn reader_keeps_partial_line_across_would_block() {
        let mut r = LineReader::new(Scripted::new(vec![
            Ok(b"Rover,12."),
            would_block(),
            Ok(b"5,40"),
            would_block(),
            Ok(b".25;\nLeader,13.4;\nLea"),
            Err(io::ErrorKind::TimedOut.into()),
            Err(io::ErrorKind::Interrupted.into()),
            Ok(b"der,1;\n"),
        ]));
        let first = r.read_line().unwrap_err();
        assert!(first.is_timeout(), "{first:?}");
        assert_eq!(r.pending_bytes(), "Rover,12.".len());
        assert!(r.read_line().unwrap_err().is_timeout());
        assert_eq!(r.read_line().unwrap(), "Rover,12.5,40.25;");
        // The second line is already buffered: no read needed, so no timeout yet.
        assert_eq!(r.read_line().unwrap(), "Leader,13.4;");
        assert!(r.read_line().unwrap_err().is_timeout());
        assert_eq!(r.read_line().unwrap(), "Leader,1;");
        assert!(matches!(r.read_line(), Err(ReadError::Closed)));
        assert!(r.get_ref().0.is_empty());
    }

    #[test]
    fn reader_reports_bad_line_and_carries_on() {
        let mut r = LineReader::new(Scripted::new(vec![Ok(b"\xfe\nready\n")]));
        match r.read_line() {
            Err(ReadError::Wire(WireError::InvalidUtf8(text))) => assert_eq!(text, "\u{fffd}"),
            other => panic!("expected InvalidUtf8, got {other:?}"),
        }
        assert_eq!(r.read_line().unwrap(), "ready");
        assert!(matches!(r.read_line(), Err(ReadError::Closed)));
    }

    #[test]
    fn other_io_errors_are_not_timeouts() {
        let mut r = LineReader::new(Scripted::new(vec![Err(
            io::ErrorKind::ConnectionReset.into()
        )]));
        let err = r.read_line().unwrap_err();
        assert!(matches!(&err, ReadError::Io(e) if e.kind() == io::ErrorKind::ConnectionReset));
        assert!(!err.is_timeout());
        assert!(!ReadError::Closed.is_timeout());
        assert!(!ReadError::Wire(WireError::Empty).is_timeout());
    }

    #[test]
    fn reader_over_tcp_with_read_timeout() -> io::Result<()> {
        use std::io::Write;
        use std::net::{TcpListener, TcpStream};
        use std::time::Duration;

        let listener = TcpListener::bind("127.0.0.1:0")?;
        let mut client = TcpStream::connect(listener.local_addr()?)?;
        let (server, _) = listener.accept()?;
        server.set_read_timeout(Some(Duration::from_millis(20)))?;
        let mut r = LineReader::new(server);

        assert!(r.read_line().unwrap_err().is_timeout());
        client.write_all(b"Rover,setLR")?;
        client.flush()?;
        assert!(r.read_line().unwrap_err().is_timeout());
        client.write_all(b"Power(100,-100)\n")?;
        // The second half may take longer than one timeout to arrive on a loaded machine.
        let mut line = None;
        for _ in 0..100 {
            match r.read_line() {
                Ok(l) => {
                    line = Some(l);
                    break;
                }
                Err(e) if e.is_timeout() => continue,
                Err(e) => panic!("unexpected {e:?}"),
            }
        }
        assert_eq!(line.as_deref(), Some("Rover,setLRPower(100,-100)"));
        drop(client);
        let mut closed = false;
        for _ in 0..100 {
            match r.read_line() {
                Err(ReadError::Closed) => {
                    closed = true;
                    break;
                }
                Err(e) if e.is_timeout() => continue,
                other => panic!("unexpected {other:?}"),
            }
        }
        assert!(closed);
        Ok(())
    }
}
