//! COMMAND frames change mode, thresholds, rate and LED of the addressed cells and are acknowledged.

use crate::skinsim_common;

use skin_protocol::{
    ALL_CELLS, ALL_CHANNELS, AckStatus, Command, EventMask, Flags, FrameHeader, Modality, Mode, Record, encode_frame,
};
use skind::skin::SkinMode;
use skind_tools::skinsim::{CommandError, Outbox, Scenario};
use skinsim_common::*;

fn command_frame(box_id: u16, sequence: u32, cmds: &[Command]) -> Vec<u8> {
    let recs: Vec<Record> = cmds.iter().map(|c| Record::Command(*c)).collect();
    encode_frame(&FrameHeader { flags: Flags::COMMAND, box_id, sequence, timestamp_ns: 0, record_count: 0 }, &recs)
        .unwrap()
}

#[test]
fn commands_change_the_addressed_cells_and_are_acknowledged() {
    let config = minimal();
    let mut sim = sim(&config, Scenario::idle(), SkinMode::Data, 1);
    let cmds = [
        Command::SetMode {
            cell: 2,
            mode: Mode::Event,
            event_mask: EventMask(EventMask::FORCE.0 | EventMask::PROXIMITY.0),
        },
        Command::SetThreshold { cell: 2, modality: Modality::Proximity, channel: 0, threshold: 500 },
        Command::SetThreshold { cell: 2, modality: Modality::Force, channel: ALL_CHANNELS, threshold: 9 },
        Command::SetRate { cell: 1, rate_hz: 100 },
        Command::SetLed { cell: ALL_CELLS, rgb: [255, 0, 10] },
        Command::SetRate { cell: 3, rate_hz: 0 },
        Command::SetMode { cell: 999, mode: Mode::Event, event_mask: EventMask::ALL },
        Command::SetThreshold { cell: 2, modality: Modality::Force, channel: 3, threshold: 1 },
        Command::RequestKeyframe { cell: ALL_CELLS },
    ];
    let mut out = Outbox::new();
    let n = sim.handle_command(0, &command_frame(1, 77, &cmds), &mut out).unwrap();
    assert_eq!(n, cmds.len());
    let mut acks = Vec::new();
    let mut keyframes = 0;
    for (_, f) in out.iter() {
        for r in skin_protocol::decode(f).unwrap().1 {
            match r {
                Record::Ack(a) => acks.push(a),
                Record::Keyframe(k) => {
                    keyframes += 1;
                    assert_eq!(k.cells_total, 4);
                }
                other => panic!("unexpected {other:?}"),
            }
        }
    }
    assert_eq!(keyframes, 4, "keyframe of all 4 cells on request");
    let statuses: Vec<_> = acks.iter().map(|a| (a.sequence, a.index, a.cell, a.status)).collect();
    assert_eq!(
        statuses,
        vec![
            (77, 0, 2, AckStatus::Ok),
            (77, 1, 2, AckStatus::Ok),
            (77, 2, 2, AckStatus::Ok),
            (77, 3, 1, AckStatus::Ok),
            (77, 4, ALL_CELLS, AckStatus::Ok),
            (77, 5, 3, AckStatus::BadValue),
            (77, 6, 999, AckStatus::UnknownCell),
            (77, 7, 2, AckStatus::BadValue),
            (77, 8, ALL_CELLS, AckStatus::Ok),
        ]
    );
    assert_eq!(acks[0].command, 0x10);
    let c2 = sim.cell_settings(2).unwrap();
    assert_eq!(c2.mode, Mode::Event);
    assert_eq!(c2.thresholds[..4], [9, 9, 9, 500]);
    assert_eq!(sim.cell_settings(1).unwrap().rate_hz, 100.0);
    assert_eq!(sim.cell_settings(3).unwrap().rate_hz, 250.0, "a rejected command changes nothing");
    assert!((1..=4).all(|id| sim.cell_settings(id).unwrap().led == [255, 0, 10]));

    // One second: cell 1 at 100 Hz, cells 3 and 4 at 250 Hz, cell 2 in event mode (its entry was
    // announced by the whole box's snapshot at the command, above; then silence: it is idle).
    // STATUS counts the rejected commands.
    let mut data = [0u32; 5];
    let mut kf2 = 0;
    let mut events = 0;
    let mut rejected = 0;
    for k in 0..250u64 {
        out.clear();
        sim.step_scripted(k * 4_000_000, &mut out);
        for (_, f) in out.iter() {
            for r in skin_protocol::decode(f).unwrap().1 {
                match r {
                    Record::Data(s) => data[usize::from(s.cell)] += 1,
                    Record::Keyframe(k) if k.sample.cell == 2 => kf2 += 1,
                    Record::Event(_) => events += 1,
                    Record::Status(s) => rejected = s.rejected_commands,
                    _ => {}
                }
            }
        }
    }
    assert_eq!(data, [0, 100, 0, 250, 250]);
    assert_eq!((kf2, events), (0, 0));
    assert_eq!(rejected, 3);

    // Back to data mode, everything at 50 Hz.
    out.clear();
    let back = [
        Command::SetMode { cell: 2, mode: Mode::Data, event_mask: EventMask::ALL },
        Command::SetRate { cell: ALL_CELLS, rate_hz: 50 },
    ];
    sim.handle_command(1_000_000_000, &command_frame(1, 78, &back), &mut out).unwrap();
    let mut data = [0u32; 5];
    for k in 250..500u64 {
        out.clear();
        sim.step_scripted(k * 4_000_000, &mut out);
        for (_, f) in out.iter() {
            for r in skin_protocol::decode(f).unwrap().1 {
                if let Record::Data(s) = r {
                    data[usize::from(s.cell)] += 1;
                }
            }
        }
    }
    assert_eq!(data[1..], [50, 50, 50, 50]);
}

/// SPEC 4.6 and 5: the event mask's bits 4..7 are reserved and ignored by a receiver; a box
/// applies the command (a PC of a later protocol version may set them).
#[test]
fn reserved_event_mask_bits_are_ignored() {
    let config = minimal();
    let mut sim = sim(&config, Scenario::idle(), SkinMode::Data, 1);
    let cmds = [Command::SetMode { cell: 2, mode: Mode::Event, event_mask: EventMask(0xF0 | EventMask::FORCE.0) }];
    let mut out = Outbox::new();
    sim.handle_command(0, &command_frame(1, 5, &cmds), &mut out).unwrap();
    let acks: Vec<AckStatus> = out
        .iter()
        .flat_map(|(_, f)| skin_protocol::decode(f).unwrap().1)
        .filter_map(|r| if let Record::Ack(a) = r { Some(a.status) } else { None })
        .collect();
    assert_eq!(acks, [AckStatus::Ok]);
    let c2 = sim.cell_settings(2).unwrap();
    assert_eq!((c2.mode, c2.event_mask), (Mode::Event, EventMask::FORCE));
}

#[test]
fn lowering_a_threshold_makes_an_idle_cell_talk() {
    let config = minimal();
    let mut sim = sim(&config, Scenario::idle(), SkinMode::Event, 3);
    let mut out = Outbox::new();
    let cmds = [Command::SetThreshold { cell: 1, modality: Modality::Proximity, channel: 0, threshold: 0 }];
    sim.handle_command(0, &command_frame(1, 1, &cmds), &mut out).unwrap();
    let mut events_by_cell = [0u32; 5];
    for k in 0..250u64 {
        out.clear();
        sim.step_scripted(k * 4_000_000, &mut out);
        for (_, f) in out.iter() {
            for r in skin_protocol::decode(f).unwrap().1 {
                if let Record::Event(e) = r {
                    assert_eq!(e.modality, Modality::Proximity);
                    events_by_cell[usize::from(e.cell)] += 1;
                }
            }
        }
    }
    assert!(events_by_cell[1] > 100, "noise now exceeds a zero threshold: {events_by_cell:?}");
    assert_eq!(events_by_cell[2..], [0, 0, 0]);
}

#[test]
fn bad_command_frames_are_rejected_without_acks() {
    let config = minimal();
    let mut sim = sim(&config, Scenario::idle(), SkinMode::Data, 1);
    let mut out = Outbox::new();
    assert!(matches!(sim.handle_command(0, b"garbage", &mut out), Err(CommandError::Malformed(_))));
    let no_flag = encode_frame(&FrameHeader { box_id: 1, ..Default::default() }, &[]).unwrap();
    assert_eq!(sim.handle_command(0, &no_flag, &mut out), Err(CommandError::NotCommand));
    let other_box = command_frame(9, 1, &[Command::SetLed { cell: 1, rgb: [1, 2, 3] }]);
    assert_eq!(sim.handle_command(0, &other_box, &mut out), Err(CommandError::UnknownBox(9)));
    assert!(out.is_empty());
    let mut trunc = command_frame(1, 1, &[Command::SetLed { cell: 1, rgb: [1, 2, 3] }]);
    trunc.truncate(trunc.len() - 2);
    assert!(matches!(sim.handle_command(0, &trunc, &mut out), Err(CommandError::Malformed(_))));
}

#[test]
fn two_boxes_keep_their_own_sequences_and_commands() {
    let config = minimal()
        .with_edits(|f| {
            let mut second = f.skin.boxes[0].clone();
            second.id = 2;
            second.listen = Some("127.0.0.1:0".into()); // an address of its own
            f.skin.boxes.push(second);
        })
        .expect("a valid edit");
    let mut rows = config.cell_rows().to_vec();
    for c in rows.iter_mut().filter(|c| c.id >= 3) {
        c.box_id = Some(2);
    }
    let config = config.with_cells(rows).expect("a valid cell table");
    let mut sim = sim(&config, Scenario::idle(), SkinMode::Data, 1);
    let mut out = Outbox::new();
    let mut seqs: [Vec<u32>; 3] = Default::default();
    let mut cells_of: [std::collections::BTreeSet<u16>; 3] = Default::default();
    for k in 0..10u64 {
        out.clear();
        sim.step_scripted(k * 4_000_000, &mut out);
        for (b, f) in out.iter() {
            let (h, recs) = skin_protocol::decode(f).unwrap();
            assert_eq!(h.box_id, b);
            assert_eq!(h.flags.contains(Flags::RESTART), k == 0, "RESTART on each box's first frame only");
            seqs[usize::from(b)].push(h.sequence);
            for r in recs {
                if let Record::Data(s) = r {
                    cells_of[usize::from(b)].insert(s.cell);
                }
            }
        }
    }
    assert_eq!(seqs[1], (0..10).collect::<Vec<u32>>());
    assert_eq!(seqs[2], (0..10).collect::<Vec<u32>>());
    assert_eq!(cells_of[1].iter().copied().collect::<Vec<_>>(), vec![1, 2]);
    assert_eq!(cells_of[2].iter().copied().collect::<Vec<_>>(), vec![3, 4]);

    out.clear();
    sim.handle_command(0, &command_frame(2, 1, &[Command::SetLed { cell: ALL_CELLS, rgb: [0, 0, 255] }]), &mut out)
        .unwrap();
    assert_eq!((1..=4).map(|id| sim.cell_settings(id).unwrap().led[2]).collect::<Vec<_>>(), vec![0, 0, 255, 255]);
    let unknown_for_box_2 = command_frame(2, 2, &[Command::SetLed { cell: 1, rgb: [1, 1, 1] }]);
    out.clear();
    sim.handle_command(0, &unknown_for_box_2, &mut out).unwrap();
    let ack = out.iter().flat_map(|(_, f)| skin_protocol::decode(f).unwrap().1.collect::<Vec<_>>()).next();
    assert!(matches!(ack, Some(Record::Ack(a)) if a.status == AckStatus::UnknownCell), "cell 1 is on box 1");

    // Box id 0xFFFF: every box applies it and answers.
    out.clear();
    let every =
        command_frame(skind_tools::skinsim::EVERY_BOX, 3, &[Command::SetRate { cell: ALL_CELLS, rate_hz: 100 }]);
    sim.handle_command(0, &every, &mut out).unwrap();
    let ackers: Vec<u16> = out.iter().map(|(b, _)| b).collect();
    assert_eq!(ackers, vec![1, 2]);
    assert!((1..=4).all(|id| sim.cell_settings(id).unwrap().rate_hz == 100.0));
    // Received on box 1's own socket, it is box 1's only.
    out.clear();
    let every = command_frame(skind_tools::skinsim::EVERY_BOX, 4, &[Command::SetRate { cell: ALL_CELLS, rate_hz: 50 }]);
    sim.handle_command_on(0, &every, Some(1), &mut out).unwrap();
    assert_eq!(
        (1..=4).map(|id| sim.cell_settings(id).unwrap().rate_hz).collect::<Vec<_>>(),
        vec![50.0, 50.0, 100.0, 100.0]
    );
}

/// SPEC.md 4.4: a snapshot holds every cell online, whatever asked for it: a REQUEST_KEYFRAME
/// for one cell, or a SET_MODE that moves one cell into event mode, is answered with all of them
/// (a receiver takes a cell a complete snapshot leaves out for offline).
#[test]
fn a_request_for_one_cell_is_answered_with_the_whole_snapshot() {
    let config = minimal();
    for cmd in [
        Command::RequestKeyframe { cell: 2 },
        Command::SetMode { cell: 3, mode: Mode::Event, event_mask: EventMask::FORCE },
    ] {
        let mut sim = sim(&config, Scenario::idle(), SkinMode::Data, 1);
        let mut out = Outbox::new();
        sim.handle_command(0, &command_frame(1, 5, &[cmd]), &mut out).unwrap();
        let mut cells = Vec::new();
        for (_, f) in out.iter() {
            for r in skin_protocol::decode(f).unwrap().1 {
                if let Record::Keyframe(k) = r {
                    assert_eq!(k.cells_total, 4, "{cmd:?}");
                    cells.push(k.sample.cell);
                }
            }
        }
        cells.sort();
        assert_eq!(cells, [1, 2, 3, 4], "{cmd:?}");
    }
}
