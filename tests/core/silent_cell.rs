//! Data mode sends every cell at the box's rate. A cell that drops off the cell network while it
//! is pressed (a connector torn by the push) used to keep its last force for good: the arm went
//! on yielding to a contact that no longer existed (a review's probe: the base turned 3.3 rad in
//! 5 s). Now a cell not heard for `skin_silence_ms` while its box sends is zeroed and counted, and
//! one that pressed faults the supervisor, which ramps the command to zero.

use skin_protocol::{CellSample, Record};
use skind::config;
use skind::pipeline::supervisor::{FaultReason, SupervisorState};
use skind::pipeline::{Pipeline, RobotInput, SkinInput, TickInput, TickOutput};
use skind::skin::SkinMode;

const PERIOD_NS: u64 = 2_000_000;
const Q0: [f64; 6] = [0.0, -1.2, 1.4, -1.8, -1.57, 0.0];

fn sample(cell: u16, f: u16) -> Record {
    Record::Data(CellSample { cell, force: [f; 3], proximity: 0, accel: [0, 0, 256], temperature: [60, 60] })
}

/// The pipeline with a box that sends one frame per tick and an arm that follows the command.
struct Rig {
    p: Pipeline,
    now: u64,
    q: [f64; 6],
    qd: [f64; 6],
    states: Vec<SupervisorState>,
}

impl Rig {
    fn new() -> Self {
        let cfg = config::load("config/minimal.toml").unwrap();
        assert_eq!(cfg.runtime().skin_silence_ms, 100);
        Self {
            p: Pipeline::new(&cfg.pipeline(), SkinMode::Data, false),
            now: 1_000_000_000,
            q: Q0,
            qd: [0.0; 6],
            states: vec![],
        }
    }

    /// One tick with a frame of `(cell, force)` samples.
    fn tick(&mut self, cells: &[(u16, u16)]) -> TickOutput {
        self.p.on_skin(&SkinInput::Frame { box_id: 1, arrival_ns: self.now, gaps: 0, order: self.now });
        for &(cell, f) in cells {
            self.p.on_skin(&SkinInput::Record(sample(cell, f)));
        }
        self.now += PERIOD_NS;
        let robot =
            RobotInput { stamp_ns: self.now, q: self.q, qd: self.qd, safety_normal: true, program_playing: true };
        let out = self.p.tick(&TickInput { now_ns: self.now, robot: Some(robot), rtde_connected: true, overruns: 0 });
        for l in 0..6 {
            self.qd[l] = out.qd_cmd[l];
            self.q[l] += out.qd_cmd[l] * PERIOD_NS as f64 * 1e-9;
        }
        self.states.push(self.p.status().state);
        out
    }
}

#[test]
fn a_pressed_cell_that_falls_silent_is_zeroed_and_the_arm_stops() {
    let mut r = Rig::new();
    for _ in 0..50 {
        r.tick(&[(1, 4), (2, 4), (3, 4), (4, 4)]);
    }
    assert_eq!(r.p.status().state, SupervisorState::Active);
    for _ in 0..100 {
        r.tick(&[(1, 150), (2, 4), (3, 4), (4, 4)]);
    }
    assert_eq!(r.p.status().torque.active_cells, 1, "cell 1 pressed");
    // Cell 1 drops off the network; the box goes on sending cells 2-4.
    let q_at_loss = r.q;
    r.states.clear();
    let mut zeroed_after = None;
    for k in 0..2500 {
        r.tick(&[(2, 4), (3, 4), (4, 4)]);
        if zeroed_after.is_none() && r.p.skin().fz_all()[0] == 0.0 {
            zeroed_after = Some(k + 1);
        }
    }
    // Zeroed after the silence limit (50 ticks) and at most one scan (4 ticks) more.
    let zeroed_after = zeroed_after.expect("cell 1 was never zeroed");
    assert!((50..=55).contains(&zeroed_after), "zeroed after {zeroed_after} ticks");
    assert!(r.states.contains(&SupervisorState::Faulted(FaultReason::PressedCellSilent)), "{:?}", r.states.last());
    let st = r.p.status();
    assert_eq!((st.silent_cells, st.silent_pressed), (1, Some(1)));
    assert_eq!(st.faults.count(FaultReason::PressedCellSilent), 1);
    // The fault ramped the command to zero and the daemon recovered (auto) with the cell zeroed:
    // the arm is still, not turning away from a contact that is gone.
    assert_eq!((st.state, st.torque.active_cells), (SupervisorState::Active, 0));
    let out = r.tick(&[(2, 4), (3, 4), (4, 4)]);
    assert!(out.qd_cmd.iter().all(|v| v.abs() < 1e-3), "{:?}", out.qd_cmd);
    assert!(out.tau_skin.iter().all(|v| *v == 0.0), "{:?}", out.tau_skin);
    let moved = r.q.iter().zip(&q_at_loss).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    // 100 ms at the push's 0.66 rad/s until the silence is seen, then the fault ramp: 0.16 rad
    // (before: 3.3 rad in these 5 s, and still turning).
    assert!(moved < 0.25, "moved {moved} rad after the cell fell silent");
    // The cell comes back: it is heard again and pressing again.
    for _ in 0..20 {
        r.tick(&[(1, 150), (2, 4), (3, 4), (4, 4)]);
    }
    let st = r.p.status();
    assert_eq!((st.silent_cells, st.torque.active_cells), (0, 1));
}

#[test]
fn a_silent_cell_that_did_not_press_is_counted_not_faulted() {
    let mut r = Rig::new();
    for _ in 0..200 {
        r.tick(&[(1, 4), (2, 4), (3, 4), (4, 4)]);
    }
    for _ in 0..200 {
        r.tick(&[(1, 4), (2, 4), (3, 4)]);
    }
    let st = r.p.status();
    assert_eq!((st.silent_cells, st.silent_pressed, st.state), (1, None, SupervisorState::Active));
    assert_eq!(st.faults.total(), 0);
    assert!(r.states.iter().all(|s| *s != SupervisorState::Faulted(FaultReason::PressedCellSilent)));
}

/// Event mode sends nothing for a cell held still: silence there says nothing.
#[test]
fn event_mode_takes_no_cell_for_silent() {
    let cfg = config::load("config/minimal.toml").unwrap();
    let mut p = Pipeline::new(&cfg.pipeline(), SkinMode::Event, false);
    let mut now = 1_000_000_000u64;
    for _ in 0..500 {
        p.on_skin(&SkinInput::Frame { box_id: 1, arrival_ns: now, gaps: 0, order: now });
        p.on_skin(&SkinInput::Record(Record::Status(Default::default())));
        now += PERIOD_NS;
        let robot = RobotInput { stamp_ns: now, q: Q0, qd: [0.0; 6], safety_normal: true, program_playing: true };
        p.tick(&TickInput { now_ns: now, robot: Some(robot), rtde_connected: true, overruns: 0 });
    }
    assert_eq!(p.status().silent_cells, 0);
}

/// Event mode: a snapshot holds the cells online (SPEC.md 4.4). Once a snapshot is complete, a
/// pressed cell it left out has dropped off the network: zeroed, and the supervisor faults. A
/// snapshot cut short (a lost frame) changes nothing.
#[test]
fn event_mode_zeroes_a_pressed_cell_a_complete_snapshot_leaves_out() {
    let cfg = config::load("config/minimal.toml").unwrap();
    let ids: Vec<u16> = cfg.skin().cells.iter().map(|c| c.id).collect();
    assert_eq!(ids, [1, 2, 3, 4]);
    let mut p = Pipeline::new(&cfg.pipeline(), SkinMode::Event, false);
    let mut now = 1_000_000_000u64;
    let mut states = Vec::new();
    let mut tick = |p: &mut Pipeline, records: &[Record]| {
        p.on_skin(&SkinInput::Frame { box_id: 1, arrival_ns: now, gaps: 0, order: now });
        p.on_skin(&SkinInput::Record(Record::Status(Default::default())));
        for r in records {
            p.on_skin(&SkinInput::Record(*r));
        }
        now += PERIOD_NS;
        let robot = RobotInput { stamp_ns: now, q: Q0, qd: [0.0; 6], safety_normal: true, program_playing: true };
        p.tick(&TickInput { now_ns: now, robot: Some(robot), rtde_connected: true, overruns: 0 });
        states.push(p.status().state);
    };
    for _ in 0..100 {
        tick(&mut p, &[]);
    }
    let press = press_events(1, 150);
    tick(&mut p, &press);
    assert_eq!(p.status().torque.active_cells, 1);
    // A snapshot of 4 cells of which only 3 arrived: cut short, nothing is concluded.
    tick(&mut p, &keyframes(7, &[2, 3, 4], 4));
    assert_eq!((p.status().torque.active_cells, p.status().silent_cells), (1, 0));
    // Cell 1 dropped off: the box's snapshot holds the 3 cells online.
    tick(&mut p, &keyframes(8, &[2, 3, 4], 3));
    let st = p.status();
    assert_eq!((st.torque.active_cells, st.silent_cells, st.silent_pressed), (0, 1, Some(1)));
    assert_eq!(p.skin().fz_all()[0], 0.0);
    assert_eq!(st.state, SupervisorState::Faulted(FaultReason::PressedCellSilent));
    assert!(st.reason_text().unwrap().contains("a pressed cell fell silent (cell 1)"), "{:?}", st.reason_text());
    // It comes back (an event): heard again.
    tick(&mut p, &press);
    assert_eq!((p.status().silent_cells, p.status().torque.active_cells), (0, 1));
}

// Found by a second review: healthy cells that were taken for silent.

fn robot_at(now: u64) -> RobotInput {
    RobotInput { stamp_ns: now, q: Q0, qd: [0.0; 6], safety_normal: true, program_playing: true }
}

/// One frame of `box_id` arriving at `now`: a heartbeat, then `records`.
fn frame_of(p: &mut Pipeline, box_id: u16, now: u64, records: &[Record]) {
    p.on_skin(&SkinInput::Frame { box_id, arrival_ns: now, gaps: 0, order: now });
    p.on_skin(&SkinInput::Record(Record::Status(Default::default())));
    for r in records {
        p.on_skin(&SkinInput::Record(*r));
    }
}

/// One tick at `now`, the arm still at Q0.
fn tick_still(p: &mut Pipeline, now: u64) {
    p.tick(&TickInput { now_ns: now, robot: Some(robot_at(now)), rtde_connected: true, overruns: 0 });
}

fn press_events(cell: u16, value: u16) -> Vec<Record> {
    use skin_protocol::{Event, Modality};
    (0..3)
        .map(|channel| Record::Event(Event { cell, modality: Modality::Force, channel, value, time_offset_us: 0 }))
        .collect()
}

fn keyframes(id: u16, cells: &[u16], total: u16) -> Vec<Record> {
    use skin_protocol::{EventMask, KeyframeEntry, Mode};
    cells
        .iter()
        .map(|&cell| {
            Record::Keyframe(KeyframeEntry {
                snapshot: id,
                cells_total: total,
                mode: Mode::Event,
                event_mask: EventMask::ALL,
                sample: CellSample { cell, force: [4; 3], ..Default::default() },
            })
        })
        .collect()
}

/// Two boxes, and cells that name no `box` (as `skinctl layout` writes them): cells 3 and 4
/// report through box 2 but default to box 1. A cell's box is learnt from its records, so box 1's
/// complete snapshot does not take box 2's pressed cell for offline.
#[test]
fn a_snapshot_of_one_box_leaves_the_cells_of_another_alone() {
    let cfg = config::load("config/minimal.toml").unwrap();
    let cfg = cfg
        .with_edits(|f| {
            let mut second = f.skin.boxes[0].clone();
            second.id = 2;
            second.listen = Some("127.0.0.1:0".into()); // an address of its own
            f.skin.boxes.push(second);
        })
        .expect("a valid edit");
    assert!(cfg.skin().cells.iter().all(|c| c.box_id == 1));
    let mut p = Pipeline::new(&cfg.pipeline(), SkinMode::Event, false);
    let mut now = 1_000_000_000u64;
    let mut tick = |p: &mut Pipeline, box1: &[Record], box2: &[Record]| {
        frame_of(p, 1, now, box1);
        frame_of(p, 2, now, box2);
        now += PERIOD_NS;
        tick_still(p, now);
    };
    for _ in 0..100 {
        tick(&mut p, &[], &[]);
    }
    tick(&mut p, &[], &keyframes(1, &[3, 4], 2));
    tick(&mut p, &[], &press_events(4, 150));
    assert_eq!(p.status().torque.active_cells, 1);
    // Box 1's snapshots (the second one's generation is not box 2's).
    tick(&mut p, &keyframes(1, &[1, 2], 2), &[]);
    tick(&mut p, &keyframes(2, &[1, 2], 2), &[]);
    let st = p.status();
    assert_eq!((st.silent_cells, st.torque.active_cells), (0, 1), "{st:?}");
    assert_eq!(st.faults.count(FaultReason::PressedCellSilent), 0);
}

/// A snapshot in three frames, the first delivered again after the second (a late duplicate,
/// which frame acceptance applies): cells are counted once, so the snapshot completes only with
/// its last cell, and no healthy cell is taken for offline.
#[test]
fn a_late_duplicate_frame_does_not_complete_a_snapshot_early() {
    use skin_protocol::{Flags, FrameHeader};
    use skind::replay::{Replayer, Timed};
    let frame = |sequence: u32, records: &[Record]| {
        let h = FrameHeader { flags: Flags::NONE, box_id: 1, sequence, timestamp_ns: 0, record_count: 0 };
        let mut buf = [0u8; 1500];
        let n = skin_protocol::emit_frame(&h, records, &mut buf).unwrap();
        buf[..n].to_vec()
    };
    let cfg = config::load("config/minimal.toml").unwrap();
    let mut r = Replayer::new(&cfg.pipeline(), SkinMode::Event);
    let (mut now, mut seq) = (1_000_000_000u64, 1u32);
    let heartbeat = [Record::Status(Default::default())];
    let step = |r: &mut Replayer, frames: &[Vec<u8>], now: &mut u64| {
        for f in frames {
            r.push(Timed::Skin { arrival_ns: *now, bytes: f.clone() });
        }
        *now += PERIOD_NS;
        r.push(Timed::Robot(robot_at(*now)));
        r.tick(*now);
    };
    for _ in 0..100 {
        step(&mut r, &[frame(seq, &heartbeat)], &mut now);
        seq += 1;
    }
    step(&mut r, &[frame(seq, &press_events(4, 150))], &mut now);
    seq += 1;
    assert_eq!(r.pipeline().status().torque.active_cells, 1);
    let mut pressed = keyframes(9, &[4], 4);
    if let Record::Keyframe(k) = &mut pressed[0] {
        k.sample.force = [150; 3];
    }
    let (f1, f2, f3) =
        (frame(seq, &keyframes(9, &[1, 2], 4)), frame(seq + 1, &keyframes(9, &[3], 4)), frame(seq + 2, &pressed));
    step(&mut r, &[f1.clone(), f2, f1, f3], &mut now);
    for _ in 0..3 {
        step(&mut r, &[], &mut now);
    }
    let st = r.pipeline().status();
    assert_eq!((st.silent_cells, st.torque.active_cells), (0, 1), "{st:?}");
    assert_eq!(st.faults.count(FaultReason::PressedCellSilent), 0);
}

/// Event -> data with a hand on the skin, and a box that takes the SET_MODE late (after one
/// retransmission, 120 ms of heartbeats only): its cells are watched from its first DATA record,
/// not from the switch.
#[test]
fn a_box_that_takes_a_switch_into_data_mode_late_is_not_its_cells_silence() {
    let cfg = config::load("config/minimal.toml").unwrap();
    let mut p = Pipeline::new(&cfg.pipeline(), SkinMode::Event, false);
    let mut now = 1_000_000_000u64;
    let mut tick = |p: &mut Pipeline, records: &[Record]| {
        frame_of(p, 1, now, records);
        now += PERIOD_NS;
        tick_still(p, now);
    };
    for _ in 0..100 {
        tick(&mut p, &[]);
    }
    tick(&mut p, &press_events(1, 150));
    assert_eq!(p.status().torque.active_cells, 1);
    p.set_mode(SkinMode::Data);
    for _ in 0..60 {
        tick(&mut p, &[]);
    }
    let data: Vec<Record> = (1..=4).map(|c| sample(c, if c == 1 { 150 } else { 4 })).collect();
    for _ in 0..20 {
        tick(&mut p, &data);
    }
    let st = p.status();
    assert_eq!((st.silent_cells, st.torque.active_cells), (0, 1), "{st:?}");
    assert_eq!(st.faults.count(FaultReason::PressedCellSilent), 0);
}

/// The control loop drains each box's queue in turn, and a drain may end inside a frame: the
/// rest of box 1's frame comes after box 2's frame marker. Its records are still box 1's (the
/// frame context is kept per queue), so box 1's snapshot completes and the pressed cell it left
/// out is zeroed; box 2's cells are left alone.
#[test]
fn records_of_a_frame_split_by_the_drain_stay_with_their_box() {
    let cfg = config::load("config/minimal.toml").unwrap();
    let cfg = cfg
        .with_edits(|f| {
            let mut second = f.skin.boxes[0].clone();
            second.id = 2;
            second.listen = Some("127.0.0.1:0".into()); // an address of its own
            f.skin.boxes.push(second);
        })
        .expect("a valid edit");
    let mut p = Pipeline::new(&cfg.pipeline(), SkinMode::Event, false);
    let mut now = 1_000_000_000u64;
    let frame = |p: &mut Pipeline, queue: usize, box_id: u16, now: u64, records: &[Record]| {
        p.on_skin_from(queue, &SkinInput::Frame { box_id, arrival_ns: now, gaps: 0, order: now });
        for r in records {
            p.on_skin_from(queue, &SkinInput::Record(*r));
        }
    };
    let tick = |p: &mut Pipeline, now: &mut u64| {
        *now += PERIOD_NS;
        p.tick(&TickInput { now_ns: *now, robot: Some(robot_at(*now)), rtde_connected: true, overruns: 0 });
    };
    let heartbeat = [Record::Status(Default::default())];
    for _ in 0..100 {
        frame(&mut p, 0, 1, now, &heartbeat);
        frame(&mut p, 1, 2, now, &heartbeat);
        tick(&mut p, &mut now);
    }
    // Cell 4 reports through box 2; cell 1 (box 1) is pressed.
    frame(&mut p, 1, 2, now, &keyframes(1, &[4], 1));
    frame(&mut p, 0, 1, now, &press_events(1, 150));
    tick(&mut p, &mut now);
    assert_eq!(p.status().torque.active_cells, 1);
    // Cell 1 dropped off: box 1's snapshot holds cells 2 and 3, and the drain splits it.
    let snapshot = keyframes(5, &[2, 3], 2);
    frame(&mut p, 0, 1, now, &snapshot[..1]);
    frame(&mut p, 1, 2, now, &heartbeat);
    tick(&mut p, &mut now);
    for r in &snapshot[1..] {
        p.on_skin_from(0, &SkinInput::Record(*r));
    }
    frame(&mut p, 1, 2, now, &heartbeat);
    tick(&mut p, &mut now);
    let st = p.status();
    assert_eq!((st.silent_cells, st.silent_pressed, st.torque.active_cells), (1, Some(1), 0), "{st:?}");
}

/// The push tears the chain off the box: every cell drops off and the box's heartbeats say so
/// (no cell online of the 4 it knows). No snapshot names a cell and no DATA comes, so only the
/// STATUS tells; every cell falls silent and the pressed one faults, in event and in data mode.
#[test]
fn a_box_with_no_cell_online_zeroes_its_pressed_cell_in_both_modes() {
    use skin_protocol::{Health, Status};
    for switch_to_data in [false, true] {
        let cfg = config::load("config/minimal.toml").unwrap();
        let mut p = Pipeline::new(&cfg.pipeline(), SkinMode::Event, false);
        let mut now = 1_000_000_000u64;
        let mut tick = |p: &mut Pipeline, records: &[Record]| {
            p.on_skin(&SkinInput::Frame { box_id: 1, arrival_ns: now, gaps: 0, order: now });
            for r in records {
                p.on_skin(&SkinInput::Record(*r));
            }
            now += PERIOD_NS;
            p.tick(&TickInput { now_ns: now, robot: Some(robot_at(now)), rtde_connected: true, overruns: 0 });
        };
        let alive = Record::Status(Status { cells_online: 4, cells_known: 4, ..Default::default() });
        for _ in 0..100 {
            tick(&mut p, &[alive]);
        }
        let mut press = press_events(1, 150);
        press.push(alive);
        tick(&mut p, &press);
        assert_eq!(p.status().torque.active_cells, 1);
        if switch_to_data {
            p.set_mode(SkinMode::Data);
        }
        let none = Record::Status(Status {
            health: Health::CELLS_MISSING,
            cells_online: 0,
            cells_known: 4,
            ..Default::default()
        });
        for _ in 0..100 {
            tick(&mut p, &[none]);
        }
        let st = p.status();
        assert_eq!(
            (st.torque.active_cells, st.silent_cells, st.silent_pressed),
            (0, 4, Some(1)),
            "data {switch_to_data}"
        );
        assert!(st.faults.count(FaultReason::PressedCellSilent) >= 1, "data {switch_to_data}: {:?}", st.faults);
    }
}

/// A drain that ends inside box 1's frame, before its STATUS: the heartbeat is still box 1's.
#[test]
fn a_heartbeat_split_off_its_frame_by_the_drain_is_its_boxs() {
    let cfg = config::load("config/minimal.toml").unwrap();
    let cfg = cfg
        .with_edits(|f| {
            let mut second = f.skin.boxes[0].clone();
            second.id = 2;
            second.listen = Some("127.0.0.1:0".into()); // an address of its own
            f.skin.boxes.push(second);
        })
        .expect("a valid edit");
    let mut p = Pipeline::new(&cfg.pipeline(), SkinMode::Event, false);
    let t = 1_000_000_000u64;
    p.on_skin_from(0, &SkinInput::Frame { box_id: 1, arrival_ns: t, gaps: 0, order: t });
    p.on_skin_from(1, &SkinInput::Frame { box_id: 2, arrival_ns: t + 5, gaps: 0, order: t + 5 });
    p.on_skin_from(1, &SkinInput::Record(Record::Status(Default::default())));
    p.on_skin_from(0, &SkinInput::Record(Record::Status(Default::default())));
    p.tick(&TickInput { now_ns: t + 10, robot: Some(robot_at(t + 10)), rtde_connected: true, overruns: 0 });
    let stalest = p.status().stalest_box.expect("two boxes");
    assert_eq!((stalest.box_id, stalest.last_ns), (1, Some(t)), "box 1's heartbeat counted for box 1");
}
