//! The whole daemon over real sockets: an operator stops the robot program (dashboard `stop`).
//! skind leaves it stopped (the supervisor is Faulted, `robot program not playing`) until the
//! operator decides otherwise: `recover` on the control socket re-arms the RTDE link, the program
//! is uploaded again and plays, and the supervisor recovers (`recovery = "auto"`).

use std::net::{SocketAddr, UdpSocket};
use std::time::Duration;

use skin_protocol::{FrameHeader, FrameWriter, MAX_FRAME, Record, Status};
use skind::config::SkinMode;
use skind::runtime::control_socket::{ControlHandler, StatusReport};
use skind::runtime::daemon::Daemon;
use skind::sim::ursim::{SimEvent, UrSim};

mod daemon_common;
use daemon_common::{ack_commands, arm_with_hand_driven_box, poll_until, start_daemon};

/// A hand-driven event-mode box that only sends heartbeats (a STATUS record) and ACKs commands.
struct QuietBox {
    socket: UdpSocket,
    to: SocketAddr,
    sequence: u32,
}

impl QuietBox {
    fn send(&mut self, records: &[Record]) {
        let mut buf = [0u8; MAX_FRAME];
        let header = FrameHeader { box_id: 1, sequence: self.sequence, ..Default::default() };
        let mut w = FrameWriter::new(&mut buf, header).unwrap();
        w.push(&Record::Status(Status::default())).unwrap();
        for r in records {
            w.push(r).unwrap();
        }
        self.socket.send_to(w.finish(), self.to).unwrap();
        self.sequence += 1;
    }

    /// ACKs the daemon's commands, then sends a heartbeat.
    fn beat(&mut self) {
        let mut buf = [0u8; MAX_FRAME];
        while let Ok(n) = self.socket.recv(&mut buf) {
            let acks = ack_commands(&buf[..n], |_| {});
            self.send(&acks);
        }
        self.send(&[]);
    }
}

/// Heartbeats every 20 ms until `done` holds; returns the status.
async fn until(daemon: &Daemon, b: &mut QuietBox, what: &str, done: impl Fn(&StatusReport) -> bool) -> StatusReport {
    poll_until(what, Duration::from_millis(20), || {
        b.beat();
        let s = daemon.handler.status();
        if done(&s) { Ok(s) } else { Err(format!("{} {:?} {:?}", s.state, s.reason, s.rtde)) }
    })
    .await
}

fn skind_starts(ur: &UrSim) -> usize {
    ur.events().iter().filter(|e| matches!(e, SimEvent::ProgramStarted { skind: true, .. })).count()
}

#[test]
fn recover_re_arms_a_program_an_operator_stopped() {
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    rt.block_on(async {
        let (socket, ur, config) = arm_with_hand_driven_box().await;
        let daemon = start_daemon(&config, SkinMode::Event).await;
        let mut b = QuietBox { socket, to: daemon.listen[0].expect("UDP box"), sequence: 0 };
        until(&daemon, &mut b, "active", |s| s.state == "active").await;
        assert_eq!(skind_starts(&ur), 1);

        // The operator's stop: skind does not upload the program again on its own.
        ur.with_controller(|c| c.stop_program(4.0));
        let s = until(&daemon, &mut b, "faulted", |s| s.state == "faulted").await;
        assert_eq!(s.reason.as_deref(), Some("robot program not playing"), "{s:?}");
        // Longer than the 2 s between two uploads.
        for _ in 0..125 {
            b.beat();
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        let s = daemon.handler.status();
        assert_eq!((s.state.as_str(), skind_starts(&ur)), ("faulted", 1), "an operator's stop was overridden");

        // The operator's decision.
        let reply = daemon.handler.recover().expect("recover is accepted while Faulted");
        assert!(reply.contains("uploaded again"), "{reply}");
        let s = until(&daemon, &mut b, "active again after the re-arm", |s| s.state == "active").await;
        assert!(s.rtde.program_running, "{s:?}");
        assert_eq!(skind_starts(&ur), 2);
        let _ = daemon.stop(Duration::from_millis(500)).await;
        drop(ur);
    });
}
