//! Writes the fuzz seed corpus from SPEC.md's hex vectors:
//! `cargo run -p skin-protocol --example fuzz_corpus` -> protocol/fuzz/corpus/decode/.
//! Record vectors are written alone and wrapped in a one-record frame.
#[path = "../tests/common/mod.rs"]
mod common;

use skin_protocol::{Frame, FrameHeader, HEADER_LEN};

fn main() -> std::io::Result<()> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus/decode");
    std::fs::create_dir_all(&dir)?;
    let spec = include_str!("../SPEC.md");
    let mut n = 0;
    for (name, bytes) in common::spec_vectors(spec) {
        std::fs::write(dir.join(format!("{name}.bin")), &bytes)?;
        n += 1;
        if name.starts_with("record-") {
            let mut frame = vec![0u8; HEADER_LEN];
            let h = FrameHeader { box_id: 1, sequence: 1, timestamp_ns: 1, record_count: 1, ..Default::default() };
            h.emit(&mut Frame::new_unchecked(&mut frame[..])).expect("header");
            frame.extend_from_slice(&bytes);
            std::fs::write(dir.join(format!("frame-{name}.bin")), &frame)?;
            n += 1;
        }
    }
    println!("wrote {n} files to {}", dir.display());
    Ok(())
}
