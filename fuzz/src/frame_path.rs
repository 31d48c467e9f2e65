//! `frame_path`: the daemon's frame path after decode, as a stateful target. The input is a
//! sequence of operations that build a box's frames (flags with RESTART / OVERFLOW / COMMAND and
//! reserved bits, a sequence one ahead, a few ahead or behind, or anywhere; DATA, EVENT,
//! KEYFRAME, STATUS and ACK records for the configured cells and unknown ones), raw frame bytes,
//! drains of the ingress queue and control ticks. Every frame goes two ways:
//!
//! - the sans-IO path: `skin_protocol::decode` -> `FrameAcceptor::accept` -> `SkinState::on_record`
//!   with the frame's `FrameStamp` (box, arrival, order), as the replay runs it;
//! - the daemon's: `FrameHandler::on_frame` (ACKs against a real `BoxCommander`, STATUS and
//!   snapshot requests, the queue's full-frame policy) -> the ingress queue -> `Pipeline` (the
//!   control thread's `on_skin_from` and `tick`).
//!
//! Invariants (SPEC.md 3.3): per cell and channel the order of the frame that set it never
//! decreases; a channel's raw value changes only by a record of a frame not older than what set
//! it (the channel's order becomes that frame's), or when the cell falls silent (zeroed); orders
//! of applied frames are unique, those of non-late frames strictly increase and a late frame's is
//! below the newest's; a gap over the window is a resync; the box counters add up and the two
//! paths count the same; every queued frame marker carries the order its frame was accepted with;
//! every tick's command is finite and within the joint velocity limits.

use std::collections::{HashSet, VecDeque};
use std::net::UdpSocket;
use std::sync::atomic::Ordering;
use std::sync::{Arc, OnceLock};

use skin_protocol::{
    Ack, AckStatus, CellSample, Event, EventMask, Flags, FrameHeader, Health, KeyframeEntry, Modality, Mode, Record,
    Status,
};
use skind::config::Config;
use skind::control_socket::SharedNoise;
use skind::daemon::commands::AckLog;
use skind::daemon::{BoxCommander, BoxSetup, FrameHandler};
use skind::pipeline::accept::counters::{BoxCounters, BoxCountersSnapshot};
use skind::pipeline::accept::{FrameAcceptor, MAX_RECORDS, Refused};
use skind::pipeline::{FrameStamp, Pipeline, RobotInput, SkinInput, SkinState, TickInput};
use skind::runtime::doorbell::Doorbell;
use skind::runtime::params::MIN_QUEUE_CAPACITY;
use skind::runtime::queue::{RecordConsumer, record_queue};
use skind::runtime::rt::monotonic_ns;
use skind::skin::CellIndex;
use skind::skin::SkinMode;

/// Operations per input at most (bounds the work of one input).
const MAX_OPS: usize = 256;
/// The configured box (config/minimal.toml).
const BOX: u16 = 1;
const MS: u64 = 1_000_000;

use crate::minimal_config as config;

/// The box's command address (a socket of this process, drained before every input) and the
/// socket the commander sends from: created once per process.
struct Link {
    box_rx: UdpSocket,
    tx: socket2::Socket,
}

fn link() -> &'static Link {
    static LINK: OnceLock<Link> = OnceLock::new();
    LINK.get_or_init(|| {
        let box_rx = UdpSocket::bind("127.0.0.1:0").expect("a loopback socket");
        box_rx.set_nonblocking(true).expect("non-blocking");
        let tx = socket2::Socket::from(UdpSocket::bind("127.0.0.1:0").expect("a loopback socket"));
        Link { box_rx, tx }
    })
}

fn drain_box_socket(rx: &UdpSocket) {
    let mut buf = [0u8; 2048];
    while rx.recv(&mut buf).is_ok() {}
}

/// Cell ids a record names: the four configured, an unknown one, "all cells", anything.
fn cell_id(b: u8, input: &mut crate::input::Input<'_>) -> u16 {
    match b % 8 {
        0..=3 => u16::from(b % 8) + 1,
        4 => 5,
        5 => skin_protocol::ALL_CELLS,
        6 => 1,
        _ => input.u16().unwrap_or(0),
    }
}

fn sample(cell: u16, input: &mut crate::input::Input<'_>) -> CellSample {
    let v = input.u16().unwrap_or(0);
    let f = |s: u16| (v.rotate_left(u32::from(s)) & 0x3FF).min(1023);
    CellSample { cell, force: [f(0), f(3), f(7)], proximity: v.wrapping_mul(37), accel: [0, 0, 0], temperature: [0, 0] }
}

/// One record from the input.
fn record(input: &mut crate::input::Input<'_>, acks: u32) -> Option<Record> {
    let kind = input.u8()?;
    let cb = input.u8()?;
    let cell = cell_id(cb, input);
    Some(match kind % 8 {
        0 | 1 => Record::Data(sample(cell, input)),
        2 | 3 => {
            let m = input.u8()?;
            Record::Event(Event {
                cell,
                modality: Modality::from(m % 5),
                channel: m >> 5,
                value: input.u16()?,
                time_offset_us: 0,
            })
        }
        4 => {
            let s = input.u8()?;
            Record::Keyframe(KeyframeEntry {
                snapshot: u16::from(s & 0x3),
                cells_total: u16::from(s >> 4),
                mode: Mode::from((s >> 2) & 0x3),
                event_mask: EventMask(EventMask::FORCE.0 | EventMask::PROXIMITY.0),
                sample: sample(cell, input),
            })
        }
        5 => {
            let h = input.u8()?;
            let online = u16::from(h & 0x7);
            Record::Status(Status {
                health: if online < 4 { Health::CELLS_MISSING } else { Health::OK },
                cells_online: online,
                cells_known: u16::from(h >> 6) * 2,
                ..Status::default()
            })
        }
        6 => {
            let s = input.u8()?;
            // A sequence the commander sent (it starts at 1), one it did not, or anything.
            let sequence = match s % 4 {
                0 | 1 => 1 + u32::from(s >> 2) % acks.max(1),
                2 => acks + 1 + u32::from(s >> 2),
                _ => input.u32()?,
            };
            Record::Ack(Ack { sequence, index: 0, command: 0x10, cell, status: AckStatus::from(s >> 6) })
        }
        _ => Record::Unknown { kind: 0x7E, len: 2 + (cb % 4) },
    })
}

/// The sans-IO path's own account of what it was given and what it applied.
#[derive(Default)]
struct Tally {
    decode_errors: u64,
    foreign_boxes: u64,
    command_frames: u64,
    too_many: u64,
    applied: u64,
    duplicates: u64,
    out_of_window: u64,
    late: u64,
    gaps: u64,
    /// Frames lost before resyncs (counted in `sequence_gaps`, not in any frame's `gaps`).
    resync_lost: u64,
    /// Records handed to the skin state, by kind: DATA, EVENT, KEYFRAME, STATUS.
    records: [u64; 4],
    acks: u64,
    /// Order of the newest non-late frame applied.
    newest: u64,
    orders: HashSet<u64>,
}

/// What the checks compare before and after a record: per cell its raw channels, channel orders
/// and box.
type CellView = ([u16; 4], [u64; 4], Option<u16>);
/// The cells of config/minimal.toml.
const CELLS: usize = 4;

/// Per cell (on the stack: it is taken around every record).
fn view(skin: &SkinState) -> [CellView; CELLS] {
    std::array::from_fn(|i| {
        (skin.raw_channels(i).unwrap_or_default(), skin.channel_orders(i).unwrap_or_default(), skin.cell_box(i))
    })
}

/// SPEC.md 3.3's freshness across one record of `stamp`'s frame (or a tick, `stamp` None): no
/// channel's order goes back, and a raw value changes only with its order set to the frame's,
/// or by the cell falling silent (zeroed, its orders those of its box's newest frame).
fn check_freshness(skin: &SkinState, before: &[CellView], stamp: Option<&FrameStamp>, what: &str) {
    for (i, (b, a)) in before.iter().zip(view(skin)).enumerate() {
        let silent = skin.is_silent(i);
        for c in 0..4 {
            if a.2 == b.2 {
                assert!(a.1[c] >= b.1[c], "{what}: cell {i} channel {c}: order went back {} -> {}", b.1[c], a.1[c]);
            }
            let by_frame = stamp.is_some_and(|s| a.1[c] == s.order);
            if a.1[c] != b.1[c] {
                assert!(
                    by_frame || silent,
                    "{what}: cell {i} channel {c}: order {} -> {} not the frame's",
                    b.1[c],
                    a.1[c]
                );
            }
            if a.0[c] != b.0[c] {
                assert!(
                    by_frame || (silent && a.0[c] == 0),
                    "{what}: cell {i} channel {c}: raw {} -> {} with order {} -> {} (frame {:?}, silent {silent})",
                    b.0[c],
                    a.0[c],
                    b.1[c],
                    a.1[c],
                    stamp.map(|s| s.order)
                );
            }
        }
    }
}

fn is_queued(r: &Record) -> bool {
    matches!(r, Record::Data(_) | Record::Event(_) | Record::Status(_) | Record::Keyframe(_))
}

/// The sans-IO path for one datagram.
fn direct(
    bytes: &[u8],
    arrival_ns: u64,
    accept: &mut FrameAcceptor,
    counters: &BoxCounters,
    skin: &mut SkinState,
    t: &mut Tally,
) -> Option<(u64, u32)> {
    let Ok((header, records)) = skin_protocol::decode(bytes) else {
        t.decode_errors += 1;
        return None;
    };
    if header.box_id != BOX {
        t.foreign_boxes += 1;
        return None;
    }
    let resyncs = counters.resyncs.load(Ordering::Relaxed);
    let gaps_before = counters.sequence_gaps.load(Ordering::Relaxed);
    let frame = match accept.accept(&header, records, counters, arrival_ns) {
        Ok(f) => f,
        Err(r) => {
            match r {
                Refused::CommandFrame => t.command_frames += 1,
                Refused::TooManyRecords => t.too_many += 1,
                Refused::Duplicate => t.duplicates += 1,
                Refused::OutOfWindow => t.out_of_window += 1,
            }
            assert!(accept.records().is_empty(), "a refused frame keeps no records");
            return None;
        }
    };
    t.applied += 1;
    assert!(t.orders.insert(frame.order), "order {} given twice ({frame:?})", frame.order);
    if frame.late {
        t.late += 1;
        assert!(frame.order < t.newest, "late frame {frame:?} not older than the newest {}", t.newest);
    } else {
        assert!(frame.order > t.newest, "frame {frame:?} not newer than the newest {}", t.newest);
        t.newest = frame.order;
    }
    let resynced = counters.resyncs.load(Ordering::Relaxed) > resyncs;
    assert_eq!(frame.resynced, resynced, "{frame:?}");
    // A gap is inside the window; the frames lost before a resync are counted apart (no storm).
    assert!(frame.gaps <= skin_protocol::SEQUENCE_WINDOW, "a gap of {} frames ({frame:?})", frame.gaps);
    let counted = counters.sequence_gaps.load(Ordering::Relaxed) - gaps_before;
    if resynced {
        assert_eq!(frame.gaps, 0, "{frame:?}");
        t.resync_lost += counted;
    } else {
        assert_eq!(counted, u64::from(frame.gaps), "{frame:?}");
    }
    t.gaps += u64::from(frame.gaps);
    assert!(accept.records().len() <= MAX_RECORDS);
    let stamp = FrameStamp { box_id: header.box_id, arrival_ns, order: frame.order };
    for r in accept.records() {
        match r {
            Record::Data(_) => t.records[0] += 1,
            Record::Event(_) => t.records[1] += 1,
            Record::Keyframe(_) => t.records[2] += 1,
            Record::Status(_) => t.records[3] += 1,
            Record::Ack(_) => t.acks += 1,
            _ => {}
        }
        if is_queued(r) {
            let before = view(skin);
            skin.on_record(r, &stamp);
            check_freshness(skin, &before, Some(&stamp), "sans-IO path");
        }
    }
    Some((frame.order, frame.gaps))
}

/// The daemon's side: the handler, its queue and the control thread's pipeline.
struct Daemon {
    handler: FrameHandler,
    queue: RecordConsumer<SkinInput>,
    pipeline: Pipeline,
    /// Markers expected in the queue: (arrival, order, gaps) of every frame queued whole.
    expected: VecDeque<(u64, u64, u32)>,
    /// The frame whose records are being drained.
    stamp: Option<FrameStamp>,
    markers: u64,
}

impl Daemon {
    fn drain(&mut self) {
        while let Some(item) = self.queue.pop() {
            let before = view(self.pipeline.skin());
            self.pipeline.on_skin_from(0, &item);
            match item {
                SkinInput::Frame { box_id, arrival_ns, gaps, order } => {
                    self.markers += 1;
                    let want = self.expected.pop_front();
                    assert_eq!(want, Some((arrival_ns, order, gaps)), "the queue's frame marker");
                    assert_eq!(box_id, BOX);
                    self.stamp = Some(FrameStamp { box_id, arrival_ns, order });
                }
                SkinInput::Record(r) => {
                    assert!(is_queued(&r), "{r:?} queued");
                    let stamp = self.stamp.expect("records follow their frame's marker");
                    check_freshness(self.pipeline.skin(), &before, Some(&stamp), "daemon path");
                }
            }
        }
    }
}

/// The box counters both paths keep alike.
fn acceptance(s: &BoxCountersSnapshot) -> [u64; 11] {
    [
        s.frames,
        s.records,
        s.duplicates,
        s.reordered,
        s.out_of_window,
        s.resyncs,
        s.restarts,
        s.sequence_gaps,
        s.unknown_records,
        s.unknown_flags,
        s.box_overflows,
    ]
}

pub fn frame_path(data: &[u8]) {
    let mut input = crate::input::Input::new(data);
    let Some(setup) = input.u8() else { return };
    let cfg = config();
    assert_eq!(cfg.skin().cells.len(), CELLS);
    let mode = if setup & 1 == 0 { SkinMode::Data } else { SkinMode::Event };
    let link = link();
    drain_box_socket(&link.box_rx);

    // The sans-IO path.
    let mut accept = FrameAcceptor::new();
    let counters = BoxCounters::new();
    let mut skin = SkinState::new(cfg.robot(), cfg.skin(), &cfg.thresholds(), &cfg.gains(), mode);
    let mut t = Tally::default();

    // The daemon's path.
    let mut entry = cfg.skin().boxes[0].clone();
    entry.command = Some(link.box_rx.local_addr().expect("bound").to_string());
    let Ok(tx) = link.tx.try_clone() else { return };
    let commander =
        Arc::new(BoxCommander::new(&entry, BoxSetup::from_config(cfg.skin()), tx).expect("a UDP commander"));
    commander.mark_mode(mode);
    let ids: Vec<u16> = cfg.skin().cells.iter().map(|c| c.id).collect();
    let noise = Arc::new(SharedNoise::new(&ids));
    if setup & 2 != 0 {
        noise.start();
    }
    let capacity = if setup & 4 == 0 { MIN_QUEUE_CAPACITY } else { 2 * MIN_QUEUE_CAPACITY };
    let (producer, queue) = record_queue::<SkinInput>(capacity);
    let acked: Arc<AckLog> = commander.acked.clone();
    let handler = FrameHandler::new(
        BOX,
        producer,
        Arc::new(BoxCounters::new()),
        Arc::new(CellIndex::new(&cfg.skin().cells).expect("the config's cells")),
        noise,
        commander.clone(),
        acked,
        Arc::new(Doorbell::new()),
    );
    let mut d = Daemon {
        handler,
        queue,
        pipeline: Pipeline::new(&cfg.pipeline(), mode, false),
        expected: VecDeque::new(),
        stamp: None,
        markers: 0,
    };

    // Arrivals on the PC's clock, after the mode was commanded (so that resends are due).
    let mut now = monotonic_ns() + 1_000 * MS;
    let mut seq: u32 = 0;
    let mut buf = [0u8; 1600];
    // Commands sent so far (a COMMAND sequence the commander gave out: ACKs may name them).
    let mut sent = 1u32;
    for _ in 0..MAX_OPS {
        let Some(op) = input.u8() else { break };
        let Some(dt) = input.u8() else { break };
        now += u64::from(dt) * u64::from(dt) * 10_000; // 0 .. 650 ms
        let bytes: &[u8] = match op % 8 {
            0..=4 => {
                let Some(fl) = input.u8() else { break };
                let Some(sq) = input.u8() else { break };
                let mut flags = Flags::NONE;
                if fl & 0x01 != 0 && fl & 0x80 != 0 {
                    flags = flags.union(Flags::COMMAND);
                }
                if fl & 0x02 != 0 {
                    flags = flags.union(Flags::RESTART);
                }
                if fl & 0x04 != 0 {
                    flags = flags.union(Flags::OVERFLOW);
                }
                if fl & 0x40 != 0 {
                    flags = flags.union(Flags(0x08));
                }
                seq = match sq % 8 {
                    0..=3 => seq.wrapping_add(1),
                    4 => seq.wrapping_add(u32::from(sq >> 3)),
                    5 => seq.wrapping_sub(u32::from(sq >> 3)),
                    6 => seq.wrapping_add(u32::from(sq >> 3) * 8),
                    _ => input.u32().unwrap_or(0),
                };
                let box_id = if fl & 0x30 == 0x30 { 2 } else { BOX };
                let timestamp_ns = u64::from(fl >> 3 & 0x3);
                let header = FrameHeader { flags, box_id, sequence: seq, timestamp_ns, record_count: 0 };
                let Some(n) = input.u8() else { break };
                let mut records = Vec::with_capacity(8);
                if n >= 0xF0 {
                    // The fullest frames: 148 EVENTs (1500 bytes), or one more.
                    let e = Record::Event(Event {
                        cell: 1,
                        modality: Modality::Force,
                        channel: 0,
                        value: 9,
                        time_offset_us: 0,
                    });
                    records.resize(MAX_RECORDS + usize::from(n & 1), e);
                } else {
                    for _ in 0..n % 8 {
                        match record(&mut input, sent) {
                            Some(r) => records.push(r),
                            None => break,
                        }
                    }
                }
                match skin_protocol::emit_frame(&header, &records, &mut buf) {
                    Ok(len) => &buf[..len],
                    Err(_) => continue,
                }
            }
            5 => {
                let Some(n) = input.u8() else { break };
                let Some(b) = input.take(usize::from(n)) else { break };
                b
            }
            6 => {
                d.drain();
                continue;
            }
            _ => {
                d.drain();
                tick(&mut d, cfg, now, op);
                continue;
            }
        };
        let drops = d.handler.counters.queue_drops.load(Ordering::Relaxed);
        let accepted = direct(bytes, now, &mut accept, &counters, &mut skin, &mut t);
        d.handler.on_frame(bytes, now);
        let dropped = d.handler.counters.queue_drops.load(Ordering::Relaxed) > drops;
        if let Some((order, gaps)) = accepted
            && !dropped
        {
            d.expected.push_back((now, order, gaps));
        }
        assert!(!(dropped && accepted.is_none()), "a frame not applied was dropped from the queue");
        sent = sent.max(sent_commands(&commander));
        let a = counters.snapshot(BOX);
        let b = d.handler.counters.snapshot(BOX);
        assert_eq!(acceptance(&a), acceptance(&b), "the acceptor's counters, sans-IO path vs ingress");
        assert_eq!(a.kinds, b.kinds);
    }
    d.drain();
    assert!(d.expected.is_empty(), "frames queued but never drained: {:?}", d.expected);

    // Counters add up.
    let a = counters.snapshot(BOX);
    assert_eq!(a.frames, t.applied + t.duplicates + t.out_of_window, "frames = applied + duplicates + out of window");
    assert_eq!(a.reordered, t.late);
    assert_eq!(a.sequence_gaps, t.gaps + t.resync_lost);
    assert_eq!(a.duplicates, t.duplicates);
    assert_eq!(a.out_of_window, t.out_of_window);
    assert_eq!(a.foreign_sources, t.command_frames);
    assert_eq!(a.malformed_frames, t.too_many);
    let kinds = a.kinds;
    assert_eq!(kinds.data, t.records[0]);
    assert_eq!(kinds.force_events + kinds.proximity_events + kinds.other_events, t.records[1]);
    assert_eq!(kinds.keyframes, t.records[2]);
    assert_eq!(kinds.heartbeats, t.records[3]);
    let sc = skin.counters();
    assert_eq!([sc.samples, sc.events, sc.keyframes, sc.heartbeats], t.records, "records the skin state was given");
    assert!(sc.stale_records <= t.records.iter().sum::<u64>());

    let b = d.handler.counters.snapshot(BOX);
    assert_eq!(b.malformed_frames, t.decode_errors + t.too_many, "malformed = undecodable + too many records");
    assert_eq!(b.foreign_sources, t.foreign_boxes + t.command_frames, "foreign = other boxes + COMMAND frames");
    assert_eq!(d.markers + b.queue_drops, t.applied, "every applied frame queued whole or dropped whole");
    assert!(b.unsolicited_acks <= t.acks);
    if mode == SkinMode::Data {
        assert_eq!(b.keyframe_requests, 0, "data mode asks for no keyframes");
    }
    // The pipeline was given exactly the queued frames' records.
    let pc = d.pipeline.skin().counters();
    assert!(pc.samples <= sc.samples && pc.events <= sc.events && pc.keyframes <= sc.keyframes);
    if b.queue_drops == 0 {
        assert_eq!([pc.samples, pc.events, pc.keyframes, pc.heartbeats], t.records);
    }
}

/// COMMAND frames the commander sent: its next sequence is the first it would not have sent.
fn sent_commands(c: &BoxCommander) -> u32 {
    (1..=64u32).take_while(|&s| c.has_sent(s)).count() as u32
}

/// One control tick at `now`, with the robot at one of a few poses; the command must be finite
/// and within the joint velocity limits, and the skin state changes only by cells falling
/// silent.
fn tick(d: &mut Daemon, cfg: &Config, now: u64, op: u8) {
    let q = match op >> 6 {
        0 => [0.0, -1.57, 1.57, -1.57, -1.57, 0.0],
        1 => [0.3, -1.2, 1.0, -1.4, -1.57, 0.2],
        2 => [0.0; 6],
        _ => [1.0, -2.0, 2.0, -1.0, 1.0, -1.0],
    };
    let robot = RobotInput { stamp_ns: now, q, qd: [0.0; 6], safety_normal: true, program_playing: true };
    let before = view(d.pipeline.skin());
    let out = d.pipeline.tick(&TickInput { now_ns: now, robot: Some(robot), rtde_connected: true, overruns: 0 });
    check_freshness(d.pipeline.skin(), &before, None, "tick");
    for (j, v) in out.qd_cmd.iter().enumerate() {
        let limit = cfg.robot().limits[j].qd_max;
        assert!(v.is_finite() && v.abs() <= limit * (1.0 + 1e-9), "joint {j}: qd_cmd {v} beyond {limit}");
    }
    assert!(out.tau_skin.iter().all(|v| v.is_finite()), "tau_skin {:?}", out.tau_skin);
}
