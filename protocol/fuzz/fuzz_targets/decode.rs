//! Fuzz target: decode arbitrary bytes as a UDP payload and as an Ethernet frame.
//!
//! Invariants checked (a violation panics, which the fuzzer reports):
//! - no panic, no out-of-bounds read (the code has no `unsafe`; indexing panics would be caught);
//! - a frame that passes `check_len` yields exactly `record_count` records, each covering at least
//!   its v1 length inside the buffer;
//! - re-encoding the decoded records (unknown ones excluded) and decoding again gives them back.
//!
//! `cargo fuzz run decode --features libfuzzer` (see protocol/fuzz/README.md) or, without
//! cargo-fuzz, `cargo run --release -- CORPUS_DIR [random-iterations]`.
#![cfg_attr(feature = "libfuzzer", no_main)]

use skin_protocol::*;

fn check(bytes: &[u8]) {
    let _ = Record::parse(bytes);
    let _ = decode_ethernet(bytes);
    if bytes.len() >= HEADER_LEN {
        let _ = Frame::new_unchecked(bytes).records().count();
    }
    let Ok(frame) = Frame::new_checked(bytes) else { return };
    let header = FrameHeader::parse(&frame);
    let mut at = HEADER_LEN;
    let mut known = Vec::new();
    for r in frame.records() {
        let len = usize::from(bytes[at + 1]);
        assert_eq!(r.kind(), RecordType::from(bytes[at]));
        assert!(len >= r.buffer_len() && at + len <= bytes.len());
        at += len;
        if !matches!(r, Record::Unknown { .. }) {
            known.push(r);
        }
    }
    let n = frame.records().count();
    assert_eq!(n, usize::from(frame.record_count()));
    if let Ok(h) = header {
        // Fields the decoder masks (reserved bits) may differ, so compare decoded values only.
        let enc = match encode_frame(&h, &known) {
            Ok(e) => e,
            // A decoded cell id of 0x3FFF in DATA is re-encodable; emit only refuses values that a
            // decoder can never produce, so this must not fail.
            Err(e) => panic!("re-encoding decoded records failed: {e}"),
        };
        let (h2, recs) = decode(&enc).expect("re-encoded frame decodes");
        assert_eq!(h2, FrameHeader { record_count: known.len() as u16, ..h });
        assert!(recs.eq(known.iter().copied()));
    }
}

#[cfg(feature = "libfuzzer")]
libfuzzer_sys::fuzz_target!(|data: &[u8]| check(data));

/// Plain harness: replay every file of the corpus directories given, then random inputs
/// (xorshift, seeded; half of them mutated corpus entries).
#[cfg(not(feature = "libfuzzer"))]
fn main() {
    let mut args: Vec<String> = std::env::args().skip(1).collect();
    let iterations: u64 = match args.last().and_then(|a| a.parse().ok()) {
        Some(n) => {
            args.pop();
            n
        }
        None => 1_000_000,
    };
    let mut corpus = Vec::new();
    for dir in &args {
        for entry in std::fs::read_dir(dir).expect("corpus dir") {
            let path = entry.expect("entry").path();
            corpus.push(std::fs::read(&path).expect("read corpus file"));
        }
    }
    for c in &corpus {
        check(c);
    }
    let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut next = move || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        x
    };
    let mut buf = Vec::with_capacity(2048);
    for i in 0..iterations {
        buf.clear();
        if i % 2 == 0 && !corpus.is_empty() {
            buf.extend_from_slice(&corpus[(next() as usize) % corpus.len()]);
            for _ in 0..1 + next() % 4 {
                if buf.is_empty() {
                    break;
                }
                let at = (next() as usize) % buf.len();
                match next() % 3 {
                    0 => buf[at] = next() as u8,
                    1 => buf.truncate(at),
                    _ => buf.insert(at, next() as u8),
                }
            }
        } else {
            let len = (next() % 1600) as usize;
            buf.extend((0..len).map(|_| next() as u8));
            if len >= 3 && next() % 2 == 0 {
                buf[..3].copy_from_slice(&[b'S', b'K', 1]);
            }
        }
        check(&buf);
    }
    println!("checked {} corpus files and {iterations} generated inputs", corpus.len());
}
