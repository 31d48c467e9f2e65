//! A box that boots after the daemon, or reboots while it runs, comes back in its power-on mode
//! (data) and has missed the daemon's SET_MODE. Over real sockets, with a hand-driven box that
//! obeys SET_MODE: the daemon sees DATA records (and the RESTART flag) from a box it commanded into
//! event mode, sends SET_MODE again at once, and the box streams events again. Before, only the
//! start's retry loop asked, and only until the first ACK: a box that rebooted streamed in data
//! mode for as long as the daemon ran (this test then waits in vain for the reboot's switch).

use std::net::{SocketAddr, UdpSocket};
use std::time::Duration;

use skin_protocol::{
    ALL_CELLS, ALL_CHANNELS, CellSample, Command, EventMask, Flags, FrameHeader, FrameWriter, MAX_FRAME, Modality,
    Mode, Record, Status,
};
use skind::control_socket::{ControlHandler, StatusReport};
use skind::daemon::Daemon;
use skind::skin::SkinMode;

use crate::support::daemon::{ack_commands, arm_with_hand_driven_box, poll_until, start_daemon};

/// A box that streams in its current mode and obeys SET_MODE.
struct ModalBox {
    socket: UdpSocket,
    to: SocketAddr,
    sequence: u32,
    /// The next frame is the first after a (re)boot: RESTART, sequence 0.
    booting: bool,
    mode: Mode,
    cells: Vec<u16>,
    set_modes: usize,
    /// The records of every COMMAND frame that carried a SET_MODE.
    setups: Vec<Vec<Command>>,
    /// Every command received, in order.
    commands: Vec<Command>,
}

impl ModalBox {
    fn send(&mut self, records: &[Record]) {
        let mut buf = [0u8; MAX_FRAME];
        let flags = if self.booting { Flags::RESTART } else { Flags::NONE };
        if self.booting {
            self.sequence = 0;
            self.booting = false;
        }
        let header = FrameHeader { flags, box_id: 1, sequence: self.sequence, ..Default::default() };
        let mut w = FrameWriter::new(&mut buf, header).unwrap();
        for r in records {
            w.push(r).unwrap();
        }
        self.socket.send_to(w.finish(), self.to).unwrap();
        self.sequence += 1;
    }

    /// One frame of its mode: DATA for every cell, or a heartbeat in event mode.
    fn stream(&mut self) {
        let records: Vec<Record> = match self.mode {
            Mode::Data => {
                self.cells.iter().map(|&cell| Record::Data(CellSample { cell, ..Default::default() })).collect()
            }
            Mode::Event | Mode::Unknown(_) => vec![Record::Status(Status::default())],
        };
        self.send(&records);
    }

    /// Obeys and ACKs the daemon's commands.
    fn serve_commands(&mut self) {
        let mut buf = [0u8; MAX_FRAME];
        while let Ok(n) = self.socket.recv(&mut buf) {
            let mut mode = None;
            let mut frame = Vec::new();
            let acks = ack_commands(&buf[..n], |c| {
                frame.push(*c);
                if let Command::SetMode { mode: m, .. } = c {
                    mode = Some(*m);
                }
            });
            self.commands.extend_from_slice(&frame);
            if let Some(m) = mode {
                self.mode = m;
                self.set_modes += 1;
                self.setups.push(frame);
            }
            self.send(&acks);
        }
    }

    /// Everything the daemon sent while the box was off is lost.
    fn discard_commands(&self) {
        let mut buf = [0u8; MAX_FRAME];
        while self.socket.recv(&mut buf).is_ok() {}
    }
}

/// A frame every 10 ms (and the commands served) until `done` holds; returns the status.
async fn until(
    daemon: &Daemon,
    b: &mut ModalBox,
    what: &str,
    done: impl Fn(&StatusReport, &ModalBox) -> bool,
) -> StatusReport {
    poll_until(what, Duration::from_millis(10), || {
        b.serve_commands();
        b.stream();
        let s = daemon.handler.status();
        if done(&s, b) { Ok(s) } else { Err(format!("box in {:?}: {s:?}", b.mode)) }
    })
    .await
}

#[test]
fn a_box_that_boots_late_or_reboots_is_commanded_back_into_event_mode() {
    let _turn = crate::support::whole_machine();
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    rt.block_on(async {
        let (socket, ur, mut config) = arm_with_hand_driven_box().await;
        // Not the defaults, to see them come from the config.
        config = config
            .with_edits(|f| {
                f.skin.sample_rate_hz = 200.0;
                f.skin.event_delta_force = 9;
                f.skin.event_delta_proximity = 80;
            })
            .expect("a valid edit");
        let cells: Vec<u16> = config.skin().cells.iter().take(8).map(|c| c.id).collect();
        let daemon = start_daemon(&config, SkinMode::Event).await;
        let to = daemon.listen[0].expect("UDP box");
        let mut b = ModalBox {
            socket,
            to,
            sequence: 0,
            booting: true,
            mode: Mode::Data,
            cells,
            set_modes: 0,
            setups: Vec::new(),
            commands: Vec::new(),
        };

        // The box boots after the daemon: the start's SET_MODE and its two retransmissions
        // (100 ms apart) went nowhere, and its retry loop waits a second before the next.
        tokio::time::sleep(Duration::from_millis(400)).await;
        b.discard_commands();
        let s = until(&daemon, &mut b, "the late box in event mode", |_, b| b.mode == Mode::Event).await;
        assert!(s.boxes[0].counters.mode_resends >= 1, "the ingress re-commanded it: {:?}", s.boxes[0]);
        until(&daemon, &mut b, "active", |s, _| s.state == "active").await;

        // It reboots, back in data mode, with its sequence from 0.
        let before = daemon.handler.status().boxes[0].counters;
        let set_modes = b.set_modes;
        b.mode = Mode::Data;
        b.booting = true;
        let s = until(&daemon, &mut b, "the rebooted box in event mode", |_, b| b.mode == Mode::Event).await;
        assert!(b.set_modes > set_modes);
        let after = &s.boxes[0].counters;
        assert!(after.mode_resends > before.mode_resends, "{after:?}");
        assert_eq!(after.sequence_gaps, before.sequence_gaps, "a restart is no gap");
        // It stays there. Once the frames it sent before switching have passed (and the 200 ms
        // between resends), nothing more is sent for 500 ms of events.
        let run_for = |ms: u64| {
            let t0 = std::time::Instant::now();
            move |_: &StatusReport, _: &ModalBox| t0.elapsed() > Duration::from_millis(ms)
        };
        let settled = until(&daemon, &mut b, "250 ms in event mode", run_for(250)).await.boxes[0].counters.mode_resends;
        let s = until(&daemon, &mut b, "500 ms more", run_for(500)).await;
        assert_eq!(s.boxes[0].counters.mode_resends, settled, "{:?}", s.boxes[0]);
        assert_eq!(b.mode, Mode::Event);
        assert_eq!(s.mode, SkinMode::Event);
        // Every SET_MODE comes with the config's rate and send-on-delta thresholds (a box that
        // restarted forgot them), before it, and asks for the events the controller uses (Alg. 1:
        // force and proximity), never for acceleration or temperature.
        let expected = [
            Command::SetRate { cell: ALL_CELLS, rate_hz: 200 },
            Command::SetThreshold { cell: ALL_CELLS, modality: Modality::Force, channel: ALL_CHANNELS, threshold: 9 },
            Command::SetThreshold {
                cell: ALL_CELLS,
                modality: Modality::Proximity,
                channel: ALL_CHANNELS,
                threshold: 80,
            },
            Command::SetMode {
                cell: ALL_CELLS,
                mode: Mode::Event,
                event_mask: EventMask(EventMask::FORCE.0 | EventMask::PROXIMITY.0),
            },
        ];
        assert!(b.setups.len() >= 2, "the late box and the reboot: {:?}", b.setups);
        assert!(b.setups.iter().all(|f| f[..] == expected[..]), "{:?}", b.setups);

        // New thresholds through the control socket's handler: sent at once, and part of the
        // set-up the next reboot gets.
        let reply = daemon.handler.set_event_deltas(11, 130).expect("accepted");
        assert!(reply.contains("1 box(es)"), "{reply}");
        let threshold =
            |modality, threshold| Command::SetThreshold { cell: ALL_CELLS, modality, channel: ALL_CHANNELS, threshold };
        let new = [threshold(Modality::Force, 11), threshold(Modality::Proximity, 130)];
        let commands = b.commands.len();
        until(&daemon, &mut b, "the new thresholds", |_, b| b.commands[commands..].windows(2).any(|w| w == new)).await;
        let setups = b.setups.len();
        b.mode = Mode::Data;
        b.booting = true;
        until(&daemon, &mut b, "the rebooted box's set-up", |_, b| b.setups.len() > setups).await;
        assert_eq!(b.setups.last().unwrap()[1..3], new, "{:?}", b.setups.last());
        let setup = daemon.handler.status().boxes[0].setup;
        assert_eq!((setup.rate_hz, setup.event_delta_force, setup.event_delta_proximity), (200, 11, 130), "{setup:?}");

        let _ = daemon.stop(Duration::from_millis(500)).await;
        drop(ur);
    });
}
