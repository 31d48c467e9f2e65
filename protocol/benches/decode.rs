//! Decode throughput on one core: full UDP frames of DATA records (90 per frame) and of EVENT
//! records (145 per frame), from `decode` (header + record-chain check) through every record.
//! Each decoded `Record` is stored into a preallocated ring of slots, as a push into the daemon's
//! bounded SPSC queue would; the ring is passed to `black_box` after each frame. `*_fill` uses
//! `Records::fill` (values built in their slots), `*_iter` the iterator (`ring[i] = record`).
//! `baseline_copy_16B` copies each 16-byte DATA record without decoding: the machine's floor in
//! the same run.
//!
//! `cargo bench -p skin-protocol --bench decode -- --warm-up-time 1 --measurement-time 3`
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use skin_protocol::*;
use std::hint::black_box;

const FRAMES: usize = 16;

fn data_frames() -> Vec<Vec<u8>> {
    (0..FRAMES)
        .map(|f| {
            let samples: Vec<CellSample> = (0..DATA_PER_UDP_FRAME as u16)
                .map(|i| {
                    let c = f as u16 * 90 + i;
                    CellSample {
                        cell: c,
                        force: [c % 1024, (c * 7) % 1024, (c * 13) % 1024],
                        proximity: c.wrapping_mul(31),
                        accel: [(c % 512) as i16 - 256, 3, 256],
                        temperature: [60, 61],
                    }
                })
                .collect();
            let h =
                FrameHeader { box_id: 1, sequence: f as u32, timestamp_ns: 4_000_000 * f as u64, ..Default::default() };
            pack_data_frames(&h, &samples, MAX_FRAME).unwrap().remove(0)
        })
        .collect()
}

fn event_frames() -> Vec<Vec<u8>> {
    (0..FRAMES)
        .map(|f| {
            let recs: Vec<Record> = (0..EVENTS_PER_UDP_FRAME as u16)
                .map(|i| {
                    Record::Event(Event {
                        cell: i,
                        modality: Modality::from((i % 4) as u8),
                        channel: (i % 3) as u8,
                        value: i.wrapping_mul(97),
                        time_offset_us: i * 6,
                    })
                })
                .collect();
            let h = FrameHeader { box_id: 1, sequence: f as u32, ..Default::default() };
            encode_frame(&h, &recs).unwrap()
        })
        .collect()
}

const RING: usize = 4096;

fn decode_all(frames: &[Vec<u8>], ring: &mut [Record; RING]) -> u64 {
    let mut n = 0usize;
    for f in frames {
        let (h, recs) = decode(black_box(f)).unwrap();
        black_box(h);
        for r in recs {
            ring[n % RING] = r;
            n += 1;
        }
        black_box(&ring);
    }
    n as u64
}

/// The daemon's path: `Records::fill` decodes straight into the ring's free slots.
fn decode_fill(frames: &[Vec<u8>], ring: &mut [Record; RING]) -> u64 {
    let mut n = 0usize;
    for f in frames {
        let (h, mut recs) = decode(black_box(f)).unwrap();
        black_box(h);
        while recs.remaining() > 0 {
            let start = n % RING;
            let end = (start + usize::from(recs.remaining())).min(RING);
            n += recs.fill(&mut ring[start..end]);
        }
        black_box(&ring);
    }
    n as u64
}

/// Floor of the machine, same run: touch each 16-byte DATA record once, no decoding.
fn baseline_copy(frames: &[Vec<u8>]) -> u64 {
    let mut n = 0u64;
    for f in frames {
        for chunk in black_box(f)[HEADER_LEN..].chunks_exact(16) {
            let r: [u8; 16] = chunk.try_into().unwrap();
            black_box(r);
            n += 1;
        }
    }
    n
}

fn bench(c: &mut Criterion) {
    let mut ring = Box::new([Record::Unknown { kind: 0, len: 0 }; RING]);
    let ring = &mut *ring;
    let data = data_frames();
    let events = event_frames();
    assert_eq!(decode_all(&data, ring), (FRAMES * DATA_PER_UDP_FRAME) as u64);
    assert_eq!(decode_fill(&data, ring), (FRAMES * DATA_PER_UDP_FRAME) as u64);
    assert_eq!(decode_fill(&events, ring), (FRAMES * EVENTS_PER_UDP_FRAME) as u64);
    assert_eq!(decode_all(&events, ring), (FRAMES * EVENTS_PER_UDP_FRAME) as u64);
    let mut g = c.benchmark_group("decode");
    g.throughput(Throughput::Elements((FRAMES * DATA_PER_UDP_FRAME) as u64));
    g.bench_function("data_records_fill", |b| b.iter(|| decode_fill(&data, ring)));
    g.bench_function("data_records_iter", |b| b.iter(|| decode_all(&data, ring)));
    g.bench_function("baseline_copy_16B", |b| b.iter(|| baseline_copy(&data)));
    g.throughput(Throughput::Elements((FRAMES * EVENTS_PER_UDP_FRAME) as u64));
    g.bench_function("event_records_fill", |b| b.iter(|| decode_fill(&events, ring)));
    g.bench_function("event_records_iter", |b| b.iter(|| decode_all(&events, ring)));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
