//! COMMAND frames to the interface boxes (SPEC.md: PC -> box, each acknowledged).
//!
//! The daemon sends SET_MODE, after the config's SET_RATE and SET_THRESHOLDs in the same frame
//! ([`BoxSetup`]), to every box at start, on a mode switch and whenever a box streams in another
//! mode (it rebooted, or missed the command: docs/runtime.md, "Box mode"), and REQUEST_KEYFRAME
//! whenever an event-mode box may have lost frames (docs/runtime.md, "Lost events"). A command is retransmitted every 100 ms until the box ACKs
//! its frame sequence, at most 3 times (SPEC.md's retransmission rule); an unacknowledged
//! command is logged, never fatal, and repeats of a line are folded ([`CommandLog`]).

use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, AtomicU16, AtomicU32, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;

use skin_protocol::{ALL_CELLS, ALL_CHANNELS, Command, Flags, FrameHeader, MAX_FRAME, Modality, Mode, Record};

use socket2::Socket;

use super::command_log::{BoxRequest, CommandLog, FireAndForget, Outcome};
use crate::pipeline::EVENT_MODALITIES;
use crate::skin::{InterfaceBox, SkinMode, SkinParams, Transport};

use crate::runtime::net::{MacAddr, SKIN_ETHERTYPE, interface_index, parse_mac, send_ethernet};
use crate::runtime::rt::monotonic_ns;

enum Link {
    Udp {
        socket: Socket,
        to: SocketAddr,
    },
    Ethernet {
        socket: Socket,
        ifindex: i32,
        dst: MacAddr,
        src: MacAddr,
    },
    /// No command address configured: the box is receive-only.
    None,
}

/// What every box is commanded into besides its mode, from the arm's config (`[skin]`): the
/// cells' sample rate and their send-on-delta thresholds. A box forgets them when it restarts, so
/// they travel with every SET_MODE.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BoxSetup {
    /// SET_RATE [Hz]: data mode's rate, event mode's evaluation rate.
    pub rate_hz: u16,
    /// SET_THRESHOLD of the three force channels [counts of 1/1024].
    pub delta_force: u16,
    /// SET_THRESHOLD of the proximity channel [counts of 1/65536].
    pub delta_proximity: u16,
}

impl BoxSetup {
    /// The config's rate and thresholds (validated: a whole rate in 1..=1000 Hz).
    pub fn from_config(skin: &SkinParams) -> Self {
        Self {
            rate_hz: skin.sample_rate_hz as u16,
            delta_force: skin.event_delta_force,
            delta_proximity: skin.event_delta_proximity,
        }
    }

    /// One COMMAND frame's records for every cell of the box: SET_RATE, the force and proximity
    /// SET_THRESHOLDs, then SET_MODE, so that a cell enters event mode with its thresholds set;
    /// events only for the modalities the skin state uses ([`EVENT_MODALITIES`]).
    pub fn commands(&self, mode: SkinMode) -> [Command; 4] {
        let mode = match mode {
            SkinMode::Data => Mode::Data,
            SkinMode::Event => Mode::Event,
        };
        let [force, proximity] = self.threshold_commands();
        [
            Command::SetRate { cell: ALL_CELLS, rate_hz: self.rate_hz },
            force,
            proximity,
            Command::SetMode { cell: ALL_CELLS, mode, event_mask: EVENT_MODALITIES },
        ]
    }

    /// SET_THRESHOLD of the three force channels and of proximity, every cell.
    pub fn threshold_commands(&self) -> [Command; 2] {
        let threshold =
            |modality, threshold| Command::SetThreshold { cell: ALL_CELLS, modality, channel: ALL_CHANNELS, threshold };
        [threshold(Modality::Force, self.delta_force), threshold(Modality::Proximity, self.delta_proximity)]
    }
}

/// The COMMAND sequences a box acknowledged lately, written by the ingress and read by
/// [`BoxCommander::send_acked`]: slot `sequence % ACK_LOG_LEN` holds the newest ACKed sequence
/// that maps to it (tagged, so that sequence 0 is not taken for ACKed by an empty slot). A
/// command's ACK is looked for only while at most `ACK_LOG_LEN` newer frames went out, which its
/// 300 ms of retransmissions never see.
#[derive(Debug)]
pub struct AckLog {
    slots: [AtomicU64; ACK_LOG_LEN],
}

const ACK_LOG_LEN: usize = 64;

/// ACKs are taken for answers to the last this many COMMAND frames sent.
pub const ACK_WINDOW: u32 = 4096;
const ACKED: u64 = 1 << 32;

impl Default for AckLog {
    fn default() -> Self {
        Self { slots: std::array::from_fn(|_| AtomicU64::new(0)) }
    }
}

impl AckLog {
    /// An ACK of COMMAND frame `sequence` came (one per record: repeats are harmless).
    pub fn record(&self, sequence: u32) {
        self.slots[sequence as usize % ACK_LOG_LEN].store(ACKED | u64::from(sequence), Ordering::Release);
    }

    /// Frame `sequence` was acknowledged.
    pub fn contains(&self, sequence: u32) -> bool {
        self.slots[sequence as usize % ACK_LOG_LEN].load(Ordering::Acquire) == ACKED | u64::from(sequence)
    }
}

/// Sends COMMAND frames to one box.
pub struct BoxCommander {
    box_id: u16,
    link: Link,
    rate_hz: u16,
    /// The send-on-delta thresholds of [`BoxSetup`] (the control socket may change them).
    delta_force: AtomicU16,
    delta_proximity: AtomicU16,
    sequence: AtomicU32,
    /// The sequences the box ACKed (written by the ingress).
    pub acked: Arc<AckLog>,
    /// The box was last commanded into event mode (lost frames then lose skin state).
    event_mode: AtomicBool,
    /// When that mode was last commanded [ns, monotonic].
    commanded_ns: AtomicU64,
    /// The log lines about this box's commands, repeats folded.
    log: Mutex<CommandLog>,
}

impl BoxCommander {
    /// `socket` is a handle on the box's ingress socket (UDP or AF_PACKET), so that ACKs come
    /// back to the ingress.
    pub fn new(b: &InterfaceBox, setup: BoxSetup, socket: Socket) -> std::io::Result<Self> {
        let link = match b.transport {
            Transport::Udp => match b.command.as_deref().map(str::parse::<SocketAddr>) {
                Some(Ok(to)) => Link::Udp { socket, to },
                _ => Link::None,
            },
            Transport::Ethernet => {
                let iface = b.interface.clone().unwrap_or_default();
                let dst = parse_mac(&b.source).map_err(|e| std::io::Error::other(e.to_string()))?;
                let src = interface_mac(&iface).unwrap_or([0; 6]);
                Link::Ethernet { socket, ifindex: interface_index(&iface)?, dst, src }
            }
        };
        Ok(Self {
            box_id: b.id,
            link,
            rate_hz: setup.rate_hz,
            delta_force: AtomicU16::new(setup.delta_force),
            delta_proximity: AtomicU16::new(setup.delta_proximity),
            sequence: AtomicU32::new(1),
            acked: Arc::new(AckLog::default()),
            event_mode: AtomicBool::new(false),
            commanded_ns: AtomicU64::new(0),
            log: Mutex::new(CommandLog::new(b.id)),
        })
    }

    /// Whether a COMMAND frame with `sequence` went out from here lately (among the last
    /// [`ACK_WINDOW`] sequences): an ACK naming any other is unsolicited.
    pub fn has_sent(&self, sequence: u32) -> bool {
        let next = self.sequence.load(Ordering::Relaxed);
        let behind = next.wrapping_sub(sequence);
        sequence != 0 && (1..=ACK_WINDOW).contains(&behind) && behind < next
    }

    /// Sends one frame with `commands` under a new sequence number; returns it.
    pub fn send(&self, commands: &[Command]) -> std::io::Result<u32> {
        let sequence = self.sequence.fetch_add(1, Ordering::Relaxed);
        self.send_as(sequence, commands).map(|()| sequence)
    }

    /// Sends one frame with `commands` under `sequence` (a new one, or a retransmission's).
    fn send_as(&self, sequence: u32, commands: &[Command]) -> std::io::Result<()> {
        let header = FrameHeader {
            flags: Flags::COMMAND,
            box_id: self.box_id,
            sequence,
            timestamp_ns: monotonic_ns(),
            record_count: 0,
        };
        let records: Vec<Record> = commands.iter().map(|c| Record::Command(*c)).collect();
        let mut buf = [0u8; MAX_FRAME];
        let n = skin_protocol::emit_frame(&header, &records, &mut buf)
            .map_err(|e| std::io::Error::other(format!("cannot encode COMMAND frame: {e:?}")))?;
        match &self.link {
            Link::Udp { socket, to } => socket.send_to(&buf[..n], &(*to).into()).map(|_| ()),
            Link::Ethernet { socket, ifindex, dst, src } => {
                send_ethernet(socket, *ifindex, *dst, *src, SKIN_ETHERTYPE, &buf[..n]).map(|_| ())
            }
            Link::None => Ok(()),
        }
    }

    pub fn has_link(&self) -> bool {
        !matches!(self.link, Link::None)
    }

    /// Sends and retransmits under the same sequence until that sequence is ACKed (every
    /// 100 ms, 3 tries: SPEC.md 4.5). `Ok(true)` when acknowledged.
    pub async fn send_acked(&self, commands: &[Command]) -> std::io::Result<bool> {
        if !self.has_link() {
            return Ok(false);
        }
        let seq = self.sequence.fetch_add(1, Ordering::Relaxed);
        for _ in 0..3 {
            self.send_as(seq, commands)?;
            for _ in 0..10 {
                tokio::time::sleep(Duration::from_millis(10)).await;
                if self.acked.contains(seq) {
                    return Ok(true);
                }
            }
        }
        Ok(false)
    }

    /// SET_MODE for all cells of the box, with the rate and thresholds ([`BoxSetup::commands`]),
    /// acknowledged. Into event mode, an acknowledged SET_MODE is followed by a REQUEST_KEYFRAME:
    /// a box already in event mode (skind restarted, the box did not) sends nothing for a cell
    /// that is held still, so without the snapshot a hand resting on the skin at the start was
    /// not felt until it moved (and then from one channel against two zeros).
    pub async fn set_mode(&self, mode: SkinMode) -> std::io::Result<bool> {
        self.mark_mode(mode);
        let acked = self.send_acked(&self.setup().commands(mode)).await?;
        if acked && mode == SkinMode::Event {
            self.request_keyframe();
        }
        Ok(acked)
    }

    /// The same into the mode last commanded, once, without waiting for the ACK: for a box seen
    /// streaming in another mode or restarted (the ingress sends it again while the box keeps
    /// doing so).
    pub fn resend_mode(&self) {
        if let Err(e) = self.send(&self.setup().commands(self.commanded_mode())) {
            self.log().not_sent(FireAndForget::ModeResend, &e, monotonic_ns());
        }
    }

    /// The set-up sent with every SET_MODE.
    pub fn setup(&self) -> BoxSetup {
        BoxSetup {
            rate_hz: self.rate_hz,
            delta_force: self.delta_force.load(Ordering::Relaxed),
            delta_proximity: self.delta_proximity.load(Ordering::Relaxed),
        }
    }

    /// New send-on-delta thresholds: sent now (acknowledged) and with every set-up after.
    pub async fn set_event_deltas(&self, force: u16, proximity: u16) -> std::io::Result<bool> {
        self.delta_force.store(force, Ordering::Relaxed);
        self.delta_proximity.store(proximity, Ordering::Relaxed);
        self.send_acked(&self.setup().threshold_commands()).await
    }

    /// Notes the mode the box is being commanded into ([`Self::set_mode`] does this first).
    pub fn mark_mode(&self, mode: SkinMode) {
        self.event_mode.store(mode == SkinMode::Event, Ordering::Relaxed);
        self.commanded_ns.store(monotonic_ns(), Ordering::Relaxed);
    }

    /// When the mode was last commanded ([`Self::mark_mode`]) [ns, monotonic].
    pub fn commanded_ns(&self) -> u64 {
        self.commanded_ns.load(Ordering::Relaxed)
    }

    /// The mode this box was last commanded into is event mode.
    pub fn in_event_mode(&self) -> bool {
        self.event_mode.load(Ordering::Relaxed)
    }

    /// The mode this box was last commanded into.
    pub fn commanded_mode(&self) -> SkinMode {
        if self.in_event_mode() { SkinMode::Event } else { SkinMode::Data }
    }

    /// REQUEST_KEYFRAME for all cells; fire and forget (the ingress asks again after the next
    /// drop).
    pub fn request_keyframe(&self) {
        if let Err(e) = self.send(&[Command::RequestKeyframe { cell: ALL_CELLS }]) {
            self.log().not_sent(FireAndForget::KeyframeRequest, &e, monotonic_ns());
        }
    }

    /// Logs what became of `request` ([`Self::set_mode`], [`Self::set_event_deltas`]); nothing
    /// for a receive-only box. Repeats of an outcome are folded ([`CommandLog`]).
    pub fn report(&self, request: BoxRequest, result: &std::io::Result<bool>) {
        let (outcome, error) = match result {
            Ok(true) => (Outcome::Acknowledged, None),
            Ok(false) if !self.has_link() => return,
            Ok(false) => (Outcome::NotAcknowledged, None),
            Err(e) => (Outcome::NotSent, Some(e)),
        };
        self.log().outcome(request, outcome, error, monotonic_ns());
    }

    /// Reports the command lines folded in windows that have passed ([`CommandLog::flush`]).
    pub fn flush_log(&self, now_ns: u64) {
        self.log().flush(now_ns);
    }

    fn log(&self) -> std::sync::MutexGuard<'_, CommandLog> {
        self.log.lock().unwrap_or_else(PoisonError::into_inner)
    }
}

/// The MAC address of a network interface (from sysfs).
fn interface_mac(iface: &str) -> Option<MacAddr> {
    let text = std::fs::read_to_string(format!("/sys/class/net/{iface}/address")).ok()?;
    parse_mac(text.trim()).ok()
}

#[cfg(test)]
pub(crate) mod tests {
    use std::net::UdpSocket;

    use super::*;

    /// A commander whose box is `box_rx` (UDP on loopback; the ingress's tests use it too).
    pub(crate) fn commander(box_rx: &UdpSocket) -> BoxCommander {
        let b = InterfaceBox {
            id: 1,
            transport: Transport::Udp,
            listen: Some("127.0.0.1:0".into()),
            source: "127.0.0.1".into(),
            command: Some(box_rx.local_addr().unwrap().to_string()),
            interface: None,
            recv_buffer: 1 << 16,
        };
        let socket = Socket::from(UdpSocket::bind("127.0.0.1:0").unwrap());
        BoxCommander::new(&b, BoxSetup { rate_hz: 250, delta_force: 5, delta_proximity: 96 }, socket).unwrap()
    }

    /// The sequence number of the next COMMAND frame `box_rx` receives.
    fn next_sequence(box_rx: &UdpSocket) -> u32 {
        let mut buf = [0u8; MAX_FRAME];
        let n = box_rx.recv(&mut buf).unwrap();
        skin_protocol::decode(&buf[..n]).unwrap().0.sequence
    }

    #[test]
    fn the_ack_log_holds_each_acknowledged_sequence_and_no_other() {
        let log = AckLog::default();
        assert!(!log.contains(0) && !log.contains(1), "an empty log holds nothing, sequence 0 included");
        log.record(5);
        log.record(7);
        assert!(log.contains(5) && log.contains(7));
        assert!(!log.contains(6) && !log.contains(4), "an ACK of a later frame is not one of an earlier");
        // 64 sequences later the slot is reused: the newer sequence, not the older, is held.
        log.record(5 + ACK_LOG_LEN as u32);
        assert!(log.contains(5 + ACK_LOG_LEN as u32) && !log.contains(5));
        log.record(u32::MAX);
        assert!(log.contains(u32::MAX));
    }

    /// SPEC.md 4.5: a lost command is retransmitted under its own sequence, and an ACK of a
    /// frame sent meanwhile (a keyframe request from the ingress) does not count for it.
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_lost_command_is_retransmitted_under_its_sequence_and_a_later_ack_does_not_count() {
        let box_rx = UdpSocket::bind("127.0.0.1:0").unwrap();
        box_rx.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
        let c = Arc::new(commander(&box_rx));
        let sender = c.clone();
        let sent = tokio::spawn(async move { sender.send_acked(&sender.setup().threshold_commands()).await });
        // The first transmission is lost; a keyframe request goes out and is ACKed meanwhile.
        let first = next_sequence(&box_rx);
        c.request_keyframe();
        let keyframe = next_sequence(&box_rx);
        assert!(keyframe > first);
        c.acked.record(keyframe);
        // The retransmission carries the first sequence; its ACK ends the wait.
        let again = next_sequence(&box_rx);
        assert_eq!(again, first, "a retransmission keeps its frame's sequence (SPEC.md 4.5)");
        assert!(!sent.is_finished(), "the keyframe request's ACK was taken for the lost command's");
        c.acked.record(again);
        assert!(sent.await.unwrap().unwrap(), "ACKed after the retransmission");
    }

    /// The commands of the next COMMAND frame `box_rx` receives, with its sequence.
    fn next_frame(box_rx: &UdpSocket) -> (u32, Vec<Command>) {
        let mut buf = [0u8; MAX_FRAME];
        let n = box_rx.recv(&mut buf).unwrap();
        let (header, records) = skin_protocol::decode(&buf[..n]).unwrap();
        let commands = records.filter_map(|r| match r {
            Record::Command(c) => Some(c),
            _ => None,
        });
        (header.sequence, commands.collect())
    }

    /// A daemon that starts (or switches) into event mode asks for a snapshot once the box took
    /// the mode: a box already in event mode sends nothing for a cell held still.
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn an_acknowledged_switch_into_event_mode_asks_for_a_keyframe() {
        let box_rx = UdpSocket::bind("127.0.0.1:0").unwrap();
        box_rx.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
        let c = Arc::new(commander(&box_rx));
        for mode in [SkinMode::Event, SkinMode::Data] {
            let setter = c.clone();
            let set = tokio::spawn(async move { setter.set_mode(mode).await });
            let (seq, commands) = next_frame(&box_rx);
            assert!(matches!(commands.last(), Some(Command::SetMode { .. })), "{commands:?}");
            c.acked.record(seq);
            assert!(set.await.unwrap().unwrap());
            if mode == SkinMode::Event {
                let (_, commands) = next_frame(&box_rx);
                assert_eq!(commands, [Command::RequestKeyframe { cell: ALL_CELLS }]);
            }
        }
        // Into data mode nothing more is sent (data frames carry every cell's state).
        box_rx.set_read_timeout(Some(Duration::from_millis(100))).unwrap();
        let mut buf = [0u8; MAX_FRAME];
        assert!(box_rx.recv(&mut buf).is_err(), "a frame after SET_MODE(data)");
    }
}
