//! `pcap_replay`: a capture file as `skinctl replay` and the offline replay read it
//! (`skind::replay::pcap::read`, any bytes), then what it yields replayed through the replay's
//! ingress and pipeline (`Replayer`) at most [`MAX_FRAMES`] frames and [`MAX_TICKS`] ticks
//! (bounded work per input), twice.
//!
//! Invariants: reading never fails past a readable header (a broken record cuts the capture
//! short); every frame read lies inside the input; the replay accounts for every frame (counted,
//! malformed or foreign), commands finite and within the joint velocity limits, and two replays
//! of the same capture command the same bytes.

use skind::config::Config;
use skind::replay::pcap;
use skind::replay::{CommandStream, Replayer, Timed};
use skind::skin::SkinMode;

/// Frames and ticks replayed per input at most.
const MAX_FRAMES: usize = 64;
const MAX_TICKS: usize = 128;

use crate::minimal_config as config;

pub fn pcap_replay(data: &[u8]) {
    let Some((&opts, bytes)) = data.split_first() else { return };
    let port = (opts & 1 != 0).then_some(skin_protocol::BOX_TO_PC_PORT);
    let mode = if opts & 2 == 0 { SkinMode::Data } else { SkinMode::Event };
    let capture = match pcap::read(bytes, port) {
        Ok(c) => c,
        Err(e) => {
            assert!(!e.0.is_empty(), "an error names why");
            return;
        }
    };
    let payload: usize = capture.frames.iter().map(|f| f.payload.len()).sum();
    assert!(payload <= bytes.len(), "frames of {payload} bytes from {} bytes", bytes.len());
    if let Some(f) = capture.frames.iter().find(|f| f.ports.is_some_and(|(_, d)| Some(d) != port) && port.is_some()) {
        panic!("a datagram to {:?} kept though only port {port:?} was asked for", f.ports);
    }
    let mut recording = pcap::to_recording(&capture, 1_000_000_000);
    recording.items.truncate(MAX_FRAMES);
    let cfg = config();
    let first = replay(cfg, mode, &recording.items);
    let second = replay(cfg, mode, &recording.items);
    assert_eq!(first.to_bytes(), second.to_bytes(), "two replays of one capture differ");
}

/// Ticks at every frame's arrival and one period after the last.
fn replay(cfg: &Config, mode: SkinMode, items: &[Timed]) -> CommandStream {
    let mut r = Replayer::new(&cfg.pipeline(), mode);
    for i in items {
        r.push(i.clone());
    }
    let period = cfg.runtime().period_us * 1000;
    let mut times: Vec<u64> = items.iter().map(Timed::arrival_ns).collect();
    times.sort_unstable();
    times.dedup();
    times.truncate(MAX_TICKS - 1);
    let last = times.last().copied().unwrap_or(1_000_000_000);
    times.push(last.saturating_add(period));
    let mut out = CommandStream::default();
    for &t in &times {
        let s = r.tick(t);
        for (j, v) in s.qd_cmd.iter().enumerate() {
            let limit = cfg.robot().limits[j].qd_max;
            assert!(v.is_finite() && v.abs() <= limit * (1.0 + 1e-9), "joint {j}: qd_cmd {v} beyond {limit}");
        }
        assert!(s.tau_skin.iter().all(|v| v.is_finite()));
        out.samples.push(s);
    }
    // Every frame was taken: counted (applied, duplicate, out of window), malformed or foreign.
    let c = r.counters();
    let skin = items.iter().filter(|i| matches!(i, Timed::Skin { .. })).count() as u64;
    assert_eq!(c.frames + c.malformed_frames + c.foreign_sources, skin, "{c:?}");
    assert!(c.duplicates + c.out_of_window <= c.frames && c.reordered <= c.frames, "{c:?}");
    out
}
