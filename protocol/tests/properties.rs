//! Property tests: emit -> parse is the identity for every record type and for whole frames;
//! arbitrary bytes never panic and never make the decoder yield more than the buffer holds.
use proptest::prelude::*;
use skin_protocol::*;

fn cell() -> impl Strategy<Value = u16> {
    0u16..=MAX_CELL_ID
}
fn cell_or_all() -> impl Strategy<Value = u16> {
    prop_oneof![cell(), Just(ALL_CELLS)]
}
fn modality() -> impl Strategy<Value = Modality> {
    any::<u8>().prop_map(Modality::from)
}
fn mode() -> impl Strategy<Value = Mode> {
    any::<u8>().prop_map(Mode::from)
}
fn sample() -> impl Strategy<Value = CellSample> {
    (
        cell(),
        [0u16..1024, 0u16..1024, 0u16..1024],
        any::<u16>(),
        [-512i16..512, -512i16..512, -512i16..512],
        any::<[i8; 2]>(),
    )
        .prop_map(|(cell, force, proximity, accel, temperature)| CellSample {
            cell,
            force,
            proximity,
            accel,
            temperature,
        })
}
fn event() -> impl Strategy<Value = Event> {
    (cell(), modality(), any::<u8>(), any::<u16>(), any::<u16>())
        .prop_map(|(cell, modality, channel, value, t)| Event { cell, modality, channel, value, time_offset_us: t })
}
fn status() -> impl Strategy<Value = Status> {
    (any::<u8>(), any::<u16>(), any::<u16>(), any::<u16>(), any::<[u32; 4]>()).prop_map(|(h, on, kn, rate, c)| Status {
        health: Health(h),
        cells_online: on,
        cells_known: kn,
        sample_rate_hz: rate,
        uptime_s: c[0],
        dropped_records: c[1],
        cell_errors: c[2],
        rejected_commands: c[3],
    })
}
fn keyframe() -> impl Strategy<Value = KeyframeEntry> {
    (any::<u16>(), any::<u16>(), mode(), any::<u8>(), sample()).prop_map(|(snapshot, cells_total, mode, m, sample)| {
        KeyframeEntry { snapshot, cells_total, mode, event_mask: EventMask(m), sample }
    })
}
fn ack() -> impl Strategy<Value = Ack> {
    (any::<u32>(), any::<u8>(), any::<u8>(), cell_or_all(), any::<u8>()).prop_map(
        |(sequence, index, command, cell, s)| Ack { sequence, index, command, cell, status: AckStatus::from(s) },
    )
}
fn command() -> impl Strategy<Value = Command> {
    prop_oneof![
        (cell_or_all(), mode(), any::<u8>()).prop_map(|(cell, mode, m)| Command::SetMode {
            cell,
            mode,
            event_mask: EventMask(m)
        }),
        (cell_or_all(), modality(), any::<u8>(), any::<u16>()).prop_map(|(cell, modality, channel, threshold)| {
            Command::SetThreshold { cell, modality, channel, threshold }
        }),
        (cell_or_all(), any::<u16>()).prop_map(|(cell, rate_hz)| Command::SetRate { cell, rate_hz }),
        (cell_or_all(), any::<[u8; 3]>()).prop_map(|(cell, rgb)| Command::SetLed { cell, rgb }),
        cell_or_all().prop_map(|cell| Command::RequestKeyframe { cell }),
    ]
}
fn unknown() -> impl Strategy<Value = Record> {
    let known = [0x01u8, 0x02, 0x03, 0x04, 0x05, 0x10, 0x11, 0x12, 0x13, 0x14];
    (any::<u8>().prop_filter("unknown type", move |k| !known.contains(k)), 2u8..=255)
        .prop_map(|(kind, len)| Record::Unknown { kind, len })
}
fn record() -> impl Strategy<Value = Record> {
    prop_oneof![
        sample().prop_map(Record::Data),
        event().prop_map(Record::Event),
        status().prop_map(Record::Status),
        keyframe().prop_map(Record::Keyframe),
        ack().prop_map(Record::Ack),
        command().prop_map(Record::Command),
        unknown(),
    ]
}
fn header() -> impl Strategy<Value = FrameHeader> {
    (any::<u8>(), any::<u16>(), any::<u32>(), any::<u64>()).prop_map(|(f, box_id, sequence, timestamp_ns)| {
        FrameHeader { flags: Flags(f), box_id, sequence, timestamp_ns, record_count: 0 }
    })
}

fn roundtrip(r: Record) -> Result<Record> {
    let mut buf = [0u8; 256];
    let n = r.emit(&mut buf)?;
    assert_eq!(n, r.buffer_len());
    assert_eq!(usize::from(buf[1]), n, "length byte");
    assert_eq!(RecordType::from(buf[0]), r.kind(), "type byte");
    Record::parse(&buf[..n])
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn data_roundtrip(s in sample()) { prop_assert_eq!(roundtrip(Record::Data(s)), Ok(Record::Data(s))); }
    #[test]
    fn event_roundtrip(e in event()) { prop_assert_eq!(roundtrip(Record::Event(e)), Ok(Record::Event(e))); }
    #[test]
    fn status_roundtrip(s in status()) { prop_assert_eq!(roundtrip(Record::Status(s)), Ok(Record::Status(s))); }
    #[test]
    fn keyframe_roundtrip(k in keyframe()) { prop_assert_eq!(roundtrip(Record::Keyframe(k)), Ok(Record::Keyframe(k))); }
    #[test]
    fn ack_roundtrip(a in ack()) { prop_assert_eq!(roundtrip(Record::Ack(a)), Ok(Record::Ack(a))); }
    #[test]
    fn command_roundtrip(c in command()) { prop_assert_eq!(roundtrip(Record::Command(c)), Ok(Record::Command(c))); }
    #[test]
    fn unknown_roundtrip(u in unknown()) { prop_assert_eq!(roundtrip(u), Ok(u)); }

    /// A whole frame of mixed records (as many as fit MAX_FRAME) decodes to what was written.
    #[test]
    fn frame_roundtrip(h in header(), recs in proptest::collection::vec(record(), 0..120)) {
        let mut buf = [0u8; MAX_FRAME];
        let mut w = FrameWriter::new(&mut buf, h).unwrap();
        let mut written = Vec::new();
        for r in &recs {
            match w.push(r) {
                Ok(()) => written.push(*r),
                Err(Error::Exhausted) => break,
                Err(e) => panic!("{e}"),
            }
        }
        let frame = w.finish();
        prop_assert!(frame.len() <= MAX_FRAME);
        let (got_h, it) = decode(frame).unwrap();
        prop_assert_eq!(got_h, FrameHeader { record_count: written.len() as u16, ..h });
        let got: Vec<Record> = it.collect();
        prop_assert_eq!(got, written);
    }

    /// Out-of-range fields are refused by emit, never silently truncated.
    #[test]
    fn emit_refuses_out_of_range(s in sample(), f in 1024u16.., c in 0x4000u16..) {
        let mut buf = [0u8; 32];
        prop_assert_eq!(Record::Data(CellSample { force: [f, 0, 0], ..s }).emit(&mut buf), Err(Error::Value));
        prop_assert_eq!(Record::Data(CellSample { cell: c, ..s }).emit(&mut buf), Err(Error::Value));
        prop_assert_eq!(Record::Data(CellSample { accel: [0, 512, 0], ..s }).emit(&mut buf), Err(Error::Value));
        prop_assert_eq!(Record::Command(Command::SetRate { cell: c, rate_hz: 1 }).emit(&mut buf), Err(Error::Value));
    }

    /// Arbitrary bytes: no panic; a frame that passes check_len yields exactly record_count records
    /// whose lengths sum to at most the buffer.
    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
        check_arbitrary(&bytes);
    }

    /// Same, starting from a valid header so the record walker is exercised rather than the magic check.
    #[test]
    fn arbitrary_records_never_panic(h in header(), count in 0u16..40, tail in proptest::collection::vec(any::<u8>(), 0..400)) {
        let mut bytes = vec![0u8; HEADER_LEN];
        FrameHeader { record_count: count, ..h }.emit(&mut Frame::new_unchecked(&mut bytes[..])).unwrap();
        bytes.extend_from_slice(&tail);
        check_arbitrary(&bytes);
    }
}

fn check_arbitrary(bytes: &[u8]) {
    let _ = decode_ethernet(bytes);
    let _ = Record::parse(bytes);
    // Unchecked iteration must not panic either.
    if bytes.len() >= HEADER_LEN {
        let _ = Frame::new_unchecked(bytes).records().count();
    }
    if let Ok(frame) = Frame::new_checked(bytes) {
        let _ = FrameHeader::parse(&frame);
        let mut used = HEADER_LEN;
        let mut n = 0usize;
        let mut it = frame.records();
        for r in it.by_ref() {
            // Each record comes from the bytes at its offset and covers at least its v1 length.
            let len = usize::from(bytes[used + 1]);
            assert_eq!(r.kind(), RecordType::from(bytes[used]));
            assert!(len >= r.buffer_len());
            used += len;
            n += 1;
        }
        assert!(used <= bytes.len());
        assert_eq!(n, usize::from(frame.record_count()));
    }
}
