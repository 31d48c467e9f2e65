//! ACK record (type 0x05, 12 bytes): the box's answer to one COMMAND record.
//!
//! ```text
//! 0      type = 0x05
//! 1      length = 12
//! 2..6   sequence number of the COMMAND frame
//! 6      index of the record within that frame (0-based)
//! 7      type byte of that record (echo)
//! 8..10  cell id of that record (echo)
//! 10     status (0 ok, 1 unknown cell, 2 bad value, 3 unsupported)
//! 11     reserved (0)
//! ```
use super::{ACK_LEN, RecordType, check_cell, emit_head, get16, get32, need, put16, put32};
use crate::Result;

/// Outcome of one command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum AckStatus {
    /// 0: applied.
    #[default]
    Ok,
    /// 1: no such cell on this box.
    UnknownCell,
    /// 2: a value is out of range (rate, modality, channel).
    BadValue,
    /// 3: the box does not implement this command type.
    Unsupported,
    /// Any other value.
    Unknown(u8),
}

impl From<u8> for AckStatus {
    fn from(b: u8) -> AckStatus {
        match b {
            0 => AckStatus::Ok,
            1 => AckStatus::UnknownCell,
            2 => AckStatus::BadValue,
            3 => AckStatus::Unsupported,
            n => AckStatus::Unknown(n),
        }
    }
}

impl From<AckStatus> for u8 {
    fn from(s: AckStatus) -> u8 {
        match s {
            AckStatus::Ok => 0,
            AckStatus::UnknownCell => 1,
            AckStatus::BadValue => 2,
            AckStatus::Unsupported => 3,
            AckStatus::Unknown(n) => n,
        }
    }
}

/// Acknowledgement of one COMMAND record (SPEC.md 4.5).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct Ack {
    /// Sequence number of the acknowledged COMMAND frame.
    pub sequence: u32,
    /// Index of the record in that frame.
    pub index: u8,
    /// Type byte of the acknowledged record.
    pub command: u8,
    /// Cell id of the acknowledged record.
    pub cell: u16,
    /// Outcome.
    pub status: AckStatus,
}

impl Ack {
    /// Parse an ACK record (type byte not checked; at least 12 bytes).
    pub fn parse(rec: &[u8]) -> Result<Ack> {
        need(rec, ACK_LEN)?;
        Ok(Ack {
            sequence: get32(rec, 2),
            index: rec[6],
            command: rec[7],
            cell: get16(rec, 8) & 0x3FFF,
            status: AckStatus::from(rec[10]),
        })
    }

    /// Record length on the wire: 12.
    pub const fn buffer_len(&self) -> usize {
        ACK_LEN
    }

    /// Write the ACK record at the start of `buf`.
    pub fn emit(&self, buf: &mut [u8]) -> Result<usize> {
        check_cell(self.cell)?;
        let out = emit_head(buf, RecordType::Ack, ACK_LEN)?;
        put32(out, 2, self.sequence);
        out[6] = self.index;
        out[7] = self.command;
        put16(out, 8, self.cell);
        out[10] = self.status.into();
        out[11] = 0;
        Ok(ACK_LEN)
    }
}
