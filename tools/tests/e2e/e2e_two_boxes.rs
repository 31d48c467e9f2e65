//! Two interface boxes over real sockets: the daemon stays Connecting until both have been heard,
//! and one box falling silent while the other keeps sending is a fault that names it (the
//! supervisor checks the stalest box, `pipeline::SkinFreshness`).

use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

use skin_protocol::{FrameHeader, FrameWriter, MAX_FRAME, Record, Status};
use skind::control_socket::{ControlHandler, StatusReport};
use skind::daemon::Daemon;
use skind::skin::SkinMode;

use crate::support::daemon::{example_arm_on_ursim, poll_until, start_daemon};

/// A box that only sends heartbeats (event mode, nothing touched).
struct HeartbeatBox {
    id: u16,
    socket: UdpSocket,
    to: SocketAddr,
    sequence: u32,
}

impl HeartbeatBox {
    fn beat(&mut self) {
        let mut buf = [0u8; MAX_FRAME];
        let header = FrameHeader { box_id: self.id, sequence: self.sequence, ..Default::default() };
        let mut w = FrameWriter::new(&mut buf, header).unwrap();
        w.push(&Record::Status(Status::default())).unwrap();
        self.socket.send_to(w.finish(), self.to).unwrap();
        self.sequence += 1;
    }
}

/// Heartbeats every 50 ms from `boxes` until `done` holds for the daemon's status; returns it.
async fn beat_until(
    daemon: &Daemon,
    boxes: &mut [&mut HeartbeatBox],
    what: &str,
    done: impl Fn(&StatusReport) -> bool,
) -> StatusReport {
    poll_until(what, Duration::from_millis(50), || {
        for b in boxes.iter_mut() {
            b.beat();
        }
        let s = daemon.handler.status();
        if done(&s) { Ok(s) } else { Err(format!("{s:?}")) }
    })
    .await
}

#[test]
fn a_second_box_is_waited_for_and_its_silence_is_a_fault_that_names_it() {
    let _turn = crate::support::whole_machine();
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    rt.block_on(async {
        let (ur, config) = example_arm_on_ursim(|config| {
            *config = config
                .with_edits(|f| {
                    let mut second = f.skin.boxes[0].clone();
                    second.id = 2;
                    second.listen = Some("127.0.0.1:0".into()); // an address of its own
                    f.skin.boxes.push(second);
                })
                .expect("a valid edit");
        })
        .await;
        assert_eq!(config.runtime().heartbeat_timeout_ms, 500);
        let daemon = start_daemon(&config, SkinMode::Event).await;
        let to = |i: usize| daemon.listen[i].expect("UDP box");
        let new_box = |i: usize| HeartbeatBox {
            id: config.skin().boxes[i].id,
            socket: UdpSocket::bind("127.0.0.1:0").unwrap(),
            to: to(i),
            sequence: 0,
        };
        let (mut one, mut two) = (new_box(0), new_box(1));

        // The robot side comes up; box 2 is still silent: the daemon waits for it.
        let waiting = Some("missed heartbeats (box 2, not heard yet)");
        let s = beat_until(&daemon, &mut [&mut one], "waiting for box 2", |s| s.reason.as_deref() == waiting).await;
        assert!(s.rtde.program_running, "{s:?}");
        assert_eq!(s.state, "connecting", "box 2 not heard yet: {s:?}");
        assert!(s.boxes[0].last_heard_ms.is_some() && s.boxes[1].last_heard_ms.is_none(), "{:?}", s.boxes);
        // A second more of box 1 alone changes nothing: no timeout turns the wait into Ready.
        let t0 = Instant::now();
        let s = beat_until(&daemon, &mut [&mut one], "a second", |_| t0.elapsed() > Duration::from_secs(1)).await;
        assert_eq!((s.state.as_str(), s.reason.as_deref()), ("connecting", waiting), "{s:?}");

        beat_until(&daemon, &mut [&mut one, &mut two], "both boxes heard: active", |s| s.state == "active").await;

        // Box 2 falls silent; box 1 keeps its heartbeats coming.
        let silent_since = Instant::now();
        let s = beat_until(&daemon, &mut [&mut one], "box 2 silent: faulted", |s| s.state == "faulted").await;
        // Box 2's last heartbeat came up to one 50 ms beat before `silent_since`.
        assert!(silent_since.elapsed() >= Duration::from_millis(400), "faulted before the heartbeat timeout");
        assert_eq!(s.reason.as_deref(), Some("missed heartbeats (box 2)"));
        let silent_ms = s.boxes[1].last_heard_ms.expect("box 2 was heard");
        assert!(silent_ms > 500.0, "box 2 last heard {silent_ms} ms ago");

        // The fault is in the log the status carries: the only one since the start.
        let faults: Vec<(&str, u64)> = s.faults.iter().map(|f| (f.reason.as_str(), f.count)).collect();
        assert_eq!(faults, [("missed heartbeats", 1)], "{s:?}");
        let last = s.last_fault.as_ref().expect("the newest fault");
        assert_eq!(last.reason, "missed heartbeats");
        assert!(last.ago_s >= 0.0 && last.ago_s < 1.0, "entered just now: {last:?}");

        // It comes back: recovery is automatic in the example config.
        let s = beat_until(&daemon, &mut [&mut one, &mut two], "box 2 back: active", |s| s.state == "active").await;
        assert_eq!(s.faults.iter().map(|f| f.count).sum::<u64>(), 1, "recovering is not a fault: {s:?}");
        let _ = daemon.stop(Duration::from_millis(500)).await;
        drop(ur);
    });
}
