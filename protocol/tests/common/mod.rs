//! Shared by the tests and the fuzz-corpus generator: the documented values of SPEC.md's hex test
//! vectors, and the extraction of those vectors from SPEC.md's text.
#![allow(dead_code)]

use skin_protocol::ethernet::{self, EthernetHeader};
use skin_protocol::*;

/// One documented vector.
pub enum Expected {
    /// A single record: decodes to this value, re-encodes to the same bytes.
    Record(Record),
    /// A frame (UDP payload), optionally inside an Ethernet header (then padded to 60 bytes).
    Frame {
        eth: Option<EthernetHeader>,
        header: FrameHeader,
        records: Vec<Record>,
        /// False for the forward-compatibility vector: a v1 encoder cannot reproduce the unknown
        /// record's body and the extended record's extra bytes.
        reencodes: bool,
    },
}

pub fn sample_a() -> CellSample {
    CellSample { cell: 5, force: [3, 512, 1023], proximity: 0x1234, accel: [0, -256, 511], temperature: [50, -10] }
}
pub fn sample_b() -> CellSample {
    CellSample { cell: 0x3FFE, force: [0, 0, 0], proximity: 65535, accel: [-512, 1, -1], temperature: [127, -128] }
}
pub fn event_a() -> Event {
    Event { cell: 5, modality: Modality::Force, channel: 1, value: 700, time_offset_us: 0 }
}
pub fn event_b() -> Event {
    Event { cell: 6, modality: Modality::Proximity, channel: 0, value: 40000, time_offset_us: 250 }
}
pub fn event_c() -> Event {
    Event { cell: 7, modality: Modality::Acceleration, channel: 2, value: (-300i16) as u16, time_offset_us: 1000 }
}
pub fn status() -> Status {
    Status {
        health: Health::CELLS_MISSING,
        cells_online: 252,
        cells_known: 253,
        sample_rate_hz: 250,
        uptime_s: 3600,
        dropped_records: 12,
        cell_errors: 3,
        rejected_commands: 1,
    }
}
pub fn keyframe_a() -> KeyframeEntry {
    KeyframeEntry {
        snapshot: 9,
        cells_total: 2,
        mode: Mode::Event,
        event_mask: EventMask(EventMask::FORCE.0 | EventMask::PROXIMITY.0),
        sample: sample_a(),
    }
}
pub fn keyframe_b() -> KeyframeEntry {
    KeyframeEntry {
        snapshot: 9,
        cells_total: 2,
        mode: Mode::Data,
        event_mask: EventMask(0),
        sample: CellSample { cell: 6, force: [4, 4, 5], proximity: 100, accel: [0, 0, 256], temperature: [60, 61] },
    }
}
pub fn ack_a() -> Ack {
    Ack { sequence: 77, index: 0, command: 0x10, cell: ALL_CELLS, status: AckStatus::Ok }
}
pub fn ack_b() -> Ack {
    Ack { sequence: 77, index: 3, command: 0x13, cell: 9, status: AckStatus::UnknownCell }
}
pub fn commands() -> [Command; 5] {
    [
        Command::SetMode {
            cell: ALL_CELLS,
            mode: Mode::Event,
            event_mask: EventMask(EventMask::FORCE.0 | EventMask::PROXIMITY.0),
        },
        Command::SetThreshold { cell: 5, modality: Modality::Force, channel: ALL_CHANNELS, threshold: 8 },
        Command::SetRate { cell: ALL_CELLS, rate_hz: 250 },
        Command::SetLed { cell: 9, rgb: [255, 0, 0] },
        Command::RequestKeyframe { cell: ALL_CELLS },
    ]
}

fn hdr(flags: Flags, sequence: u32, timestamp_ns: u64, record_count: u16) -> FrameHeader {
    FrameHeader { flags, box_id: 1, sequence, timestamp_ns, record_count }
}

/// Every vector of SPEC.md with its documented value, by name.
pub fn expected() -> Vec<(&'static str, Expected)> {
    use Expected::Record as R;
    let c = commands();
    let f = |header, records: Vec<Record>| Expected::Frame { eth: None, header, records, reencodes: true };
    vec![
        ("record-data", R(Record::Data(sample_a()))),
        ("record-event", R(Record::Event(event_c()))),
        ("record-status", R(Record::Status(status()))),
        ("record-keyframe", R(Record::Keyframe(keyframe_a()))),
        ("record-ack", R(Record::Ack(ack_b()))),
        ("record-set-mode", R(Record::Command(c[0]))),
        ("record-set-threshold", R(Record::Command(c[1]))),
        ("record-set-rate", R(Record::Command(c[2]))),
        ("record-set-led", R(Record::Command(c[3]))),
        ("record-request-keyframe", R(Record::Command(c[4]))),
        (
            "frame-data",
            f(hdr(Flags::NONE, 1000, 1_000_000_000, 2), vec![Record::Data(sample_a()), Record::Data(sample_b())]),
        ),
        (
            "frame-event",
            f(
                hdr(Flags::NONE, 1001, 1_004_000_000, 3),
                vec![Record::Event(event_a()), Record::Event(event_b()), Record::Event(event_c())],
            ),
        ),
        ("frame-heartbeat", f(hdr(Flags::RESTART, 0, 2_500_000, 1), vec![Record::Status(status())])),
        (
            "frame-keyframe",
            f(
                hdr(Flags::NONE, 1002, 1_008_000_000, 2),
                vec![Record::Keyframe(keyframe_a()), Record::Keyframe(keyframe_b())],
            ),
        ),
        ("frame-ack", f(hdr(Flags::NONE, 1003, 1_008_500_000, 2), vec![Record::Ack(ack_a()), Record::Ack(ack_b())])),
        (
            "frame-command",
            f(hdr(Flags::COMMAND, 77, 5_000_000_000, 5), c.iter().map(|c| Record::Command(*c)).collect()),
        ),
        (
            "frame-forward-compat",
            Expected::Frame {
                eth: None,
                header: hdr(Flags(0x84), 1004, 1_012_000_000, 3),
                records: vec![
                    Record::Unknown { kind: 0x7E, len: 5 },
                    Record::Data(sample_a()),
                    Record::Event(event_a()),
                ],
                reencodes: false,
            },
        ),
        (
            "frame-ethernet",
            Expected::Frame {
                eth: Some(EthernetHeader::skin([0x02, 0, 0, 0, 0, 0x01], [0x02, 0, 0, 0, 0, 0x0A])),
                header: hdr(Flags::NONE, 1005, 1_016_000_000, 1),
                records: vec![Record::Event(event_b())],
                reencodes: true,
            },
        ),
    ]
}

/// Encode a vector's documented value with the crate (v1 encoder).
pub fn encode(e: &Expected) -> Vec<u8> {
    match e {
        Expected::Record(r) => {
            let mut buf = vec![0u8; r.buffer_len()];
            let n = r.emit(&mut buf).expect("emit record");
            buf.truncate(n);
            buf
        }
        Expected::Frame { eth, header, records, .. } => {
            let frame = encode_frame(header, records).expect("encode frame");
            match eth {
                None => frame,
                Some(h) => {
                    let mut out = vec![0u8; ethernet::HEADER_LEN];
                    h.emit(&mut out).expect("eth header");
                    out.extend_from_slice(&frame);
                    out.resize(out.len().max(ethernet::MIN_FRAME_LEN), 0);
                    out
                }
            }
        }
    }
}

/// Marker that opens a vector block in SPEC.md: "```hex name=NAME".
pub const FENCE: &str = "```hex name=";

/// All vector blocks of SPEC.md as (name, bytes). Bytes are whitespace-separated hex pairs.
pub fn spec_vectors(spec: &str) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    let mut lines = spec.lines();
    while let Some(line) = lines.next() {
        let Some(name) = line.trim().strip_prefix(FENCE) else { continue };
        let mut bytes = Vec::new();
        for l in lines.by_ref() {
            if l.trim_start().starts_with("```") {
                break;
            }
            for tok in l.split_whitespace() {
                let b = u8::from_str_radix(tok, 16).unwrap_or_else(|_| panic!("vector {name}: bad hex {tok:?}"));
                assert_eq!(tok.len(), 2, "vector {name}: token {tok:?} is not one byte");
                bytes.push(b);
            }
        }
        out.push((name.trim().to_string(), bytes));
    }
    out
}

/// Render bytes as SPEC.md writes them: 16 per line.
pub fn hex_block(name: &str, bytes: &[u8]) -> String {
    let mut s = format!("{FENCE}{name}\n");
    for chunk in bytes.chunks(16) {
        let line: Vec<String> = chunk.iter().map(|b| format!("{b:02x}")).collect();
        s.push_str(&line.join(" "));
        s.push('\n');
    }
    s.push_str("```\n");
    s
}
