//! Decodes `N` full DATA frames (or EVENT frames with `events`) through `Records::fill` into a
//! ring, for counting instructions per record independently of machine load:
//! `valgrind --tool=cachegrind --cache-sim=no target/release/examples/decode_loop 20000 [events]`,
//! minus the same with 10000, divided by 10000 x records per frame.
use skin_protocol::*;
use std::hint::black_box;

fn main() {
    let mut args = std::env::args().skip(1);
    let n: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(10_000);
    let events = args.next().as_deref() == Some("events");
    let frame = if events {
        let recs: Vec<Record> = (0..EVENTS_PER_UDP_FRAME as u16)
            .map(|i| {
                Record::Event(Event {
                    cell: i,
                    modality: Modality::from((i % 4) as u8),
                    channel: (i % 3) as u8,
                    value: i.wrapping_mul(97),
                    time_offset_us: i,
                })
            })
            .collect();
        encode_frame(&FrameHeader::default(), &recs).expect("frame")
    } else {
        let samples: Vec<CellSample> = (0..DATA_PER_UDP_FRAME as u16)
            .map(|c| CellSample { cell: c, force: [c, c, c], proximity: c, accel: [1, 2, 3], temperature: [4, 5] })
            .collect();
        pack_data_frames(&FrameHeader::default(), &samples, MAX_FRAME).expect("frame").remove(0)
    };
    let mut ring = vec![Record::Unknown { kind: 0, len: 0 }; 4096];
    let mut total = 0usize;
    for _ in 0..n {
        let (h, mut recs) = decode(black_box(&frame)).expect("decode");
        black_box(h);
        while recs.remaining() > 0 {
            let start = total % ring.len();
            let end = (start + usize::from(recs.remaining())).min(ring.len());
            total += recs.fill(&mut ring[start..end]);
        }
        black_box(&ring);
    }
    println!("{total} records");
}
