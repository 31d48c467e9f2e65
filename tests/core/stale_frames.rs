//! Late, duplicate and stray frames (SPEC.md 3.3), built by hand from the SPEC and fed through
//! the replay harness, which decides on frames as the daemon's ingress does (the same
//! `FrameAcceptor`) and runs the daemon's pipeline:
//!
//! - a frame that arrives again after a newer one (a network duplicate) or late (reordered)
//!   never sets a cell back to an older state: a stale press never undoes a newer release, for
//!   events, DATA samples and KEYFRAMEs alike;
//! - one stray frame, however far behind or ahead, is not applied, counts no gap and does not
//!   fault the daemon with a sequence-gap storm.

use skin_protocol::{CellSample, Event, Flags, FrameHeader, KeyframeEntry, Modality, Mode, Record, Status};
use skind::config::{self, Config};
use skind::pipeline::RobotInput;
use skind::pipeline::supervisor::SupervisorState;
use skind::replay::{Replayer, Timed};
use skind::skin::SkinMode;

const PERIOD_NS: u64 = 2_000_000;
const Q0: [f64; 6] = [0.0, -1.2, 1.4, -1.8, -1.57, 0.0];
/// Raw force counts of a firm press (about 0.3 of full scale) and of a released cell.
const PRESSED: u16 = 300;
const RELEASED: u16 = 4;

fn config() -> Config {
    config::load(concat!(env!("CARGO_MANIFEST_DIR"), "/config/minimal.toml")).expect("minimal config")
}

fn frame(sequence: u32, flags: Flags, records: &[Record]) -> Vec<u8> {
    frame_of(1, sequence, flags, records)
}

fn frame_of(box_id: u16, sequence: u32, flags: Flags, records: &[Record]) -> Vec<u8> {
    let header = FrameHeader { flags, box_id, sequence, timestamp_ns: u64::from(sequence) * 1000, record_count: 0 };
    let mut buf = [0u8; 1472];
    let n = skin_protocol::emit_frame(&header, records, &mut buf).expect("frame fits");
    buf[..n].to_vec()
}

fn heartbeat() -> Record {
    Record::Status(Status { cells_online: 4, cells_known: 4, sample_rate_hz: 250, ..Default::default() })
}

fn sample(cell: u16, f: u16) -> CellSample {
    CellSample { cell, force: [f; 3], proximity: 0, accel: [0, 0, 256], temperature: [60, 60] }
}

fn force_events(cell: u16, f: u16) -> [Record; 3] {
    [0, 1, 2]
        .map(|channel| Record::Event(Event { cell, modality: Modality::Force, channel, value: f, time_offset_us: 0 }))
}

fn snapshot(id: u16, force_of_cell_1: u16) -> Vec<Record> {
    (1..=4)
        .map(|cell| {
            let f = if cell == 1 { force_of_cell_1 } else { RELEASED };
            Record::Keyframe(KeyframeEntry {
                snapshot: id,
                cells_total: 4,
                mode: Mode::Event,
                event_mask: skind::pipeline::EVENT_MODALITIES,
                sample: sample(cell, f),
            })
        })
        .collect()
}

/// The replay with an arm that follows the command from Q0, and a clock; frames go in one per
/// tick.
struct Rig {
    r: Replayer,
    now: u64,
    q: [f64; 6],
    qd: [f64; 6],
}

impl Rig {
    fn new(mode: SkinMode) -> Self {
        Self::with(&config(), mode)
    }

    fn with(config: &Config, mode: SkinMode) -> Self {
        Self { r: Replayer::new(&config.pipeline(), mode), now: 1_000_000_000, q: Q0, qd: [0.0; 6] }
    }

    /// Delivers `bytes` (if any) and runs one tick; returns the commanded joint speeds.
    fn tick(&mut self, bytes: Option<Vec<u8>>) -> [f64; 6] {
        self.now += PERIOD_NS;
        if let Some(bytes) = bytes {
            self.r.push(Timed::Skin { arrival_ns: self.now, bytes });
        }
        self.r.push(Timed::Robot(RobotInput {
            stamp_ns: self.now,
            q: self.q,
            qd: self.qd,
            safety_normal: true,
            program_playing: true,
        }));
        let qd = self.r.tick(self.now).qd_cmd;
        for l in 0..6 {
            self.q[l] += qd[l] * PERIOD_NS as f64 * 1e-9;
        }
        self.qd = qd;
        qd
    }

    fn fz_of_cell_1(&self) -> f64 {
        self.r.pipeline().skin().fz_all()[0]
    }

    fn active_cells(&self) -> usize {
        self.r.pipeline().status().torque.active_cells
    }
}

fn speed(qd: &[f64; 6]) -> f64 {
    qd.iter().map(|v| v.abs()).fold(0.0, f64::max)
}

/// The probe: in event mode a cell is pressed in one frame and released in a later one;
/// the press frame arrives again 4 frames behind the newest. It used to be applied: the cell
/// stayed active and the arm kept moving for good.
#[test]
fn a_duplicate_press_after_the_release_is_not_applied_in_event_mode() {
    let mut rig = Rig::new(SkinMode::Event);
    rig.tick(Some(frame(0, Flags::RESTART, &snapshot(1, RELEASED))));
    for seq in 1..20 {
        rig.tick(Some(frame(seq, Flags::NONE, &[heartbeat()])));
    }
    let press = frame(20, Flags::NONE, &force_events(1, PRESSED));
    rig.tick(Some(press.clone()));
    assert!(rig.fz_of_cell_1() > 1.0, "the press is felt: F_z {}", rig.fz_of_cell_1());
    for seq in 21..24 {
        rig.tick(Some(frame(seq, Flags::NONE, &[heartbeat()])));
    }
    rig.tick(Some(frame(24, Flags::NONE, &force_events(1, RELEASED))));
    assert_eq!(rig.active_cells(), 0, "released");
    // The press again, 4 frames behind the newest.
    rig.tick(Some(press));
    assert_eq!((rig.active_cells(), rig.fz_of_cell_1()), (0, 0.0), "a duplicate press resurrected the touch");
    let mut last = [0.0; 6];
    for seq in 25..1025 {
        last = rig.tick(Some(frame(seq, Flags::NONE, &[heartbeat()])));
    }
    assert!(speed(&last) < 1e-3, "the arm still moves 2 s after the release: {last:?}");
    assert_eq!(rig.r.pipeline().status().state, SupervisorState::Active);
    let c = rig.r.counters();
    assert_eq!((c.duplicates, c.sequence_gaps), (1, 0));
}

/// A frame reordered in the network (the press arrives after the release it preceded) is late:
/// its records set only what no newer frame set. Other cells' news in it are kept.
#[test]
fn a_late_press_never_undoes_a_newer_release_and_its_other_news_is_kept() {
    for mode in [SkinMode::Event, SkinMode::Data] {
        let mut rig = Rig::new(mode);
        let (press, release, cell_2_pressed) = match mode {
            SkinMode::Event => (
                force_events(1, PRESSED).to_vec(),
                force_events(1, RELEASED).to_vec(),
                force_events(2, PRESSED).to_vec(),
            ),
            SkinMode::Data => (
                vec![Record::Data(sample(1, PRESSED))],
                vec![Record::Data(sample(1, RELEASED))],
                vec![Record::Data(sample(2, PRESSED))],
            ),
        };
        rig.tick(Some(frame(0, Flags::RESTART, &snapshot(1, RELEASED))));
        let mut late = press.clone();
        late.extend(cell_2_pressed);
        // Frame 11 (the release) overtakes frame 10 (cell 1 pressed, cell 2 pressed).
        rig.tick(Some(frame(11, Flags::NONE, &release)));
        rig.tick(Some(frame(10, Flags::NONE, &late)));
        assert_eq!(rig.fz_of_cell_1(), 0.0, "{mode:?}: the late press undid the newer release");
        assert!(rig.r.pipeline().skin().fz_all()[1] > 1.0, "{mode:?}: cell 2's press in the late frame is lost");
        let c = rig.r.counters();
        assert_eq!((c.reordered, c.duplicates), (1, 0), "{mode:?}");
        assert_eq!(rig.r.pipeline().status().skin.stale_records, press.len() as u64, "{mode:?}");
    }
}

/// A late frame of an older snapshot (cell 1 pressed) after a newer event released it.
#[test]
fn a_late_keyframe_never_undoes_a_newer_release() {
    let mut rig = Rig::new(SkinMode::Event);
    rig.tick(Some(frame(0, Flags::RESTART, &snapshot(1, PRESSED))));
    assert!(rig.fz_of_cell_1() > 1.0);
    // Frame 2 releases cell 1; frame 1, the same snapshot sent again before the release,
    // arrives after it, and so does the RESTART frame again (a network duplicate).
    rig.tick(Some(frame(2, Flags::NONE, &force_events(1, RELEASED))));
    assert_eq!(rig.fz_of_cell_1(), 0.0);
    rig.tick(Some(frame(0, Flags::RESTART, &snapshot(1, PRESSED))));
    assert_eq!(rig.fz_of_cell_1(), 0.0, "the repeated RESTART frame's snapshot undid the release");
    rig.tick(Some(frame(3, Flags::NONE, &[heartbeat()])));
    rig.tick(Some(frame(1, Flags::NONE, &snapshot(1, PRESSED))));
    assert_eq!(rig.fz_of_cell_1(), 0.0, "the late snapshot undid the release");
    assert_eq!(rig.active_cells(), 0);
}

/// SPEC.md 3.3: one frame 5000 behind, 65 behind (85 ms at 750 frames/s), or 2^31 - 2 ahead is
/// not newer and no gap. Each used to count as thousands to billions of lost frames, fault the
/// daemon with a sequence-gap storm, and have its records (here: a press) applied.
#[test]
fn a_single_stray_frame_far_behind_or_ahead_counts_no_gap_and_is_not_applied() {
    for offset in [-5000i64, -65, (1 << 31) - 2, 1 << 20] {
        let mut rig = Rig::new(SkinMode::Data);
        let mut seq = 100_000u32;
        let released = [Record::Data(sample(1, RELEASED)), heartbeat()];
        for _ in 0..300 {
            rig.tick(Some(frame(seq, Flags::NONE, &released)));
            seq += 1;
        }
        assert_eq!(rig.r.pipeline().status().state, SupervisorState::Active, "offset {offset}");
        let stray = (i64::from(seq - 1) + offset) as u32;
        rig.tick(Some(frame(stray, Flags::NONE, &[Record::Data(sample(1, PRESSED))])));
        assert_eq!(rig.fz_of_cell_1(), 0.0, "offset {offset}: the stray frame's press was applied");
        for _ in 0..1000 {
            rig.tick(Some(frame(seq, Flags::NONE, &released)));
            seq += 1;
        }
        let c = rig.r.counters();
        assert_eq!((c.sequence_gaps, c.out_of_window, c.restarts), (0, 1, 0), "offset {offset}");
        assert_eq!(rig.r.pipeline().status().state, SupervisorState::Active, "offset {offset}");
        let applied = rig.r.pipeline().status().skin.samples;
        assert_eq!(applied, 1300, "offset {offset}: every one of the box's own frames is applied");
    }
}

/// A box whose RESTART frame was lost (or which came back after losing more than the window)
/// is followed again after four frames in a row outside the window; the frames lost are counted
/// only when the run lies ahead.
#[test]
fn a_box_that_restarted_without_its_restart_frame_is_followed_after_four_frames() {
    let mut rig = Rig::new(SkinMode::Data);
    for seq in 50_000..50_100 {
        rig.tick(Some(frame(seq, Flags::NONE, &[Record::Data(sample(1, RELEASED)), heartbeat()])));
    }
    for seq in 0..4 {
        rig.tick(Some(frame(seq, Flags::NONE, &[Record::Data(sample(1, PRESSED)), heartbeat()])));
    }
    assert!(rig.fz_of_cell_1() > 1.0, "the restarted box's fourth frame is applied");
    let c = rig.r.counters();
    assert_eq!((c.out_of_window, c.restarts, c.sequence_gaps), (3, 1, 0));
}

/// A cell heard through a second box (a cell table without `box` keys, a cable moved) takes that
/// box's frames; a late frame of the first box, from before the move, must not set it back.
#[test]
fn a_late_frame_of_the_box_a_cell_left_does_not_set_it_back() {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/config/minimal.toml")).unwrap().replace(
        "[[skin.cell]]\nid = 1\n",
        "[[skin.box]]\nid = 2\ntransport = \"udp\"\nlisten = \"127.0.0.1:50102\"\nsource = \"127.0.0.1\"\ncommand = \"127.0.0.1:50103\"\n\n[[skin.cell]]\nid = 1\n",
    );
    let cfg = config::parse(&text, concat!(env!("CARGO_MANIFEST_DIR"), "/config/minimal.toml")).expect("two boxes");
    assert_eq!(cfg.skin().boxes.len(), 2);
    let mut rig = Rig::with(&cfg, SkinMode::Data);
    rig.tick(Some(frame_of(1, 0, Flags::RESTART, &[Record::Data(sample(1, RELEASED))])));
    rig.tick(Some(frame_of(1, 3, Flags::NONE, &[heartbeat()])));
    // Cell 1 now reports through box 2: released.
    rig.tick(Some(frame_of(2, 0, Flags::RESTART, &[Record::Data(sample(1, RELEASED))])));
    // Box 1's frame 2, sent before the move (cell 1 pressed), arrives late.
    rig.tick(Some(frame_of(1, 2, Flags::NONE, &[Record::Data(sample(1, PRESSED))])));
    assert_eq!(rig.fz_of_cell_1(), 0.0, "a late frame of the box the cell left set it back");
    assert_eq!(rig.r.counters().reordered, 1);
    // Box 1's newest frames still set it (the cell moving back).
    rig.tick(Some(frame_of(1, 4, Flags::NONE, &[Record::Data(sample(1, PRESSED))])));
    assert!(rig.fz_of_cell_1() > 1.0);
}

/// A data-mode box silent for longer than the sequence window (0.5 s, 375 frames at 750/s) comes
/// back through a resync: its lost frames are counted, the silence is the fault, and it is no
/// gap storm (which would hold the fault another storm window after the box is back).
#[test]
fn a_box_back_from_a_silence_is_no_gap_storm() {
    use skind::pipeline::supervisor::FaultReason;
    let mut rig = Rig::new(SkinMode::Data);
    let released = |cell| [Record::Data(sample(cell, RELEASED))];
    let all = || [1u16, 2, 3, 4].iter().flat_map(|&c| released(c)).chain([heartbeat()]).collect::<Vec<_>>();
    let mut seq = 0u32;
    let mut states = Vec::new();
    for _ in 0..500 {
        rig.tick(Some(frame(seq, if seq == 0 { Flags::RESTART } else { Flags::NONE }, &all())));
        seq += 1;
    }
    assert_eq!(rig.r.pipeline().status().state, SupervisorState::Active);
    for _ in 0..250 {
        rig.tick(None); // 0.5 s without a frame
        states.push(rig.r.pipeline().status().state);
        seq += 3; // the box goes on counting: 1.5 frames per tick
    }
    for _ in 0..1500 {
        rig.tick(Some(frame(seq, Flags::NONE, &all())));
        states.push(rig.r.pipeline().status().state);
        seq += 1;
    }
    assert!(states.contains(&SupervisorState::Faulted(FaultReason::SkinSilence)), "{:?}", states.first());
    assert!(
        !states.contains(&SupervisorState::Faulted(FaultReason::SequenceGapStorm)),
        "a box back from a silence faulted as a gap storm"
    );
    // Active again after the recovery's settle time (0.5 s), not after a storm window more.
    let back = states[250..].iter().position(|s| *s == SupervisorState::Active).expect("back to Active");
    assert!(back < 400, "Active again {} ms after the box came back", back * 2);
    let problem = rig.r.pipeline().status().problem;
    assert_ne!(problem, Some(FaultReason::SequenceGapStorm));
    let c = rig.r.counters();
    assert_eq!((c.out_of_window, c.sequence_gaps), (3, 750), "the lost frames are counted");
}
