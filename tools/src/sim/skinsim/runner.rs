//! Paces [`SkinSim`] on real time: step k runs at `start + k tick` with virtual time `k tick`, so
//! the frames are the same as in a virtual-time run of the same step grid whatever the scheduling
//! jitter (only COMMAND arrival times depend on the wall clock). Received COMMAND frames are
//! applied before each step; their ACKs go out at once.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use skind::model::DOF;

use super::outbox::Outbox;
use super::sim::SkinSim;
use super::transport::{Peer, Transport};

/// Joint positions written by a live source (RTDE); None until the first value arrives.
pub type SharedQ = Arc<Mutex<Option<[f64; DOF]>>>;

/// Options of a real-time run.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Stop after this long (None: until `stop` is set).
    pub duration: Option<Duration>,
    /// Step period [ns]; None: 1 ms, the period of the fastest rate SET_RATE accepts (cells due
    /// at 4 ms multiples are still sampled exactly then).
    pub tick_ns: Option<u64>,
    /// Live joint positions; None or empty: the scenario's q.
    pub live_q: Option<SharedQ>,
}

/// What a run did.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RunReport {
    pub steps: u64,
    /// Steps that started more than one tick late.
    pub late_steps: u64,
    pub frames_sent: u64,
    /// Skin-protocol bytes sent (UDP payloads / Ethernet payloads).
    pub bytes_sent: u64,
    /// Bytes below the skin protocol (UDP/IP headers or Ethernet header and padding).
    pub overhead_bytes: u64,
    pub send_errors: u64,
    pub commands: u64,
    pub command_errors: u64,
    pub elapsed_s: f64,
    /// Cell samples taken.
    pub samples: u64,
}

/// Run until `stop` is set or the duration has passed.
pub fn run_realtime(sim: &mut SkinSim, transport: &mut Transport, opts: &RunOptions, stop: &AtomicBool) -> RunReport {
    let tick = opts.tick_ns.unwrap_or(1_000_000).max(100_000);
    let mut out = Outbox::new();
    let mut rx = vec![0u8; 2048];
    let mut rep = RunReport::default();
    let start = Instant::now();
    let samples0 = sim.stats().samples;
    for k in 0u64.. {
        if stop.load(Ordering::Relaxed) {
            break;
        }
        let t_ns = k * tick;
        if let Some(d) = opts.duration
            && t_ns > d.as_nanos() as u64
        {
            break;
        }
        let due = start + Duration::from_nanos(t_ns);
        let now = Instant::now();
        if due > now {
            std::thread::sleep(due - now);
        } else if now - due > Duration::from_nanos(tick) {
            rep.late_steps += 1;
        }
        // Commands first, acknowledged at once.
        loop {
            match transport.recv(&mut rx) {
                Ok(Some((n, peer, receiver))) => {
                    out.clear();
                    rep.commands += 1;
                    if sim.handle_command_on(t_ns, &rx[..n], receiver, &mut out).is_err() {
                        rep.command_errors += 1;
                    }
                    send_all(transport, &out, Some(peer), &mut rep);
                }
                Ok(None) => break,
                Err(_) => {
                    rep.command_errors += 1;
                    break;
                }
            }
        }
        let q = opts.live_q.as_ref().and_then(|s| s.lock().ok().and_then(|g| *g));
        out.clear();
        match q {
            Some(q) => sim.step(t_ns, &q, &mut out),
            None => sim.step_scripted(t_ns, &mut out),
        }
        send_all(transport, &out, None, &mut rep);
        rep.steps += 1;
    }
    rep.elapsed_s = start.elapsed().as_secs_f64();
    rep.samples = sim.stats().samples - samples0;
    rep
}

/// Send `out`; frames answering a COMMAND (ACKs, requested keyframes) go to its sender.
fn send_all(transport: &mut Transport, out: &Outbox, reply_to: Option<Peer>, rep: &mut RunReport) {
    for (box_id, f) in out.iter() {
        let sent = match reply_to {
            Some(peer) => transport.send_to(box_id, f, peer),
            None => transport.send(box_id, f),
        };
        match sent {
            Ok(()) => {
                rep.frames_sent += 1;
                rep.bytes_sent += f.len() as u64;
                rep.overhead_bytes += transport.overhead(f.len()) as u64;
            }
            Err(_) => rep.send_errors += 1,
        }
    }
}

/// Figures of a virtual-time run (no sockets): traffic per second of simulated time and the
/// simulator's own speed.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct VirtualReport {
    pub simulated_s: f64,
    pub wall_s: f64,
    pub frames: u64,
    pub bytes: u64,
    /// Bytes including 28 bytes of UDP/IPv4 headers per frame.
    pub ip_bytes: u64,
    pub samples: u64,
    pub event_records: u64,
    /// Per scenario phase: name, simulated seconds, bytes (skin payload), frames.
    pub phases: Vec<(String, f64, u64, u64)>,
}

impl VirtualReport {
    pub fn bytes_per_s(&self) -> f64 {
        self.bytes as f64 / self.simulated_s
    }
    pub fn ip_bytes_per_s(&self) -> f64 {
        self.ip_bytes as f64 / self.simulated_s
    }
    /// Cell samples per wall-clock second.
    pub fn samples_per_wall_s(&self) -> f64 {
        self.samples as f64 / self.wall_s
    }
}

/// Step `sim` as fast as possible through `seconds` of virtual time on its scenario's q.
pub fn run_virtual(sim: &mut SkinSim, seconds: f64, tick_ns: Option<u64>) -> VirtualReport {
    let tick = tick_ns.unwrap_or_else(|| sim.tick_ns());
    let steps = (seconds * 1e9 / tick as f64).round() as u64;
    let mut out = Outbox::new();
    let before = sim.stats();
    let start = Instant::now();
    let mut rep = VirtualReport::default();
    let phases: Vec<(String, f64, f64)> =
        sim.scenario().phases.iter().map(|p| (p.name.clone(), p.start, p.end)).collect();
    rep.phases = phases.iter().map(|(n, a, b)| (n.clone(), (b.min(seconds) - a).max(0.0), 0, 0)).collect();
    for k in 0..steps {
        out.clear();
        let t_ns = k * tick;
        sim.step_scripted(t_ns, &mut out);
        let t = t_ns as f64 * 1e-9;
        let phase = phases.iter().position(|(_, a, b)| t >= *a && t < *b);
        for (_, f) in out.iter() {
            rep.frames += 1;
            rep.bytes += f.len() as u64;
            rep.ip_bytes += f.len() as u64 + 28;
            if let Some(p) = phase {
                rep.phases[p].2 += f.len() as u64;
                rep.phases[p].3 += 1;
            }
        }
    }
    rep.wall_s = start.elapsed().as_secs_f64();
    rep.simulated_s = steps as f64 * tick as f64 * 1e-9;
    let after = sim.stats();
    rep.samples = after.samples - before.samples;
    rep.event_records = after.event_records - before.event_records;
    rep
}
