//! KEYFRAME record (type 0x04, 22 bytes): one cell of a snapshot of every cell's last values.
//!
//! ```text
//! 0       type = 0x04
//! 1       length = 22
//! 2..4    snapshot id (increments per snapshot, wraps)
//! 4..6    cells in this snapshot (records with this snapshot id, over all its frames)
//! 6       the cell's mode (0 data, 1 event)
//! 7       the cell's event mask
//! 8..22   sample body, same layout as DATA bytes 2..16: the last values the cell sent
//! ```
use super::data::SAMPLE_BODY_LEN;
use super::{CellSample, EventMask, KEYFRAME_LEN, RecordType, emit_head, get16, need, put16};
use crate::{Error, Result};

/// Per-cell transmission mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Mode {
    /// 0: clock-driven, one DATA record per sample period.
    #[default]
    Data,
    /// 1: send-on-delta EVENT records.
    Event,
    /// Any other value.
    Unknown(u8),
}

impl From<u8> for Mode {
    fn from(b: u8) -> Mode {
        match b {
            0 => Mode::Data,
            1 => Mode::Event,
            n => Mode::Unknown(n),
        }
    }
}

impl From<Mode> for u8 {
    fn from(m: Mode) -> u8 {
        match m {
            Mode::Data => 0,
            Mode::Event => 1,
            Mode::Unknown(n) => n,
        }
    }
}

/// One cell of a keyframe snapshot (SPEC.md 4.4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct KeyframeEntry {
    /// Snapshot id.
    pub snapshot: u16,
    /// Number of cells in the snapshot.
    pub cells_total: u16,
    /// The cell's mode.
    pub mode: Mode,
    /// The cell's event mask.
    pub event_mask: EventMask,
    /// The cell's last sent values.
    pub sample: CellSample,
}

impl KeyframeEntry {
    /// Parse a KEYFRAME record (type byte not checked; at least 22 bytes).
    pub fn parse(rec: &[u8]) -> Result<KeyframeEntry> {
        need(rec, KEYFRAME_LEN)?;
        let body: &[u8; SAMPLE_BODY_LEN] = rec[8..KEYFRAME_LEN].try_into().map_err(|_| Error::Truncated)?;
        Ok(KeyframeEntry {
            snapshot: get16(rec, 2),
            cells_total: get16(rec, 4),
            mode: Mode::from(rec[6]),
            event_mask: EventMask(rec[7]),
            sample: CellSample::parse_body(body),
        })
    }

    /// Record length on the wire: 22.
    pub const fn buffer_len(&self) -> usize {
        KEYFRAME_LEN
    }

    /// Write the KEYFRAME record at the start of `buf`.
    pub fn emit(&self, buf: &mut [u8]) -> Result<usize> {
        self.sample.check()?;
        let out = emit_head(buf, RecordType::Keyframe, KEYFRAME_LEN)?;
        put16(out, 2, self.snapshot);
        put16(out, 4, self.cells_total);
        out[6] = self.mode.into();
        out[7] = self.event_mask.0;
        self.sample.emit_body(&mut out[8..]);
        Ok(KEYFRAME_LEN)
    }
}
