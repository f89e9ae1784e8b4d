//! Fuzz target for the wire parser: any bytes, cut into chunks chosen by the input itself,
//! through the framer and both message parsers. It checks what must always hold: no panic,
//! framing that does not depend on how the bytes were cut, bounded memory for an unfinished
//! line, only finite numbers, and messages that print back to text that parses the same.
#![no_main]

use convoy::wire::{LineBuffer, Reply, Request, WireError, MAX_LINE_BYTES};
use libfuzzer_sys::fuzz_target;

/// The framed items with an over-long line's length left out (it depends on the cutting).
fn normalized(buffer: &mut LineBuffer) -> Vec<Result<String, Option<WireError>>> {
    std::iter::from_fn(|| buffer.next_line())
        .map(|item| match item {
            Ok(line) => Ok(line),
            Err(WireError::TooLong { .. }) => Err(None),
            Err(e) => Err(Some(e)),
        })
        .collect()
}

fuzz_target!(|data: &[u8]| {
    let Some((&cut, bytes)) = data.split_first() else {
        return;
    };
    let mut whole = LineBuffer::new();
    whole.push(bytes);
    let at_once = normalized(&mut whole);

    let mut pieces = LineBuffer::new();
    let mut in_pieces = Vec::new();
    let mut rest = bytes;
    let mut i = 0usize;
    while !rest.is_empty() {
        // Chunk sizes from 1 byte to a few lines' worth, varying along the input.
        let n = ((cut as usize + 1) * (i % 7 + 1) * 37 % 9000 + 1).min(rest.len());
        pieces.push(&rest[..n]);
        rest = &rest[n..];
        i += 1;
        in_pieces.extend(normalized(&mut pieces));
        // Drained, the buffer holds only the unfinished line, which is bounded.
        assert!(pieces.pending_bytes() <= MAX_LINE_BYTES + 1);
    }
    assert_eq!(in_pieces, at_once, "framing depends on how the bytes were cut");

    for line in at_once.iter().filter_map(|l| l.as_ref().ok()) {
        assert!(line.len() <= MAX_LINE_BYTES);
        if let Ok(request) = Request::parse(line) {
            assert_eq!(Request::parse(&request.to_string()).as_ref(), Ok(&request));
        }
        if let Ok(reply) = Reply::parse(line) {
            assert!(reply.values.iter().all(|v| v.is_finite()));
            assert_eq!(Reply::parse(&reply.to_string()).as_ref(), Ok(&reply));
        }
    }
});
