//! Counters a controller keeps for the daemon's status report.

/// Status counters of a data- or event-mode controller.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct TorqueStats {
    /// Cells in the table.
    pub cells: usize,
    /// Cells with F_z,i > 0.
    pub active_cells: usize,
    /// |K|: links (last active joints k) carrying at least one active cell.
    pub active_joints: usize,
    /// k_max: the highest active joint (0 when none).
    pub k_max: usize,
    /// Data mode: samples applied (Alg. 3).
    pub samples: u64,
    /// Event mode: events whose F_z change reached F_z,e,th, or that turned the cell on or off,
    /// and updated tau (Alg. 5 l. 16-36). Whole cell states (keyframes, seeds) are not counted.
    pub events_applied: u64,
    /// Event mode: events below F_z,e,th that neither turned the cell on nor off (Alg. 5 l. 13-14).
    pub events_ignored: u64,
    /// Samples or events with an index out of range, and updates with a non-finite q.
    pub rejected: u64,
    /// Calls of `update(q)`.
    pub updates: u64,
    /// Event mode: updates in which q moved by more than q_e,th (Alg. 6 l. 3); data mode: 0.
    pub joint_events: u64,
}
