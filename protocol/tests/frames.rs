//! Frame view, lengths, errors, the writer, and the SPEC's figures.
mod common;

use common::{sample_a, spec_vectors};
use skin_protocol::ethernet::{self, EthernetHeader};
use skin_protocol::*;

const SPEC: &str = include_str!("../SPEC.md");

fn vector(name: &str) -> Vec<u8> {
    spec_vectors(SPEC).into_iter().find(|(n, _)| n == name).map(|(_, b)| b).expect("vector")
}

#[test]
fn deconstruct_data_frame() {
    let bytes = vector("frame-data");
    let f = Frame::new_checked(&bytes[..]).unwrap();
    assert_eq!(f.magic(), *b"SK");
    assert_eq!(f.version(), 1);
    assert_eq!(f.flags(), Flags::NONE);
    assert_eq!(f.box_id(), 1);
    assert_eq!(f.record_count(), 2);
    assert_eq!(f.sequence(), 1000);
    assert_eq!(f.timestamp_ns(), 1_000_000_000);
    assert_eq!(f.records_bytes().len(), 32);
}

#[test]
fn construct_data_frame_with_setters() {
    let want = vector("frame-data");
    let mut bytes = vec![0xAAu8; want.len()];
    let mut f = Frame::new_unchecked(&mut bytes[..]);
    f.set_magic(MAGIC);
    f.set_version(VERSION);
    f.set_flags(Flags::NONE);
    f.set_box_id(1);
    f.set_record_count(2);
    f.set_sequence(1000);
    f.set_timestamp_ns(1_000_000_000);
    f.records_bytes_mut().copy_from_slice(&want[HEADER_LEN..]);
    assert_eq!(bytes, want);
}

#[test]
fn impossible_lengths() {
    let bytes = vector("frame-data");
    for n in 0..HEADER_LEN {
        assert_eq!(Frame::new_checked(&bytes[..n]).err(), Some(Error::Truncated), "{n} bytes");
    }
    // Header announces 2 records; every cut inside them is detected.
    for n in HEADER_LEN..bytes.len() {
        assert_eq!(decode(&bytes[..n]).err(), Some(Error::Truncated), "{n} bytes");
    }
    // A DATA record shorter than its v1 length.
    let mut short = bytes.clone();
    short[HEADER_LEN + 1] = 15;
    assert_eq!(decode(&short).err(), Some(Error::BadRecordLength { kind: 1, len: 15 }));
    // A length byte below 2 would loop forever in a naive walker.
    let mut zero = bytes.clone();
    zero[HEADER_LEN] = 0x7E;
    zero[HEADER_LEN + 1] = 0;
    assert_eq!(decode(&zero).err(), Some(Error::BadRecordLength { kind: 0x7E, len: 0 }));
    // Count 0 with trailing bytes: valid, the bytes are padding.
    let mut pad = bytes.clone();
    pad[7] = 0;
    assert_eq!(decode(&pad).map(|(h, r)| (h.record_count, r.count())), Ok((0, 0)));
}

#[test]
fn header_checks() {
    let mut bytes = vector("frame-heartbeat");
    bytes[0] = b'X';
    assert_eq!(decode(&bytes).err(), Some(Error::BadMagic));
    let mut bytes = vector("frame-heartbeat");
    bytes[2] = 2;
    assert_eq!(decode(&bytes).err(), Some(Error::UnsupportedVersion(2)));
    let mut eth = vector("frame-ethernet");
    eth[13] = 0x00;
    assert_eq!(decode_ethernet(&eth).err(), Some(Error::EtherType(0x8800)));
    assert_eq!(decode_ethernet(&eth[..13]).err(), Some(Error::Truncated));
}

#[test]
fn unchecked_iteration_stops_at_broken_record() {
    let mut bytes = vector("frame-event");
    bytes.truncate(bytes.len() - 3); // last EVENT cut
    let got = Frame::new_unchecked(&bytes[..]).records().count();
    assert_eq!(got, 2);
}

#[test]
fn writer_fills_the_mtu() {
    for (max, per) in [(MAX_FRAME_UDP, 90), (MAX_FRAME_ETHERNET, 92)] {
        let mut buf = vec![0u8; max];
        let mut w = FrameWriter::new(&mut buf, FrameHeader { box_id: 3, ..Default::default() }).unwrap();
        while w.push(&Record::Data(CellSample { cell: w.count(), ..sample_a() })).is_ok() {}
        assert_eq!(w.count(), per);
        // The failed push left the frame as it was.
        let len = w.len();
        assert_eq!(w.push(&Record::Data(sample_a())), Err(Error::Exhausted));
        assert_eq!(w.len(), len);
        assert!(w.fits(w.remaining()) && !w.fits(16));
        let frame = w.finish();
        assert_eq!(frame.len(), HEADER_LEN + per as usize * 16);
        let (h, recs) = decode(frame).unwrap();
        assert_eq!(h.record_count, per);
        let cells: Vec<u16> = recs.map(|r| if let Record::Data(s) = r { s.cell } else { u16::MAX }).collect();
        assert_eq!(cells, (0..per).collect::<Vec<_>>());
    }
    assert_eq!((DATA_PER_UDP_FRAME, DATA_PER_ETHERNET_FRAME, EVENTS_PER_UDP_FRAME), (90, 92, 145));
}

#[test]
fn writer_refuses_bad_values_without_changing_the_frame() {
    let mut buf = [0u8; 64];
    let mut w = FrameWriter::new(&mut buf, FrameHeader::default()).unwrap();
    w.push(&Record::Data(sample_a())).unwrap();
    let bad = CellSample { force: [2000, 0, 0], ..sample_a() };
    assert_eq!(w.push(&Record::Data(bad)), Err(Error::Value));
    assert_eq!((w.count(), w.len()), (1, 36));
    assert_eq!(FrameWriter::new(&mut [0u8; 19], FrameHeader::default()).err(), Some(Error::Exhausted));
}

#[test]
fn pack_253_cells_in_three_frames() {
    let samples: Vec<CellSample> = (0..253).map(|c| CellSample { cell: c, ..sample_a() }).collect();
    let h = FrameHeader { box_id: 1, sequence: u32::MAX, timestamp_ns: 4_000_000, ..Default::default() };
    let frames = pack_data_frames(&h, &samples, MAX_FRAME).unwrap();
    let counts: Vec<(u32, u16, usize)> = frames
        .iter()
        .map(|f| {
            let (h, r) = decode(f).unwrap();
            (h.sequence, h.record_count, r.count())
        })
        .collect();
    assert_eq!(counts, [(u32::MAX, 90, 90), (0, 90, 90), (1, 73, 73)]);
    assert_eq!(frames.iter().map(Vec::len).sum::<usize>(), 4108);
}

#[test]
fn command_ack_echoes_the_command() {
    let c = Command::SetLed { cell: 9, rgb: [255, 0, 0] };
    let a = c.ack(77, 3, AckStatus::UnknownCell);
    assert_eq!(a, common::ack_b());
}

#[test]
fn ethernet_roundtrip_and_padding() {
    let bytes = vector("frame-ethernet");
    assert_eq!(bytes.len(), ethernet::MIN_FRAME_LEN);
    let (eth, payload) = ethernet::split(&bytes).unwrap();
    assert_eq!(eth, EthernetHeader::skin([2, 0, 0, 0, 0, 1], [2, 0, 0, 0, 0, 0x0a]));
    assert_eq!(payload.len(), 46); // 30-byte frame + 16 bytes of padding
    let mut out = [0u8; 14];
    eth.emit(&mut out).unwrap();
    assert_eq!(&out[..], &bytes[..14]);
}

#[test]
fn event_value_helpers() {
    let e = common::event_c();
    assert_eq!(e.value_i32(), -300);
    assert_eq!(e.time_ns(1_004_000_000), 1_005_000_000);
    assert_eq!(common::event_b().value_i32(), 40000);
    let s = sample_a();
    assert_eq!(s.accel_g(), [0.0, -1.0, 511.0 / 256.0]);
    assert_eq!(s.temperature_c(), [25.0, -5.0]);
    assert!(EventMask(0x03).allows(Modality::Proximity) && !EventMask(0x03).allows(Modality::Temperature));
}

#[test]
fn record_values_are_small() {
    assert!(core::mem::size_of::<Record>() <= 32);
    assert!(core::mem::size_of::<CellSample>() <= 18);
}

/// The bandwidth table of SPEC.md 6.2 is what the constants give.
#[test]
fn spec_bandwidth_figures() {
    const RATE: usize = 250;
    const UDP_IP: usize = 28; // UDP 8 + IPv4 20
    const ETH: usize = 18; // Ethernet header 14 + FCS 4
    const PHY: usize = 20; // preamble + SFD 8 + inter-frame gap 12
    let fmt = |n: usize| {
        let s = n.to_string();
        let mut out = String::new();
        for (i, c) in s.chars().enumerate() {
            if i > 0 && (s.len() - i) % 3 == 0 {
                out.push(',');
            }
            out.push(c);
        }
        out
    };
    for (cells, label) in [(253usize, "253 (TOMM arm)"), (1260, "1260 (H-1 humanoid)")] {
        let frames = cells.div_ceil(DATA_PER_UDP_FRAME);
        let records = cells * 16;
        let payload = records + frames * HEADER_LEN;
        let ip = payload + frames * UDP_IP;
        let wire = ip + frames * (ETH + PHY);
        let row = format!(
            "| {label} | {} | {} | {} | {} | {} |",
            frames * RATE,
            fmt(records * RATE),
            fmt(payload * RATE),
            fmt(ip * RATE),
            fmt(wire * RATE)
        );
        assert!(SPEC.contains(&row), "SPEC.md lacks the row\n{row}");
    }
    assert!(SPEC.contains("4306 / 253 = 17.02"));
    assert!(SPEC.contains("| EVENT records per frame | 145 over UDP"));
}

#[test]
fn fill_yields_what_the_iterator_yields() {
    for name in ["frame-data", "frame-event", "frame-keyframe", "frame-command", "frame-forward-compat"] {
        let bytes = vector(name);
        let (_, recs) = decode(&bytes).unwrap();
        let want: Vec<Record> = recs.clone().collect();
        // Fill in pieces of 2 slots to cover resumption.
        let mut recs = recs;
        let mut got = Vec::new();
        let mut slots = [Record::Unknown { kind: 0, len: 0 }; 2];
        loop {
            let n = recs.fill(&mut slots);
            if n == 0 {
                break;
            }
            got.extend_from_slice(&slots[..n]);
        }
        assert_eq!(got, want, "{name}");
    }
    // A broken record stops fill as it stops the iterator.
    let mut bytes = vector("frame-event");
    bytes.truncate(bytes.len() - 3);
    let mut slots = [Record::Unknown { kind: 0, len: 0 }; 8];
    assert_eq!(Frame::new_unchecked(&bytes[..]).records().fill(&mut slots), 2);
}

/// Records passed over by `fill_kept` take no slot: a frame of 161 two-byte records of a future
/// type and one DATA record (358 bytes) fills one slot; a kept record beyond the slots is `None`.
#[test]
fn fill_kept_gives_unkept_records_no_slot() {
    let mut records = vec![Record::Unknown { kind: 0x7E, len: 2 }; 161];
    let sample = CellSample { cell: 7, ..Default::default() };
    records.push(Record::Data(sample));
    let mut buf = [0u8; MAX_FRAME];
    let n = emit_frame(&FrameHeader::default(), &records, &mut buf).unwrap();
    assert_eq!(n, 20 + 161 * 2 + 16);
    let mut slots = [Record::Unknown { kind: 0, len: 0 }; 1];
    let mut passed_over = 0;
    let (_, mut recs) = decode(&buf[..n]).unwrap();
    let kept = recs.fill_kept(&mut slots, |r| {
        let keep = !matches!(r, Record::Unknown { .. });
        passed_over += usize::from(!keep);
        keep
    });
    assert_eq!((kept, passed_over, slots[0]), (Some(1), 161, Record::Data(sample)));
    // Two kept records, one slot.
    let n = emit_frame(&FrameHeader::default(), &[Record::Data(sample); 2], &mut buf).unwrap();
    let (_, mut recs) = decode(&buf[..n]).unwrap();
    assert_eq!(recs.fill_kept(&mut slots, |_| true), None);
    assert_eq!(EVENTS_PER_ETHERNET_FRAME, 148);
}
