//! The ingress's work per frame, after the socket: decode, source and sequence checks, records
//! by kind, queueing for the control thread (and the control thread's pop, to keep the queue from
//! filling). `cargo bench --bench ingress -- --warm-up-time 1 --measurement-time 3`

use std::hint::black_box;
use std::sync::Arc;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use skin_protocol::{CellSample, Event, FrameHeader, FrameWriter, MAX_FRAME, Modality, Record};

use skind::control_socket::SharedNoise;
use skind::daemon::{BoxCommander, BoxSetup, FrameHandler};
use skind::pipeline::SkinInput;
use skind::pipeline::accept::counters::BoxCounters;
use skind::runtime::doorbell::Doorbell;
use skind::runtime::queue::{RecordConsumer, record_queue};
use skind::skin::CellIndex;
use skind::skin::{InterfaceBox, SkinMode, Transport};

const CELLS: u16 = 253;

/// A frame handler for box 1 with 253 cells, commanded into `mode`, and its queue's consumer.
fn handler(mode: SkinMode) -> (FrameHandler, RecordConsumer<SkinInput>) {
    let b = InterfaceBox {
        id: 1,
        transport: Transport::Udp,
        listen: Some("127.0.0.1:0".into()),
        source: "127.0.0.1".into(),
        command: None,
        interface: None,
        recv_buffer: 1 << 16,
    };
    let socket = socket2::Socket::from(std::net::UdpSocket::bind("127.0.0.1:0").unwrap());
    let setup = BoxSetup { rate_hz: 250, delta_force: 5, delta_proximity: 96 };
    let commander = Arc::new(BoxCommander::new(&b, setup, socket).unwrap());
    commander.mark_mode(mode);
    let ids: Vec<u16> = (1..=CELLS).collect();
    let (producer, consumer) = record_queue::<SkinInput>(65536);
    let frames = FrameHandler::new(
        1,
        producer,
        Arc::new(BoxCounters::new()),
        Arc::new(CellIndex::from_ids(ids.iter().copied()).unwrap()),
        Arc::new(SharedNoise::new(&ids)),
        commander.clone(),
        commander.acked.clone(),
        Arc::new(Doorbell::new()),
    );
    (frames, consumer)
}

fn frame(records: &[Record]) -> Vec<u8> {
    let mut buf = [0u8; MAX_FRAME];
    let header = FrameHeader { box_id: 1, ..Default::default() };
    let mut w = FrameWriter::new(&mut buf, header).unwrap();
    for r in records {
        w.push(r).unwrap();
    }
    w.finish().to_vec()
}

/// Feeds `bytes` again and again with the next sequence number (bytes 8..12 of the header).
fn bench_frame(c: &mut Criterion, name: &str, mode: SkinMode, bytes: Vec<u8>, records: u64) {
    let (mut h, mut consumer) = handler(mode);
    let mut bytes = bytes;
    let mut sequence = 0u32;
    let mut feed = |h: &mut FrameHandler, bytes: &mut Vec<u8>| {
        sequence = sequence.wrapping_add(1);
        bytes[8..12].copy_from_slice(&sequence.to_be_bytes());
        h.on_frame(black_box(bytes), u64::from(sequence));
        consumer.drain(usize::MAX, |item| {
            black_box(item);
        });
    };
    // The frames are taken as they should be: in order, every record counted, nothing dropped.
    for _ in 0..3 {
        feed(&mut h, &mut bytes);
    }
    let s = h.counters.snapshot(1);
    assert_eq!((s.frames, s.records, s.sequence_gaps, s.duplicates, s.queue_drops), (3, 3 * records, 0, 0, 0), "{s:?}");
    let mut g = c.benchmark_group("ingress");
    g.throughput(Throughput::Elements(records));
    g.bench_function(name, |b| b.iter(|| feed(&mut h, &mut bytes)));
    g.finish();
}

fn bench(c: &mut Criterion) {
    // Data mode: the largest DATA frame over UDP (90 samples in 1472 bytes).
    let data: Vec<Record> = (1..=90)
        .map(|cell| Record::Data(CellSample { cell, force: [4, 5, 6], proximity: 600, ..Default::default() }))
        .collect();
    bench_frame(c, "DATA frame, 90 samples", SkinMode::Data, frame(&data), 90);
    // Event mode in contact: 24 force and proximity events of 8 cells.
    let events: Vec<Record> = (1..=8u16)
        .flat_map(|cell| {
            [(Modality::Force, 0), (Modality::Force, 2), (Modality::Proximity, 0)].map(|(modality, channel)| {
                Record::Event(Event { cell, modality, channel, value: 300, time_offset_us: 0 })
            })
        })
        .collect();
    bench_frame(c, "EVENT frame, 24 events", SkinMode::Event, frame(&events), 24);
}

criterion_group!(benches, bench);
criterion_main!(benches);
