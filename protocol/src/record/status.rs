//! STATUS record (type 0x03, 26 bytes): heartbeat with box health, cells online and drop counters.
//!
//! ```text
//! 0       type = 0x03
//! 1       length = 26
//! 2       health flags
//! 3       reserved (0)
//! 4..6    cells online
//! 6..8    cells known (enumerated at start-up)
//! 8..10   data-mode sample rate in Hz (box default)
//! 10..14  uptime in s
//! 14..18  records dropped by the box (queue overflow), total since start
//! 18..22  corrupt or lost cell packets inside the skin network, total since start
//! 22..26  COMMAND records rejected (ACK status != OK), total since start
//! ```
use super::{RecordType, STATUS_LEN, emit_head, get16, get32, need, put16, put32};
use crate::Result;

/// Box health flags (STATUS byte 2). Bits 4..7 reserved.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct Health(pub u8);

impl Health {
    /// All cells online.
    pub const OK: Health = Health(0);
    /// Fewer cells online than known.
    pub const CELLS_MISSING: Health = Health(0x01);
    /// A link in the cell network failed; packets are routed around it.
    pub const LINK_DEGRADED: Health = Health(0x02);
    /// A cell or the box is above its temperature limit.
    pub const OVERTEMP: Health = Health(0x04);
    /// The box dropped records since the previous STATUS.
    pub const OVERFLOW: Health = Health(0x08);
    /// True when every bit of `other` is set.
    pub const fn contains(self, other: Health) -> bool {
        self.0 & other.0 == other.0
    }
}

/// Heartbeat / status of an interface box (SPEC.md 4.3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct Status {
    /// Health flags.
    pub health: Health,
    /// Cells currently delivering.
    pub cells_online: u16,
    /// Cells enumerated at start-up.
    pub cells_known: u16,
    /// Data-mode sample rate in Hz.
    pub sample_rate_hz: u16,
    /// Seconds since the box started.
    pub uptime_s: u32,
    /// Records the box dropped.
    pub dropped_records: u32,
    /// Corrupt or lost packets inside the cell network.
    pub cell_errors: u32,
    /// COMMAND records rejected.
    pub rejected_commands: u32,
}

impl Status {
    /// Parse a STATUS record (type byte not checked; at least 26 bytes).
    pub fn parse(rec: &[u8]) -> Result<Status> {
        need(rec, STATUS_LEN)?;
        Ok(Status {
            health: Health(rec[2]),
            cells_online: get16(rec, 4),
            cells_known: get16(rec, 6),
            sample_rate_hz: get16(rec, 8),
            uptime_s: get32(rec, 10),
            dropped_records: get32(rec, 14),
            cell_errors: get32(rec, 18),
            rejected_commands: get32(rec, 22),
        })
    }

    /// Record length on the wire: 26.
    pub const fn buffer_len(&self) -> usize {
        STATUS_LEN
    }

    /// Write the STATUS record at the start of `buf`.
    pub fn emit(&self, buf: &mut [u8]) -> Result<usize> {
        let out = emit_head(buf, RecordType::Status, STATUS_LEN)?;
        out[2] = self.health.0;
        out[3] = 0;
        put16(out, 4, self.cells_online);
        put16(out, 6, self.cells_known);
        put16(out, 8, self.sample_rate_hz);
        put32(out, 10, self.uptime_s);
        put32(out, 14, self.dropped_records);
        put32(out, 18, self.cell_errors);
        put32(out, 22, self.rejected_commands);
        Ok(STATUS_LEN)
    }
}
