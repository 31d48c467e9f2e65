//! Shared by the daemon tests over real sockets: ur-sim on loopback, the example arm's config
//! pointed at it, a daemon on that config, and waiting for its status to reach a state.

use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

use skin_protocol::{Ack, AckStatus, Command, FrameHeader, FrameWriter, MAX_FRAME, Record, Status};

use skind::config::{Config, load};
use skind::control_socket::{ControlHandler, StatusReport};
use skind::daemon::{Daemon, Options};
use skind::skin::SkinMode;
use skind_tools::sim::demo::loopback_config;
use skind_tools::sim::ursim::{Flavour, SimConfig, SimEvent, UrSim};

/// ur-sim (e-Series) on loopback and config/tomm-right-arm.toml, changed by `edit` and then
/// pointed at it (`loopback_config` gives every box and robot port a free one of its own).
pub async fn example_arm_on_ursim(edit: impl FnOnce(&mut Config)) -> (UrSim, Config) {
    let ur = UrSim::start(SimConfig::loopback(Flavour::ESeries)).await.expect("ur-sim");
    let mut config = load(concat!(env!("CARGO_MANIFEST_DIR"), "/../config/tomm-right-arm.toml")).expect("config");
    edit(&mut config);
    let config = loopback_config(&config, &ur).expect("loopback config");
    (ur, config)
}

/// The daemon on `config` in `mode` (no control socket).
pub async fn start_daemon(config: &Config, mode: SkinMode) -> Daemon {
    Daemon::start(config, &Options { mode: Some(mode), ..Options::default() }).await.expect("daemon")
}

/// Calls `check` every `every` until it returns `Ok` (at most 10 s, generous for a loaded
/// machine); `Err` says what it saw meanwhile, for the failure message.
pub async fn poll_until<R>(what: &str, every: Duration, mut check: impl FnMut() -> Result<R, String>) -> R {
    let t0 = Instant::now();
    loop {
        match check() {
            Ok(r) => return r,
            Err(seen) => assert!(t0.elapsed() < Duration::from_secs(10), "{what}: not within 10 s: {seen}"),
        }
        tokio::time::sleep(every).await;
    }
}

/// For a hand-driven box: a non-blocking socket, and the example arm on ur-sim whose box 1 sends
/// its COMMAND frames (SET_MODE, REQUEST_KEYFRAME) to that socket.
pub async fn arm_with_hand_driven_box() -> (UdpSocket, UrSim, Config) {
    let socket = UdpSocket::bind("127.0.0.1:0").expect("box socket");
    socket.set_nonblocking(true).expect("non-blocking");
    let (ur, mut config) = example_arm_on_ursim(|_| {}).await;
    // After the loopback rewrite (it picks its own ports): the daemon commands this socket.
    config = config
        .with_edits(|f| {
            f.skin.boxes[0].command = Some(socket.local_addr().expect("address").to_string());
        })
        .expect("a valid edit");
    (socket, ur, config)
}

/// The answer to one COMMAND frame: an OK ACK per command, each command shown to `seen` first.
pub fn ack_commands(frame: &[u8], mut seen: impl FnMut(&Command)) -> Vec<Record> {
    let (header, records) = skin_protocol::decode(frame).expect("a COMMAND frame");
    records
        .enumerate()
        .filter_map(|(index, r)| match r {
            Record::Command(c) => {
                seen(&c);
                Some(Record::Ack(Ack {
                    sequence: header.sequence,
                    index: index as u8,
                    command: u8::from(c.kind()),
                    cell: skin_protocol::ALL_CELLS,
                    status: AckStatus::Ok,
                }))
            }
            _ => None,
        })
        .collect()
}

/// A hand-driven event-mode box 1: frames (a heartbeat STATUS record first) to the daemon from
/// `socket`, whose address is also the box's command address ([`arm_with_hand_driven_box`]).
pub struct HandBox {
    pub socket: UdpSocket,
    pub to: SocketAddr,
    pub sequence: u32,
    /// REQUEST_KEYFRAME commands seen so far.
    pub keyframe_requests: usize,
}

impl HandBox {
    pub fn new(socket: UdpSocket, daemon: &Daemon) -> Self {
        Self { socket, to: daemon.listen[0].expect("UDP box"), sequence: 0, keyframe_requests: 0 }
    }

    /// One frame: a heartbeat, then `records`.
    pub fn send(&mut self, records: &[Record]) {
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

    /// Answers the daemon's commands: ACKs them, and counts keyframe requests.
    pub fn serve_commands(&mut self) {
        let mut buf = [0u8; MAX_FRAME];
        while let Ok(n) = self.socket.recv(&mut buf) {
            let mut requests = 0;
            let acks =
                ack_commands(&buf[..n], |c| requests += usize::from(matches!(c, Command::RequestKeyframe { .. })));
            self.keyframe_requests += requests;
            self.send(&acks);
        }
    }

    /// The commands answered, then a heartbeat.
    pub fn beat(&mut self) {
        self.serve_commands();
        self.send(&[]);
    }
}

/// Heartbeats of `b` every 20 ms (its commands served) until the daemon's status satisfies
/// `done`; returns that status.
pub async fn until_beating(
    daemon: &Daemon,
    b: &mut HandBox,
    what: &str,
    done: impl Fn(&StatusReport) -> bool,
) -> StatusReport {
    poll_until(what, Duration::from_millis(20), || {
        b.beat();
        let s = daemon.handler.status();
        if done(&s) { Ok(s) } else { Err(format!("{} {:?} {:?}", s.state, s.reason, s.rtde)) }
    })
    .await
}

/// How often ur-sim started skind's program.
pub fn skind_starts(ur: &UrSim) -> usize {
    ur.events().iter().filter(|e| matches!(e, SimEvent::ProgramStarted { skind: true, .. })).count()
}

/// [`arm_with_hand_driven_box`] with `edit` applied to the config, the daemon on it in event
/// mode, and its box beating until the daemon is Active.
pub async fn active_with_hand_driven_box(edit: impl FnOnce(&mut Config)) -> (Daemon, HandBox, UrSim, Config) {
    let (socket, ur, mut config) = arm_with_hand_driven_box().await;
    edit(&mut config);
    let daemon = start_daemon(&config, SkinMode::Event).await;
    let mut b = HandBox::new(socket, &daemon);
    until_beating(&daemon, &mut b, "active", |s| s.state == "active").await;
    (daemon, b, ur, config)
}
