//! Framing: turning a byte stream (with reads that split or coalesce messages) into
//! newline-terminated lines, with bounded memory, and a blocking reader that survives
//! read timeouts.

use std::collections::VecDeque;
use std::io::{self, Read};
use std::time::Instant;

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

    /// Whether an unfinished line is held or being discarded: the peer stopped mid-line.
    pub fn is_mid_line(&self) -> bool {
        self.discarding || !self.partial.is_empty()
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

    /// Whether the peer stopped in the middle of a line (see [`LineBuffer::is_mid_line`]).
    pub fn is_mid_line(&self) -> bool {
        self.buffer.is_mid_line()
    }

    /// Reads until one line (or one bad-line error) is available. Lines already buffered
    /// are returned without touching the inner reader.
    ///
    /// A peer that streams bytes without ever ending a line keeps this call reading; use
    /// [`LineReader::read_line_until`] where a thread must get control back.
    pub fn read_line(&mut self) -> Result<String, ReadError> {
        self.read_line_until(None)
    }

    /// As [`LineReader::read_line`], but once `deadline` has passed it stops asking the
    /// inner reader for more and returns a timeout (`TimedOut`), even while bytes keep
    /// arriving. Each single read still waits up to the inner reader's own timeout, so the
    /// caller bounds that too.
    pub fn read_line_until(&mut self, deadline: Option<Instant>) -> Result<String, ReadError> {
        loop {
            if let Some(item) = self.buffer.next_line() {
                return item.map_err(ReadError::Wire);
            }
            if deadline.is_some_and(|d| Instant::now() >= d) {
                return Err(ReadError::Io(io::ErrorKind::TimedOut.into()));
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

/// For tests of the readers: a reader that hands out one chunk per read (split further if
/// the read buffer is smaller), then end of file.
#[cfg(test)]
pub(crate) mod chunked {
    use std::collections::VecDeque;
    use std::io::{self, Read};

    pub struct Chunks(pub VecDeque<Vec<u8>>);

    impl Read for Chunks {
        fn read(&mut self, out: &mut [u8]) -> io::Result<usize> {
            let Some(mut chunk) = self.0.pop_front() else {
                return Ok(0);
            };
            let n = chunk.len().min(out.len());
            out[..n].copy_from_slice(&chunk[..n]);
            if n < chunk.len() {
                self.0.push_front(chunk.split_off(n));
            }
            Ok(n)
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

    #[test]
    fn read_line_until_returns_while_bytes_keep_coming() {
        /// Never ends a line and never runs dry: a hostile peer.
        struct Firehose;
        impl Read for Firehose {
            fn read(&mut self, out: &mut [u8]) -> io::Result<usize> {
                out.fill(b'z');
                Ok(out.len())
            }
        }
        let mut r = LineReader::new(Firehose);
        let deadline = Instant::now() + std::time::Duration::from_millis(20);
        match r.read_line_until(Some(deadline)) {
            Err(ReadError::Wire(WireError::TooLong { .. })) => {}
            other => panic!("expected the over-long line first, got {other:?}"),
        }
        let err = r.read_line_until(Some(deadline)).unwrap_err();
        assert!(err.is_timeout(), "{err:?}");
        assert!(Instant::now() >= deadline);
        assert!(r.is_mid_line());
        assert!(r.pending_bytes() <= MAX_LINE_BYTES + 1);
    }
}

/// Property tests: any bytes, cut into any chunks, frame the same way, and the way an
/// independent model of the framing rules says.
#[cfg(test)]
mod props {
    use super::*;
    use proptest::prelude::*;

    /// A framed item with the length of an over-long line left out: that length is the
    /// count seen when the limit was crossed, which depends on how the bytes were cut.
    #[derive(Debug, Clone, PartialEq)]
    enum Item {
        Line(String),
        TooLong,
        Other(WireError),
    }

    fn norm(item: Result<String, WireError>) -> Item {
        match item {
            Ok(line) => Item::Line(line),
            Err(WireError::TooLong { .. }) => Item::TooLong,
            Err(e) => Item::Other(e),
        }
    }

    /// The framing rules written out plainly, from the whole input at once.
    fn model(bytes: &[u8]) -> Vec<Item> {
        let mut pieces: Vec<&[u8]> = bytes.split(|&b| b == b'\n').collect();
        let unfinished = pieces.pop().unwrap_or_default();
        let mut out = Vec::new();
        for piece in pieces {
            let line = piece.strip_suffix(b"\r").unwrap_or(piece);
            out.push(if line.len() > MAX_LINE_BYTES {
                Item::TooLong
            } else {
                match std::str::from_utf8(line) {
                    Ok(s) => Item::Line(s.to_string()),
                    Err(_) => Item::Other(WireError::InvalidUtf8(snippet(
                        &String::from_utf8_lossy(line),
                    ))),
                }
            });
        }
        if unfinished.len() > MAX_LINE_BYTES + 1 {
            out.push(Item::TooLong);
        }
        out
    }

    /// Bytes that hit the interesting places: line ends, lone `\r`, lines near the limit,
    /// split multi-byte characters, real messages, and plain noise.
    fn stream() -> impl Strategy<Value = Vec<u8>> {
        prop::collection::vec(
            prop_oneof![
                6 => any::<u8>().prop_map(|b| vec![b]),
                3 => Just(b"\n".to_vec()),
                1 => Just(b"\r\n".to_vec()),
                1 => Just(b"\r".to_vec()),
                1 => (MAX_LINE_BYTES - 3..MAX_LINE_BYTES + 4).prop_map(|n| vec![b'x'; n]),
                1 => Just(b"Rover,12.5,40.25;\n".to_vec()),
                1 => Just("\u{e9}\u{1F697}".as_bytes().to_vec()),
            ],
            0..48,
        )
        .prop_map(|v| v.concat())
    }

    /// Cuts `bytes` into chunks of the given sizes, cycling through them.
    fn chunked<'a>(bytes: &'a [u8], sizes: &[usize]) -> Vec<&'a [u8]> {
        let mut out = Vec::new();
        let mut rest = bytes;
        let mut i = 0;
        while !rest.is_empty() {
            let n = sizes[i % sizes.len()].min(rest.len());
            out.push(&rest[..n]);
            rest = &rest[n..];
            i += 1;
        }
        out
    }

    use super::chunked::Chunks;

    proptest! {
        #![proptest_config(crate::proptest_cases::cases(512, "tests/fixtures/proptest/wire-line.txt"))]

        #[test]
        fn framing_ignores_chunking_and_matches_the_model(
            bytes in stream(),
            sizes in prop::collection::vec(1usize..6000, 1..8),
        ) {
            let mut whole = LineBuffer::new();
            whole.push(&bytes);
            let at_once: Vec<Item> = std::iter::from_fn(|| whole.next_line()).map(norm).collect();
            prop_assert_eq!(&at_once, &model(&bytes));

            let mut pieces = LineBuffer::new();
            let mut in_pieces = Vec::new();
            for chunk in chunked(&bytes, &sizes) {
                pieces.push(chunk);
                prop_assert!(pieces.partial.len() <= MAX_LINE_BYTES + 1);
                in_pieces.extend(std::iter::from_fn(|| pieces.next_line()).map(norm));
            }
            prop_assert_eq!(&in_pieces, &at_once);
        }

        #[test]
        fn reader_over_any_chunking_yields_the_model(
            bytes in stream(),
            sizes in prop::collection::vec(1usize..9000, 1..8),
        ) {
            let chunks = chunked(&bytes, &sizes).into_iter().map(<[u8]>::to_vec).collect();
            let mut r = LineReader::new(Chunks(chunks));
            let mut got = Vec::new();
            loop {
                match r.read_line() {
                    Ok(line) => got.push(Item::Line(line)),
                    Err(ReadError::Wire(e)) => got.push(norm(Err(e))),
                    Err(ReadError::Closed) => break,
                    Err(e) => panic!("unexpected {e:?}"),
                }
            }
            prop_assert_eq!(got, model(&bytes));
        }
    }
}
