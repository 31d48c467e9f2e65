//! The packet-replay harness: a stream of timed inputs (skin frames as they arrived on the wire,
//! robot states as they arrived from RTDE) replayed through the sans-IO [`Pipeline`] on a
//! virtual clock, ticking at the configured period. The output is the command stream (per tick
//! qd_cmd, the stop flag, tau_skin). Nothing here reads a clock or opens a socket, so the same
//! input gives a byte-identical command stream ([`CommandStream::to_bytes`]).
//!
//! - [`Recording`], [`Timed`]: the input stream;
//! - [`Replayer`]: decodes frames as the daemon's ingress does and ticks the pipeline;
//! - closed-loop runs on virtual time (skin-sim's core + a simulated arm that follows speedj as
//!   the UR does), recording their input and command streams, are skind-tools' `sim::generate`,
//!   beside the simulators;
//! - [`pcap`]: tcpdump captures of skin traffic (read, write, paced replay into a socket).
//!
//! See docs/replay.md.

pub mod pcap;
mod replayer;

pub use replayer::{ReplayCounters, Replayer};

use crate::model::DOF;
use crate::pipeline::RobotInput;

/// One input with its arrival time on the PC's monotonic clock [ns].
#[derive(Debug, Clone, PartialEq)]
pub enum Timed {
    /// A skin-protocol frame (UDP payload) from a configured source (the header names the box).
    Skin { arrival_ns: u64, bytes: Vec<u8> },
    /// A robot state (RTDE output package).
    Robot(RobotInput),
}

impl Timed {
    pub fn arrival_ns(&self) -> u64 {
        match self {
            Timed::Skin { arrival_ns, .. } => *arrival_ns,
            Timed::Robot(r) => r.stamp_ns,
        }
    }
}

/// A recorded or generated input stream, in arrival order (non-decreasing arrival times).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Recording {
    pub items: Vec<Timed>,
}

impl Recording {
    pub fn skin_frames(&self) -> usize {
        self.items.iter().filter(|i| matches!(i, Timed::Skin { .. })).count()
    }
    pub fn robot_states(&self) -> usize {
        self.items.iter().filter(|i| matches!(i, Timed::Robot(_))).count()
    }
}

/// What one tick commanded.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandSample {
    /// Virtual time of the tick [ns].
    pub t_ns: u64,
    pub qd_cmd: [f64; DOF],
    pub stop: bool,
    pub tau_skin: [f64; DOF],
}

/// Bytes per serialised [`CommandSample`].
pub const SAMPLE_BYTES: usize = 8 + DOF * 8 + 1 + DOF * 8;

/// The command stream of a replay, one sample per tick.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CommandStream {
    pub samples: Vec<CommandSample>,
}

impl CommandStream {
    /// Little-endian bytes, every f64 through `to_bits` (so -0.0, NaN payloads and the last ulp
    /// all count): two runs are the same iff these bytes are.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(self.samples.len() * SAMPLE_BYTES);
        for s in &self.samples {
            out.extend_from_slice(&s.t_ns.to_le_bytes());
            for v in &s.qd_cmd {
                out.extend_from_slice(&v.to_bits().to_le_bytes());
            }
            out.push(u8::from(s.stop));
            for v in &s.tau_skin {
                out.extend_from_slice(&v.to_bits().to_le_bytes());
            }
        }
        out
    }

    /// Largest |qd_cmd| over every joint and tick [rad/s].
    pub fn peak_qd(&self) -> f64 {
        self.samples.iter().flat_map(|s| s.qd_cmd.iter()).fold(0.0, |m, v| m.max(v.abs()))
    }

    /// Ticks with a nonzero command.
    pub fn moving_ticks(&self) -> usize {
        self.samples.iter().filter(|s| s.qd_cmd.iter().any(|v| *v != 0.0)).count()
    }

    /// First tick with a nonzero command.
    pub fn first_motion_ns(&self) -> Option<u64> {
        self.samples.iter().find(|s| s.qd_cmd.iter().any(|v| *v != 0.0)).map(|s| s.t_ns)
    }
}

/// Replays `recording` through a fresh pipeline built from `params` in `mode`, ticking every
/// `params.period_us` from `start_ns` for `ticks` ticks.
pub fn replay(
    params: &crate::pipeline::PipelineParams,
    mode: crate::skin::SkinMode,
    recording: &Recording,
    start_ns: u64,
    ticks: u64,
) -> (CommandStream, ReplayCounters) {
    let mut r = Replayer::new(params, mode);
    for item in &recording.items {
        r.push(item.clone());
    }
    let period = params.period_us * 1000;
    let mut out = CommandStream { samples: Vec::with_capacity(ticks as usize) };
    for k in 0..ticks {
        out.samples.push(r.tick(start_ns + k * period));
    }
    (out, r.counters())
}
