//! COMMAND frames to the interface boxes (SPEC.md: PC -> box, each acknowledged).
//!
//! The daemon sends SET_MODE, after the config's SET_RATE and SET_THRESHOLDs in the same frame
//! ([`BoxSetup`]), to every box at start, on a mode switch and whenever a box streams in another
//! mode (it rebooted, or missed the command: docs/runtime.md, "Box mode"), and REQUEST_KEYFRAME
//! whenever an event-mode box may have lost frames (docs/runtime.md, "Lost events"). A command is retransmitted every 100 ms until the box ACKs
//! its frame sequence, at most 3 times (SPEC.md's retransmission rule); an unacknowledged
//! command is logged, never fatal.

use std::net::SocketAddr;
use std::os::fd::AsRawFd;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU16, AtomicU32, AtomicU64, Ordering};
use std::time::Duration;

use skin_protocol::{ALL_CELLS, ALL_CHANNELS, Command, Flags, FrameHeader, MAX_FRAME, Modality, Mode, Record};

use crate::config::{BoxEntry, SkinConfig, SkinMode, Transport};
use crate::pipeline::EVENT_MODALITIES;
use socket2::Socket;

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
    pub fn from_config(skin: &SkinConfig) -> Self {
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

/// Sends COMMAND frames to one box.
pub struct BoxCommander {
    box_id: u16,
    link: Link,
    rate_hz: u16,
    /// The send-on-delta thresholds of [`BoxSetup`] (the control socket may change them).
    delta_force: AtomicU16,
    delta_proximity: AtomicU16,
    sequence: AtomicU32,
    /// Newest ACKed sequence (written by the ingress).
    pub acked: Arc<AtomicU64>,
    /// The box was last commanded into event mode (lost frames then lose skin state).
    event_mode: AtomicBool,
    /// When that mode was last commanded [ns, monotonic].
    commanded_ns: AtomicU64,
}

impl BoxCommander {
    /// `socket` is a handle on the box's ingress socket (UDP or AF_PACKET), so that ACKs come
    /// back to the ingress.
    pub fn new(b: &BoxEntry, setup: BoxSetup, socket: Socket) -> std::io::Result<Self> {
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
            acked: Arc::new(AtomicU64::new(0)),
            event_mode: AtomicBool::new(false),
            commanded_ns: AtomicU64::new(0),
        })
    }

    /// Sends one frame with `commands`; returns its sequence number.
    pub fn send(&self, commands: &[Command]) -> std::io::Result<u32> {
        let sequence = self.sequence.fetch_add(1, Ordering::Relaxed);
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
            Link::Udp { socket, to } => socket.send_to(&buf[..n], &(*to).into()).map(|_| sequence),
            Link::Ethernet { socket, ifindex, dst, src } => {
                send_ethernet(socket.as_raw_fd(), *ifindex, *dst, *src, SKIN_ETHERTYPE, &buf[..n]).map(|_| sequence)
            }
            Link::None => Ok(sequence),
        }
    }

    pub fn has_link(&self) -> bool {
        !matches!(self.link, Link::None)
    }

    /// Sends and retransmits until ACKed (every 100 ms, 3 tries). `Ok(true)` when acknowledged.
    pub async fn send_acked(&self, commands: &[Command]) -> std::io::Result<bool> {
        if !self.has_link() {
            return Ok(false);
        }
        for _ in 0..3 {
            let seq = self.send(commands)?;
            for _ in 0..10 {
                tokio::time::sleep(Duration::from_millis(10)).await;
                if self.acked.load(Ordering::Relaxed) >= u64::from(seq) {
                    return Ok(true);
                }
            }
        }
        Ok(false)
    }

    /// SET_MODE for all cells of the box, with the rate and thresholds ([`BoxSetup::commands`]),
    /// acknowledged.
    pub async fn set_mode(&self, mode: SkinMode) -> std::io::Result<bool> {
        self.mark_mode(mode);
        self.send_acked(&self.setup().commands(mode)).await
    }

    /// The same into the mode last commanded, once, without waiting for the ACK: for a box seen
    /// streaming in another mode or restarted (the ingress sends it again while the box keeps
    /// doing so).
    pub fn resend_mode(&self) {
        if let Err(e) = self.send(&self.setup().commands(self.commanded_mode())) {
            tracing::warn!(box_id = self.box_id, "SET_MODE not sent: {e}");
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
            tracing::warn!(box_id = self.box_id, "keyframe request not sent: {e}");
        }
    }
}

/// The MAC address of a network interface (from sysfs).
fn interface_mac(iface: &str) -> Option<MacAddr> {
    let text = std::fs::read_to_string(format!("/sys/class/net/{iface}/address")).ok()?;
    parse_mac(text.trim()).ok()
}
