//! Runs both harnesses over files without libFuzzer (stable toolchain):
//! `cargo run --release --no-default-features --bin replay -- [FILE|DIR]...`
//! (default: seeds/). Each input also runs truncated at every length up to 256 bytes.

use std::path::{Path, PathBuf};

fn files(p: &Path, out: &mut Vec<PathBuf>) {
    if p.is_dir() {
        if let Ok(rd) = std::fs::read_dir(p) {
            let mut v: Vec<PathBuf> = rd.flatten().map(|e| e.path()).collect();
            v.sort();
            for e in v {
                files(&e, out);
            }
        }
    } else {
        out.push(p.to_path_buf());
    }
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let roots: Vec<PathBuf> = if args.is_empty() {
        vec![Path::new(env!("CARGO_MANIFEST_DIR")).join("seeds")]
    } else {
        args.iter().map(PathBuf::from).collect()
    };
    let mut all = Vec::new();
    for r in &roots {
        files(r, &mut all);
    }
    let mut runs = 0u64;
    for f in &all {
        let Ok(data) = std::fs::read(f) else { continue };
        for len in (0..=data.len().min(256)).chain(std::iter::once(data.len())) {
            skind_fuzz::client_side(&data[..len]);
            skind_fuzz::server_side(&data[..len]);
            runs += 2;
        }
    }
    println!("replay: {} files, {runs} harness runs, no panic", all.len());
}
