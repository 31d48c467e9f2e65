//! What flows into the pipeline: skin items from the ingress queue, and the robot's state.

use skin_protocol::Record;

use crate::model::DOF;

/// One item of the ingress -> control queue. A frame's records follow its `Frame` item, so the
/// pipeline knows each record's arrival time and box without carrying them per record.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SkinInput {
    /// A frame from a configured box passed the source check and decoded.
    Frame {
        box_id: u16,
        /// Arrival on the PC's monotonic clock [ns].
        arrival_ns: u64,
        /// Frame numbers skipped before this one (sequence gap), 0 when in order.
        gaps: u32,
        /// The frame's place in the box's sending order (`pipeline::accept::sequence`): larger is newer.
        /// A late frame's records set only what no newer frame set (`SkinState`).
        order: u64,
    },
    /// A record of the preceding frame (DATA, EVENT, STATUS or KEYFRAME; the ingress handles
    /// ACKs and counts unknown records itself).
    Record(Record),
}

/// The robot's state as the control thread needs it (from RTDE, or a simulator).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotInput {
    /// When it was received, PC monotonic clock [ns].
    pub stamp_ns: u64,
    pub q: [f64; DOF],
    pub qd: [f64; DOF],
    /// Safety mode NORMAL (or REDUCED, which still moves).
    pub safety_normal: bool,
    /// The robot program runs.
    pub program_playing: bool,
}

impl RobotInput {
    pub fn is_finite(&self) -> bool {
        self.q.iter().chain(&self.qd).all(|v| v.is_finite())
    }
}

/// Everything one tick needs besides the queue.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickInput {
    pub now_ns: u64,
    /// Newest robot state, if any has arrived.
    pub robot: Option<RobotInput>,
    pub rtde_connected: bool,
    /// Overruns so far (cumulative, from the loop).
    pub overruns: u64,
}

/// What one tick commands.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickOutput {
    /// Joint velocities for speedj [rad/s].
    pub qd_cmd: [f64; DOF],
    /// The robot program should run `stopj` and end (controlled stop finished).
    pub stop_program: bool,
    /// Skin torque of this tick (diagnostics, Fig. 7).
    pub tau_skin: [f64; DOF],
    /// Fused torque of eq. 16 (diagnostics).
    pub tau_sum: [f64; DOF],
    /// The pipeline rests (event mode, no active cell, arm at rest): the command is exactly zero
    /// and the caller may tick only every `rest_period_ms`, waking at once on new skin records.
    pub resting: bool,
}
