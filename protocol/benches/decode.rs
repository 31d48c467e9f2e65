//! Decode throughput on one core: full UDP frames of DATA records (90 per frame) and of EVENT
//! records (145 per frame), from `decode` (header + record-chain check) through every record.
//! Each record is passed through `black_box` as the whole `Record` value, as a queue push would.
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
            let h = FrameHeader { box_id: 1, sequence: f as u32, timestamp_ns: 4_000_000 * f as u64, ..Default::default() };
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

fn decode_all(frames: &[Vec<u8>]) -> u64 {
    let mut n = 0u64;
    for f in frames {
        let (h, recs) = decode(black_box(f)).unwrap();
        black_box(h);
        for r in recs {
            black_box(r);
            n += 1;
        }
    }
    n
}

fn decode_unchecked(frames: &[Vec<u8>]) -> u64 {
    let mut n = 0u64;
    for f in frames {
        for r in Frame::new_unchecked(&black_box(f)[..]).records() {
            black_box(r);
            n += 1;
        }
    }
    n
}

fn bench(c: &mut Criterion) {
    let data = data_frames();
    let events = event_frames();
    assert_eq!(decode_all(&data), (FRAMES * DATA_PER_UDP_FRAME) as u64);
    assert_eq!(decode_all(&events), (FRAMES * EVENTS_PER_UDP_FRAME) as u64);
    let mut g = c.benchmark_group("decode");
    g.throughput(Throughput::Elements((FRAMES * DATA_PER_UDP_FRAME) as u64));
    g.bench_function("data_records", |b| b.iter(|| decode_all(&data)));
    g.bench_function("data_records_unchecked", |b| b.iter(|| decode_unchecked(&data)));
    g.throughput(Throughput::Elements((FRAMES * EVENTS_PER_UDP_FRAME) as u64));
    g.bench_function("event_records", |b| b.iter(|| decode_all(&events)));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
