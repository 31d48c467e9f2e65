//! The skin box: skin-sim's core stepped on a 1 ms real-time grid (as in touch_latency.rs), its
//! commands answered, and every frame it sends passed through the link fault in force: none,
//! silent (nothing sent, commands unanswered: a cable pulled), heartbeats lost (every frame that
//! carries a STATUS record withheld, SPEC.md 3.2) or a gap storm (each frame's sequence number
//! skips `STORM_SKIP` numbers, SPEC.md 3.3: d - 1 frames counted lost per frame). Each send is
//! stamped with CLOCK_MONOTONIC, the daemon's clock.

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU8, AtomicU32, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use skin_protocol::{Frame, Record};
use skind::config::Config;
use skind::runtime::rt::monotonic_ns;
use skind::skin::SkinMode;
use skind_tools::sim::skinsim::transport::{Peer, Transport};
use skind_tools::sim::skinsim::{Outbox, Scenario, SimOptions, SkinSim};

/// Link faults the sender applies.
pub const NORMAL: u8 = 0;
pub const SILENT: u8 = 1;
pub const NO_HEARTBEATS: u8 = 2;
pub const STORM: u8 = 3;

/// Sequence numbers a storm frame skips past: 19 frames counted lost per frame, inside the
/// 64-frame window (SPEC.md 3.3), so three frames make 57 gaps, above the storm limit of 50.
pub const STORM_SKIP: u32 = 19;

/// The sender's controls and its stamps [CLOCK_MONOTONIC ns; 0: not yet].
#[derive(Default)]
pub struct SenderCtl {
    pub fault: AtomicU8,
    pub stop: AtomicBool,
    /// Storm frames still to send; the fault returns to NORMAL after the last.
    pub storm_frames: AtomicU32,
    /// Gaps that make a storm (the supervisor's limit).
    pub storm_limit: AtomicU64,
    pub last_frame_ns: AtomicU64,
    pub last_heartbeat_ns: AtomicU64,
    /// The storm frame with which the frames counted lost reached `storm_limit`.
    pub storm_trip_ns: AtomicU64,
    /// The first frame sent in order after the storm.
    pub storm_end_ns: AtomicU64,
    pub frames_sent: AtomicU64,
    pub frames_withheld: AtomicU64,
    /// The step that brought the touch (the scenario's press), sent.
    pub pressed_ns: AtomicU64,
}

/// A fixed touch: far until `press_s` (s on the sender's clock), then 10 mm into the forearm
/// (touch_latency.rs's sphere) for good; the arm fixed at paper-push's q, so the skin keeps
/// pressing however the arm moves and the daemon keeps commanding a velocity.
pub fn held_touch(press_s: f64) -> Scenario {
    let (far, pressed) = (0.163, 0.101);
    let mut s = String::from(
        "name = \"held touch\"\nduration_s = 1000.0\n[robot]\nq = [0.0, -1.5708, 1.5708, -1.5708, -1.5708, 0.0]\n\
         [[object]]\nname = \"hand\"\nshape = \"sphere\"\nradius = 0.05\nanchor_link = 3\nstiffness = 1000.0\n",
    );
    for (t, z) in [(0.0, far), (press_s, far), (press_s + 0.001, pressed), (1000.0, pressed)] {
        s += &format!("[[object.waypoint]]\nt = {t:.3}\np = [0.0825, 0.0, {z}]\n");
    }
    Scenario::parse(&s).expect("the held-touch scenario")
}

fn carries_status(frame: &[u8]) -> bool {
    skin_protocol::decode(frame).is_ok_and(|(_, records)| records.into_iter().any(|r| matches!(r, Record::Status(_))))
}

struct Link {
    ctl: Arc<SenderCtl>,
    transport: Transport,
    /// Added to every frame's sequence number: the numbers a storm skipped.
    offset: u32,
    lost_in_storm: u64,
    buf: Vec<u8>,
}

impl Link {
    /// Sends one box frame (to `peer` when it answers a command) through the fault in force.
    fn emit(&mut self, box_id: u16, frame: &[u8], peer: Option<Peer>) {
        let fault = self.ctl.fault.load(Ordering::Relaxed);
        let status = carries_status(frame);
        if fault == SILENT || (fault == NO_HEARTBEATS && status) {
            self.ctl.frames_withheld.fetch_add(1, Ordering::Relaxed);
            return;
        }
        let mut trip = false;
        if fault == STORM {
            self.offset = self.offset.wrapping_add(STORM_SKIP);
            self.lost_in_storm += u64::from(STORM_SKIP);
            trip = self.lost_in_storm >= self.ctl.storm_limit.load(Ordering::Relaxed)
                && self.ctl.storm_trip_ns.load(Ordering::Relaxed) == 0;
            if self.ctl.storm_frames.fetch_sub(1, Ordering::Relaxed) <= 1 {
                self.ctl.fault.store(NORMAL, Ordering::Relaxed);
            }
        }
        self.buf.clear();
        self.buf.extend_from_slice(frame);
        if self.offset != 0
            && let Ok(mut f) = Frame::new_checked(&mut self.buf[..])
        {
            let seq = f.sequence().wrapping_add(self.offset);
            f.set_sequence(seq);
        }
        let now = monotonic_ns();
        if trip {
            self.ctl.storm_trip_ns.store(now, Ordering::Relaxed);
        }
        if fault == NORMAL && self.lost_in_storm > 0 && self.ctl.storm_end_ns.load(Ordering::Relaxed) == 0 {
            self.ctl.storm_end_ns.store(now, Ordering::Relaxed);
        }
        self.ctl.last_frame_ns.store(now, Ordering::Relaxed);
        if status {
            self.ctl.last_heartbeat_ns.store(now, Ordering::Relaxed);
        }
        let sent = match peer {
            Some(p) => self.transport.send_to(box_id, &self.buf, p),
            None => self.transport.send(box_id, &self.buf),
        };
        if sent.is_ok() {
            self.ctl.frames_sent.fetch_add(1, Ordering::Relaxed);
        }
    }
}

/// Starts the box for `config`'s box 1 (its `command` address bound here), sending to `dest`.
pub fn spawn(
    config: &Config,
    mode: SkinMode,
    dest: SocketAddr,
    press_s: f64,
) -> (Arc<SenderCtl>, std::thread::JoinHandle<()>) {
    let scenario = held_touch(press_s);
    let press_step = (press_s * 1e3).ceil() as u64 + 1;
    let ctl = Arc::new(SenderCtl::default());
    let transport = Transport::udp(&config.skin().boxes, Some(dest)).expect("the box's socket");
    let mut sim =
        SkinSim::new(config, scenario, SimOptions { mode: Some(mode), ..SimOptions::default() }).expect("skin-sim");
    let mut link = Link { ctl: ctl.clone(), transport, offset: 0, lost_in_storm: 0, buf: Vec::with_capacity(2048) };
    let handle = std::thread::Builder::new()
        .name("skin-box".into())
        .spawn(move || {
            let mut out = Outbox::new();
            let mut rx = vec![0u8; 2048];
            let start = Instant::now();
            let mut k: u64 = 0;
            while !link.ctl.stop.load(Ordering::Relaxed) {
                let due = start + Duration::from_millis(k);
                if let Some(d) = due.checked_duration_since(Instant::now()) {
                    std::thread::sleep(d);
                }
                let t_ns = k * 1_000_000;
                while let Ok(Some((n, peer, recv))) = link.transport.recv(&mut rx) {
                    if link.ctl.fault.load(Ordering::Relaxed) == SILENT {
                        continue; // the cable is pulled both ways
                    }
                    out.clear();
                    let _ = sim.handle_command_on(t_ns, &rx[..n], recv, &mut out);
                    for (b, f) in out.iter() {
                        link.emit(b, f, Some(peer));
                    }
                }
                out.clear();
                sim.step_scripted(t_ns, &mut out);
                for (b, f) in out.iter() {
                    link.emit(b, f, None);
                }
                if k == press_step {
                    link.ctl.pressed_ns.store(monotonic_ns(), Ordering::Relaxed);
                }
                k += 1;
            }
        })
        .expect("the box's thread");
    (ctl, handle)
}

/// A flood from a foreign source: valid-looking frames of box 1 (a heartbeat each) from
/// `source` to the box's port, as fast as one thread sends, until `until_ns`. Returns the number
/// sent.
pub fn flood(source: &str, dest: SocketAddr, until_ns: u64) -> u64 {
    use skin_protocol::{FrameHeader, FrameWriter, MAX_FRAME, Status};
    let socket = std::net::UdpSocket::bind((source, 0)).expect("the flood's source address");
    let mut buf = [0u8; MAX_FRAME];
    let header = FrameHeader { box_id: 1, sequence: 7, ..Default::default() };
    let mut w = FrameWriter::new(&mut buf, header).expect("header");
    w.push(&Record::Status(Status::default())).expect("a STATUS record");
    let frame = w.finish().to_vec();
    let mut sent = 0u64;
    while monotonic_ns() < until_ns {
        for _ in 0..64 {
            if socket.send_to(&frame, dest).is_ok() {
                sent += 1;
            }
        }
    }
    sent
}
