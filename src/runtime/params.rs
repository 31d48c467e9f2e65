//! The runtime's parameters: the control thread, the queues, supervision times and resting.
//! Plain values; `config` reads them from `[runtime]` and validates them.

use crate::pipeline::supervisor::Recovery;

/// Smallest queue capacity (items per box) the config accepts: four whole frames of the most
/// records one can give, each with its `Frame` marker. A frame is queued whole or not at all
/// (`runtime::queue`, `pipeline::accept`), so a queue smaller than one frame would drop
/// every full frame even when empty; four leave room for a data-mode tick of a full box (253
/// cells: 3 frames, SPEC.md 3.2) while the control thread has not drained the previous one.
pub const MIN_QUEUE_CAPACITY: usize = 4 * (skin_protocol::EVENTS_PER_ETHERNET_FRAME + 1);

/// Largest queue capacity: 2^20 items (about 40 MiB per box, 16 s of a 253-cell box in data mode
/// at 250 Hz). More is a typo, not a queue, and would be allocated at start.
pub const MAX_QUEUE_CAPACITY: usize = 1 << 20;

/// The control thread and supervision.
#[derive(Debug, Clone, PartialEq)]
pub struct RuntimeParams {
    /// Control period [us] (2000 = 500 Hz).
    pub period_us: u64,
    /// CPU core the control thread is pinned to.
    pub core: Option<usize>,
    /// SCHED_FIFO priority of the control thread (1..=99).
    pub rt_priority: i32,
    /// SCHED_FIFO priority of the RTDE link thread, below `rt_priority`; 0: SCHED_OTHER. The link
    /// thread shares the control thread's `core`.
    pub link_priority: i32,
    /// Capacity of the ingress -> control record queue, per box.
    pub queue_capacity: usize,
    /// Data mode: no frame from one of the boxes for this long is a fault [ms].
    pub skin_silence_ms: u64,
    /// Event mode: no heartbeat from one of the boxes for this long is a fault [ms].
    pub heartbeat_timeout_ms: u64,
    /// Deceleration of the ramp to zero on a fault [rad/s^2], in (0, 40] (speedj's limit).
    pub fault_deceleration: f64,
    pub recovery: Recovery,
    /// Event mode: while no cell is active and the arm is at rest, the control loop ticks only
    /// every this many ms (supervision), and skin events wake it at once; 0 never rests [ms].
    pub rest_period_ms: u64,
    /// Quiet time before resting: no active cell and |qd_cmd|, |qd_v| <= `rest_velocity` for
    /// this long [ms].
    pub rest_after_ms: u64,
    /// Largest joint velocity (commanded and virtual) counted as "at rest" [rad/s].
    pub rest_velocity: f64,
    /// Control socket path; `None`: `$RUNTIME_DIRECTORY/skind.sock`.
    pub control_socket: Option<String>,
}

impl Default for RuntimeParams {
    /// The `[runtime]` defaults.
    fn default() -> Self {
        Self {
            period_us: 2000,
            core: None,
            rt_priority: 80,
            link_priority: 70,
            queue_capacity: 65536,
            skin_silence_ms: 100,
            heartbeat_timeout_ms: 500,
            fault_deceleration: 3.0,
            recovery: Recovery::Auto,
            rest_period_ms: 200,
            rest_after_ms: 50,
            rest_velocity: 5e-4,
            control_socket: None,
        }
    }
}
