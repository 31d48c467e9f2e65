//! The real-time runner over UDP on 127.0.0.1 and over raw Ethernet (AF_PACKET) on `lo`: frames
//! arrive, COMMAND frames sent to the box's command address are acknowledged.

use crate::skinsim_common;

use std::net::UdpSocket;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use skin_protocol::{AckStatus, Command, EventMask, Flags, FrameHeader, Mode, Record, encode_frame};
use skind::skin::{InterfaceBox, SkinMode};
use skind_tools::skinsim::runner::{RunOptions, run_realtime};
use skind_tools::skinsim::transport::{Peer, Transport};
use skind_tools::skinsim::zoh::ZohDecoder;
use skind_tools::skinsim::{Scenario, SimOptions, SkinSim};
use skinsim_common::*;

#[test]
fn udp_frames_arrive_and_commands_are_acknowledged() {
    let mut config = minimal();
    // The test's own ports: the PC side binds an ephemeral port, the box binds another.
    let pc = UdpSocket::bind("127.0.0.1:0").unwrap();
    pc.set_read_timeout(Some(Duration::from_millis(50))).unwrap();
    let box_sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    let box_addr = box_sock.local_addr().unwrap();
    drop(box_sock);
    config = config
        .with_edits(|f| {
            f.skin.boxes[0].listen = Some(pc.local_addr().unwrap().to_string());
            f.skin.boxes[0].command = Some(box_addr.to_string());
        })
        .expect("a valid edit");
    let mut transport = Transport::udp(&config.skin().boxes, None).unwrap();
    let mut sim = SkinSim::new(
        &config,
        Scenario::idle(),
        SimOptions { seed: 1, mode: Some(SkinMode::Data), ..Default::default() },
    )
    .unwrap();
    // The COMMAND is queued in the box socket's buffer before the run starts: the runner reads
    // it before its first step.
    let cmd = encode_frame(
        &FrameHeader { flags: Flags::COMMAND, box_id: 1, sequence: 5, timestamp_ns: 0, record_count: 0 },
        &[Record::Command(Command::SetMode { cell: 4, mode: Mode::Event, event_mask: EventMask::ALL })],
    )
    .unwrap();
    // COMMANDs come from another socket than the ingress: the ACK must go back to it.
    let commander = UdpSocket::bind("127.0.0.1:0").unwrap();
    commander.set_read_timeout(Some(Duration::from_millis(50))).unwrap();
    commander.send_to(&cmd, box_addr).unwrap();
    std::thread::sleep(Duration::from_millis(20));
    let stop = AtomicBool::new(false);
    let opts = RunOptions { duration: Some(Duration::from_millis(200)), ..Default::default() };
    let report = run_realtime(&mut sim, &mut transport, &opts, &stop);
    assert_eq!((report.commands, report.command_errors, report.send_errors), (1, 0, 0));
    let mut dec = ZohDecoder::new();
    let mut buf = [0u8; 2048];
    while let Ok((n, from)) = pc.recv_from(&mut buf) {
        assert_eq!(from, box_addr, "frames come from the box's command address");
        dec.feed(&buf[..n]);
    }
    let (n, from) = commander.recv_from(&mut buf).unwrap();
    assert_eq!(from, box_addr);
    let mut acks = ZohDecoder::new();
    acks.feed(&buf[..n]);
    assert_eq!(acks.acks.len(), 1);
    assert_eq!((acks.acks[0].sequence, acks.acks[0].cell, acks.acks[0].status), (5, 4, AckStatus::Ok));
    // The snapshot that announces cell 4's event mode answers the command too: the whole box's
    // (SPEC.md 4.4), to the same sender.
    let (n, from) = commander.recv_from(&mut buf).unwrap();
    assert_eq!(from, box_addr);
    let (_, records) = skin_protocol::decode(&buf[..n]).unwrap();
    let snapshot: Vec<u16> = records
        .filter_map(|r| match r {
            Record::Keyframe(k) => Some(k.sample.cell),
            _ => None,
        })
        .collect();
    assert_eq!(snapshot, [1, 2, 3, 4]);
    assert_eq!(dec.frames + 2, report.frames_sent, "everything else went to the ingress");
    assert!(dec.acks.is_empty());
    assert_eq!(sim.cell_settings(4).unwrap().mode, Mode::Event);
    // 0..=200 ms at 250 Hz: 51 samples per data-mode cell; cell 4 (event mode, idle) nothing.
    // The box's start-up snapshot was the one that answered the command (before its first step).
    assert_eq!(dec.data, 3 * 51);
    assert_eq!(dec.keyframes, 0);
}

#[test]
fn raw_ethernet_on_loopback() {
    let boxes = vec![InterfaceBox {
        id: 1,
        transport: skind::skin::Transport::Ethernet,
        listen: None,
        source: "02:00:00:00:00:07".into(),
        command: None,
        interface: Some("lo".into()),
        recv_buffer: 1 << 20,
    }];
    let mut tx = match Transport::ethernet("lo", &boxes, [0xFF; 6]) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::PermissionDenied => {
            // Not root: AF_PACKET needs CAP_NET_RAW. Reported by the test output, not faked.
            eprintln!("raw_ethernet_on_loopback: skipped, {e}");
            return;
        }
        Err(e) => panic!("{e}"),
    };
    // A second socket on lo plays the PC and sends box 1 a COMMAND frame.
    let pc = vec![InterfaceBox { id: 2, source: "02:00:00:00:00:08".into(), ..boxes[0].clone() }];
    let mut pc = Transport::ethernet("lo", &pc, [0x02, 0, 0, 0, 0, 0x07]).unwrap();
    let frame = encode_frame(
        &FrameHeader { flags: Flags::COMMAND, box_id: 1, sequence: 9, ..Default::default() },
        &[Record::Command(Command::SetLed { cell: 1, rgb: [0, 255, 0] })],
    )
    .unwrap();
    pc.send(2, &frame).unwrap();
    // And the box sends one upstream frame, which it must not read back as a command.
    let up = encode_frame(&FrameHeader { box_id: 1, sequence: 1, ..Default::default() }, &[]).unwrap();
    tx.send(1, &up).unwrap();
    let mut buf = [0u8; 2048];
    let mut got = None;
    for _ in 0..100 {
        if let Some((n, peer, _)) = tx.recv(&mut buf).unwrap() {
            assert_eq!(peer, Peer::Mac([0x02, 0, 0, 0, 0, 0x08]), "the PC's MAC, for the ACK");
            got = Some(n);
            break;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let n = got.expect("the COMMAND frame arrives on lo");
    let (h, recs) = skin_protocol::decode(&buf[..n]).unwrap();
    assert_eq!((h.box_id, h.sequence, recs.count()), (1, 9, 1), "padding to 60 bytes is ignored");
    // Its own upstream frame is not read back.
    std::thread::sleep(Duration::from_millis(5));
    assert_eq!(tx.recv(&mut buf).unwrap(), None);
}
