//! pcap replay: a capture written from skin-sim frames (as `tcpdump -i lo` writes one) is read
//! back, replayed on the virtual clock, and played paced into a running daemon's real UDP
//! socket; the daemon's box counters must show every frame and record, nothing malformed.

use std::net::{SocketAddr, UdpSocket};
use std::time::Duration;

use skin_protocol::{Flags, FrameHeader, Record, Status};
use skind::config::{Config, load};
use skind::daemon::{Daemon, Options};
use skind::replay::{Replayer, Timed, pcap, replay};
use skind::skin::SkinMode;
use skind_tools::sim::skinsim::{Outbox, Scenario, SimOptions, SkinSim};

fn config() -> Config {
    load(concat!(env!("CARGO_MANIFEST_DIR"), "/../config/tomm-right-arm.toml")).expect("example config")
}

/// Frames of `seconds` of paper-push from `from_s` on the 1 ms grid: (capture time, bytes) and
/// the records they carry.
fn frames(config: &Config, from_s: f64, seconds: f64) -> (Vec<(Duration, Vec<u8>)>, u64) {
    let scenario =
        Scenario::load(concat!(env!("CARGO_MANIFEST_DIR"), "/../config/scenarios/paper-push.toml")).expect("scenario");
    let mut sim = SkinSim::new(config, scenario, SimOptions::default()).expect("sim");
    let mut out = Outbox::new();
    let epoch = Duration::from_secs(1_765_000_000); // absolute timestamps, as tcpdump writes
    let mut v = Vec::new();
    let mut records = 0;
    for k in 0..((from_s + seconds) * 1000.0) as u64 {
        out.clear();
        sim.step_scripted(k * 1_000_000, &mut out);
        if (k as f64) < from_s * 1000.0 {
            continue;
        }
        for (_, f) in out.iter() {
            records += skin_protocol::decode(f).unwrap().1.count() as u64;
            v.push((epoch + Duration::from_micros(k * 1000 + 50), f.to_vec()));
        }
    }
    (v, records)
}

fn write_pcap(frames: &[(Duration, Vec<u8>)], dst_port: u16) -> Vec<u8> {
    let src: SocketAddr = "127.0.0.1:50101".parse().unwrap();
    let dst: SocketAddr = format!("127.0.0.1:{dst_port}").parse().unwrap();
    let mut buf = Vec::new();
    let n = pcap::write(&mut buf, src, dst, frames.iter().map(|(t, b)| (*t, b.as_slice()))).unwrap();
    assert_eq!(n, frames.len());
    buf
}

#[test]
fn a_written_capture_reads_back_and_replays_on_the_virtual_clock() {
    let _turn = crate::support::shared_machine();
    let c = config();
    let (fr, records) = frames(&c, 4.0, 1.0);
    assert!(fr.len() > 200, "{} frames", fr.len());
    let mut bytes = write_pcap(&fr, 50100);
    // Another port's datagram and a broken capture tail are told apart from skin frames.
    let other = write_pcap(&fr[..1], 9999);
    bytes.extend_from_slice(&other[24..]); // its packet record, without the file header
    let cap = pcap::read(bytes.as_slice(), Some(50100)).unwrap();
    assert_eq!(cap.frames.len(), fr.len());
    assert_eq!(cap.skipped, 1);
    for (a, (t, b)) in cap.frames.iter().zip(&fr) {
        assert_eq!((&a.ts, &a.payload, a.ports), (t, b, Some((50101, 50100))));
    }
    assert!(pcap::read(&bytes[..10], None).is_err(), "a truncated header is an error, not a panic");
    assert_eq!(cap.cut_short, None);
    // A capture that breaks off inside its last packet (tcpdump killed) keeps every whole one.
    let cut = pcap::read(&bytes[..bytes.len() - 7], Some(50100)).expect("a cut capture reads up to the cut");
    assert_eq!(cut.frames, cap.frames, "the whole packets before the cut are kept");
    assert!(cut.cut_short.as_deref().is_some_and(|w| w.starts_with(&format!("after {} packets", fr.len()))), "{cut:?}");

    // On the virtual clock: paced on the capture's timestamps relative to the first.
    let rec = pcap::to_recording(&cap, 1_000_000_000);
    let (cmds, counters) = replay(&c.pipeline(), SkinMode::Data, &rec, 1_000_000_000, 510);
    assert_eq!(counters.frames, fr.len() as u64);
    assert_eq!(counters.records, records);
    assert_eq!((counters.malformed_frames, counters.sequence_gaps), (0, 0));
    // No robot state in a skin capture: the pipeline never commands.
    assert_eq!(cmds.moving_ticks(), 0);
}

#[test]
fn a_capture_played_into_the_daemon_socket_arrives_whole() {
    let _turn = crate::support::whole_machine();
    let mut c = config();
    let probe = UdpSocket::bind("127.0.0.1:0").unwrap();
    let listen = probe.local_addr().unwrap();
    drop(probe);
    c = c
        .with_edits(|f| {
            f.skin.boxes[0].listen = Some(listen.to_string());
            f.skin.boxes[0].command = Some("127.0.0.1:9".into()); // discard: nothing answers SET_MODE
            f.rtde.port = 9; // no robot: the box counters do not depend on it
            f.rtde.script_port = 9;
            f.rtde.dashboard_port = 9;
        })
        .expect("a valid edit");
    let (fr, records) = frames(&c, 4.0, 1.0);
    let cap = pcap::read(write_pcap(&fr, listen.port()).as_slice(), None).unwrap();
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    rt.block_on(async {
        let daemon = Daemon::start(&c, &Options::default()).await.expect("daemon");
        let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
        let cap2 = cap.clone();
        let report = tokio::task::spawn_blocking(move || pcap::play(&cap2, &sock, listen, 4.0)).await.unwrap();
        assert_eq!((report.sent, report.send_errors), (fr.len() as u64, 0));
        // Paced: 1 s of capture at speed 4 takes at least 0.24 s (never an upper bound).
        assert!(report.elapsed_s >= 0.24, "{report:?}");
        let mut b = daemon.shared.boxes[0].counters.snapshot(1);
        for _ in 0..200 {
            if b.frames >= fr.len() as u64 {
                break;
            }
            tokio::time::sleep(Duration::from_millis(10)).await;
            b = daemon.shared.boxes[0].counters.snapshot(1);
        }
        assert_eq!(b.frames, fr.len() as u64, "{b:?}");
        assert_eq!(b.records, records);
        assert_eq!((b.malformed_frames, b.foreign_sources, b.queue_drops, b.unknown_cells), (0, 0, 0, 0), "{b:?}");
        // The capture starts mid-stream: its first frame's number is not a gap, and none follow.
        assert_eq!(b.sequence_gaps, 0, "{b:?}");
        let _ = daemon.stop(Duration::from_millis(200)).await;
    });
}

/// A heartbeat frame (one STATUS record) of box 1 with `sequence` and `flags`.
fn heartbeat(sequence: u32, flags: Flags) -> Vec<u8> {
    let header = FrameHeader { flags, box_id: 1, sequence, timestamp_ns: 0, record_count: 0 };
    let mut buf = [0u8; 256];
    let n = skin_protocol::emit_frame(&header, &[Record::Status(Status::default())], &mut buf).unwrap();
    buf[..n].to_vec()
}

/// The ingress resets the box's sequence on a RESTART frame (SPEC.md 3.3), so must the
/// replay: a box that reboots 10 frames after it started sends 0 (RESTART), 1..9 again, and
/// none of them is a duplicate or a gap.
#[test]
fn replay_restarts_the_sequence_on_a_restart_frame_as_the_ingress_does() {
    let config = config();
    let mut r = Replayer::new(&config.pipeline(), SkinMode::Data);
    let mut t = 1_000_000u64;
    for seq in 0..10 {
        r.push(Timed::Skin { arrival_ns: t, bytes: heartbeat(seq, Flags::NONE) });
        t += 1_000_000;
    }
    r.push(Timed::Skin { arrival_ns: t, bytes: heartbeat(0, Flags::RESTART) });
    for seq in 1..10 {
        t += 1_000_000;
        r.push(Timed::Skin { arrival_ns: t, bytes: heartbeat(seq, Flags::NONE) });
    }
    r.tick(t);
    let c = r.counters();
    assert_eq!((c.frames, c.duplicates, c.sequence_gaps, c.restarts), (20, 0, 0, 1));
    assert_eq!(r.pipeline().skin().counters().heartbeats, 20, "every frame applied");
}

/// A capture holds skind's own COMMAND frames (the PC's sequence): they are counted as
/// foreign in the replay's summary, and the box's sequence never sees them.
#[test]
fn a_pcs_command_frames_in_a_capture_count_as_foreign() {
    let config = config();
    let mut r = Replayer::new(&config.pipeline(), SkinMode::Data);
    let mut t = 1_000_000u64;
    for seq in 5000..5010 {
        r.push(Timed::Skin { arrival_ns: t, bytes: heartbeat(seq, Flags::NONE) });
        r.push(Timed::Skin { arrival_ns: t + 1, bytes: heartbeat(seq - 4990, Flags::COMMAND) });
        t += 1_000_000;
    }
    r.tick(t);
    let c = r.counters();
    assert_eq!((c.frames, c.foreign_sources, c.sequence_gaps, c.restarts), (10, 10, 0, 0));
}
