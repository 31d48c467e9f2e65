//! Records: a 2-byte head (type, total length in bytes) and a type-specific body (SPEC.md section 4).
//!
//! A v1 receiver walks records by their length byte, so it can skip record types it does not know
//! ([`Record::Unknown`], to be counted) and ignore bytes a later version appends to a known record.

mod ack;
mod command;
mod data;
mod event;
mod keyframe;
mod status;

pub use ack::{Ack, AckStatus};
pub use command::{ALL_CHANNELS, Command};
pub use data::CellSample;
pub use event::{Event, EventMask, Modality};
pub use keyframe::{KeyframeEntry, Mode};
pub use status::{Health, Status};

use crate::{Error, Result};

pub(crate) const DATA_LEN: usize = 16;
pub(crate) const EVENT_LEN: usize = 10;
pub(crate) const STATUS_LEN: usize = 26;
pub(crate) const KEYFRAME_LEN: usize = 22;
pub(crate) const ACK_LEN: usize = 12;
pub(crate) const SET_MODE_LEN: usize = 6;
pub(crate) const SET_THRESHOLD_LEN: usize = 8;
pub(crate) const SET_RATE_LEN: usize = 6;
pub(crate) const SET_LED_LEN: usize = 7;
pub(crate) const REQUEST_KEYFRAME_LEN: usize = 4;

/// Record type byte (byte 0 of every record).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum RecordType {
    /// 0x01, box -> PC: one cell sample (data mode).
    Data,
    /// 0x02, box -> PC: one send-on-delta event (event mode).
    Event,
    /// 0x03, box -> PC: heartbeat / box status.
    Status,
    /// 0x04, box -> PC: one cell of a keyframe snapshot.
    Keyframe,
    /// 0x05, box -> PC: acknowledgement of one COMMAND record.
    Ack,
    /// 0x10, PC -> box: per-cell data/event mode and event mask.
    SetMode,
    /// 0x11, PC -> box: per-cell, per-channel send-on-delta threshold.
    SetThreshold,
    /// 0x12, PC -> box: per-cell sample rate.
    SetRate,
    /// 0x13, PC -> box: per-cell LED colour.
    SetLed,
    /// 0x14, PC -> box: keyframe request.
    RequestKeyframe,
    /// Any other type byte: skipped by its length and counted.
    Unknown(u8),
}

impl From<u8> for RecordType {
    fn from(b: u8) -> RecordType {
        match b {
            0x01 => RecordType::Data,
            0x02 => RecordType::Event,
            0x03 => RecordType::Status,
            0x04 => RecordType::Keyframe,
            0x05 => RecordType::Ack,
            0x10 => RecordType::SetMode,
            0x11 => RecordType::SetThreshold,
            0x12 => RecordType::SetRate,
            0x13 => RecordType::SetLed,
            0x14 => RecordType::RequestKeyframe,
            n => RecordType::Unknown(n),
        }
    }
}

impl From<RecordType> for u8 {
    fn from(t: RecordType) -> u8 {
        match t {
            RecordType::Data => 0x01,
            RecordType::Event => 0x02,
            RecordType::Status => 0x03,
            RecordType::Keyframe => 0x04,
            RecordType::Ack => 0x05,
            RecordType::SetMode => 0x10,
            RecordType::SetThreshold => 0x11,
            RecordType::SetRate => 0x12,
            RecordType::SetLed => 0x13,
            RecordType::RequestKeyframe => 0x14,
            RecordType::Unknown(n) => n,
        }
    }
}

/// v1 length of a record type (2 for unknown types: the head alone).
pub const fn record_len(kind: u8) -> usize {
    MIN_LEN[kind as usize] as usize
}

static MIN_LEN: [u8; 256] = {
    let mut t = [2u8; 256];
    t[0x01] = DATA_LEN as u8;
    t[0x02] = EVENT_LEN as u8;
    t[0x03] = STATUS_LEN as u8;
    t[0x04] = KEYFRAME_LEN as u8;
    t[0x05] = ACK_LEN as u8;
    t[0x10] = SET_MODE_LEN as u8;
    t[0x11] = SET_THRESHOLD_LEN as u8;
    t[0x12] = SET_RATE_LEN as u8;
    t[0x13] = SET_LED_LEN as u8;
    t[0x14] = REQUEST_KEYFRAME_LEN as u8;
    t
};

#[inline(always)]
pub(crate) fn min_len(kind: u8) -> u8 {
    MIN_LEN[kind as usize]
}

/// One decoded record: a small `Copy` value (at most 32 bytes) for a bounded SPSC queue.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Record {
    /// DATA: one cell sample.
    Data(CellSample),
    /// EVENT: one send-on-delta event.
    Event(Event),
    /// STATUS: heartbeat with box health and counters.
    Status(Status),
    /// KEYFRAME: one cell of a snapshot.
    Keyframe(KeyframeEntry),
    /// ACK: acknowledgement of one COMMAND record.
    Ack(Ack),
    /// A COMMAND record (PC -> box).
    Command(Command),
    /// A record type this version does not know, skipped by its length.
    Unknown {
        /// Type byte.
        kind: u8,
        /// Length byte (whole record).
        len: u8,
    },
}

const _: () = assert!(core::mem::size_of::<Record>() <= 32);

impl Record {
    /// Parse one record from `bytes`, which starts at its type byte. Uses `bytes[1]` bytes (the
    /// length byte); a known type with more bytes than its v1 length has the extra ignored.
    #[inline]
    pub fn parse(bytes: &[u8]) -> Result<Record> {
        let (kind, len) = match bytes {
            [k, l, ..] => (*k, *l),
            _ => return Err(Error::Truncated),
        };
        if len < min_len(kind) {
            return Err(Error::BadRecordLength { kind, len });
        }
        let rec = bytes.get(..usize::from(len)).ok_or(Error::Truncated)?;
        Record::parse_sized(kind, rec)
    }

    /// Parse a record whose length has been checked against its type (`rec.len() >= min_len(kind)`).
    #[inline(always)]
    fn parse_sized(kind: u8, rec: &[u8]) -> Result<Record> {
        Ok(match kind {
            0x01 => match rec.first_chunk::<DATA_LEN>() {
                Some(r) => Record::Data(CellSample::from_record(r)),
                None => return Err(too_short(rec)),
            },
            0x02 => match rec.first_chunk::<EVENT_LEN>() {
                Some(r) => Record::Event(Event::from_record(r)),
                None => return Err(too_short(rec)),
            },
            _ => return Record::parse_rare(kind, rec),
        })
    }

    /// The record types that come at most a few times per frame, kept out of line so that the
    /// DATA/EVENT path stays small enough to inline into the caller's loop.
    #[inline(never)]
    fn parse_rare(kind: u8, rec: &[u8]) -> Result<Record> {
        Ok(match kind {
            0x03 => Record::Status(Status::parse(rec)?),
            0x04 => Record::Keyframe(KeyframeEntry::parse(rec)?),
            0x05 => Record::Ack(Ack::parse(rec)?),
            0x10..=0x14 => Record::Command(Command::parse(rec)?),
            kind => Record::Unknown { kind, len: rec.len() as u8 },
        })
    }

    /// Type of this record.
    pub fn kind(&self) -> RecordType {
        match self {
            Record::Data(_) => RecordType::Data,
            Record::Event(_) => RecordType::Event,
            Record::Status(_) => RecordType::Status,
            Record::Keyframe(_) => RecordType::Keyframe,
            Record::Ack(_) => RecordType::Ack,
            Record::Command(c) => c.kind(),
            Record::Unknown { kind, .. } => RecordType::Unknown(*kind),
        }
    }

    /// Bytes this record takes on the wire.
    pub fn buffer_len(&self) -> usize {
        match self {
            Record::Data(r) => r.buffer_len(),
            Record::Event(r) => r.buffer_len(),
            Record::Status(r) => r.buffer_len(),
            Record::Keyframe(r) => r.buffer_len(),
            Record::Ack(r) => r.buffer_len(),
            Record::Command(r) => r.buffer_len(),
            Record::Unknown { len, .. } => usize::from(*len),
        }
    }

    /// Write the record at the start of `buf`; returns the bytes written. An `Unknown` record is
    /// written as its head followed by zero bytes (tests and fuzzing use that).
    pub fn emit(&self, buf: &mut [u8]) -> Result<usize> {
        match self {
            Record::Data(r) => r.emit(buf),
            Record::Event(r) => r.emit(buf),
            Record::Status(r) => r.emit(buf),
            Record::Keyframe(r) => r.emit(buf),
            Record::Ack(r) => r.emit(buf),
            Record::Command(r) => r.emit(buf),
            Record::Unknown { kind, len } => {
                let n = usize::from(*len);
                if n < usize::from(min_len(*kind)) || !matches!(RecordType::from(*kind), RecordType::Unknown(_)) {
                    return Err(Error::Value);
                }
                let out = buf.get_mut(..n).ok_or(Error::Exhausted)?;
                out.fill(0);
                out[0] = *kind;
                out[1] = *len;
                Ok(n)
            }
        }
    }
}

/// Allocation-free iterator over the records of a frame.
///
/// On a frame that passed [`crate::Frame::check_len`] it yields exactly `record_count` records.
/// On an unchecked buffer it stops at the first record that does not fit (it never panics).
/// On a hot path prefer [`Records::fill`], which builds each value in the caller's slot: about 4x
/// faster than copying the value the iterator returns (docs/bench/protocol.md).
#[derive(Debug, Clone)]
pub struct Records<'a> {
    rest: &'a [u8],
    remaining: u16,
}

impl<'a> Records<'a> {
    pub(crate) fn new(rest: &'a [u8], count: u16) -> Records<'a> {
        Records { rest, remaining: count }
    }
    /// Records not yet yielded.
    pub fn remaining(&self) -> u16 {
        self.remaining
    }
}

impl Records<'_> {
    #[cold]
    fn stop(&mut self) -> Option<Record> {
        self.remaining = 0;
        None
    }

    /// Decode the next records straight into `out` (for instance the free slots of an SPSC ring);
    /// returns how many were written. Same records as the iterator, but each value is built in its
    /// slot instead of being returned and copied, which is several times faster for DATA records.
    pub fn fill(&mut self, out: &mut [Record]) -> usize {
        let mut n = 0;
        for slot in out.iter_mut() {
            if !self.next_into(slot) {
                break;
            }
            n += 1;
        }
        n
    }

    /// Like [`fill`](Self::fill), but only records for which `keep` is true take a slot of `out`:
    /// the others are decoded, shown to `keep` and passed over (the slot is reused). A receiver
    /// sizes `out` for the records it uses and keeps every record of a frame however many short
    /// unknown records (2 bytes each, SPEC.md 5) come with them. Returns how many records were
    /// kept, or `None` when more records are kept than `out` holds (the iterator then stands
    /// after the first that did not fit).
    #[inline]
    pub fn fill_kept(&mut self, out: &mut [Record], mut keep: impl FnMut(&Record) -> bool) -> Option<usize> {
        let cap = out.len();
        let mut n = 0;
        let mut spare = Record::Unknown { kind: 0, len: 0 };
        loop {
            let slot = match out.get_mut(n) {
                Some(s) => s,
                None => &mut spare,
            };
            if !self.next_into(slot) {
                return Some(n);
            }
            if keep(slot) {
                if n == cap {
                    return None;
                }
                n += 1;
            }
        }
    }

    #[inline(always)]
    fn next_into(&mut self, slot: &mut Record) -> bool {
        if self.remaining == 0 {
            return false;
        }
        let (kind, len) = match self.rest {
            [k, l, ..] => (*k, *l),
            _ => return self.stop().is_some(),
        };
        if len < min_len(kind) || usize::from(len) > self.rest.len() {
            return self.stop().is_some();
        }
        let (rec, tail) = self.rest.split_at(usize::from(len));
        self.rest = tail;
        self.remaining -= 1;
        // Each arm writes its value into the slot directly.
        match kind {
            0x01 => match rec.first_chunk::<DATA_LEN>() {
                Some(r) => *slot = Record::Data(CellSample::from_record(r)),
                None => return self.stop().is_some(),
            },
            0x02 => match rec.first_chunk::<EVENT_LEN>() {
                Some(r) => *slot = Record::Event(Event::from_record(r)),
                None => return self.stop().is_some(),
            },
            _ => match Record::parse_rare(kind, rec) {
                Ok(r) => *slot = r,
                Err(_) => return self.stop().is_some(),
            },
        }
        true
    }
}

impl Iterator for Records<'_> {
    type Item = Record;

    #[inline(always)]
    fn next(&mut self) -> Option<Record> {
        if self.remaining == 0 {
            return None;
        }
        let (kind, len) = match self.rest {
            [k, l, ..] => (*k, *l),
            _ => return self.stop(),
        };
        if len < min_len(kind) || usize::from(len) > self.rest.len() {
            return self.stop();
        }
        let (rec, tail) = self.rest.split_at(usize::from(len));
        self.rest = tail;
        self.remaining -= 1;
        // rec.len() >= the v1 length of `kind`, so the per-type parse cannot fail.
        match Record::parse_sized(kind, rec) {
            Ok(r) => Some(r),
            Err(_) => self.stop(),
        }
    }

    fn size_hint(&self) -> (usize, Option<usize>) {
        (0, Some(usize::from(self.remaining)))
    }
}

// Small big-endian helpers shared by the record modules. Callers pass slices whose length they
// have checked, so indexing is in bounds.
#[inline(always)]
pub(crate) fn get16(b: &[u8], at: usize) -> u16 {
    u16::from_be_bytes([b[at], b[at + 1]])
}
#[inline(always)]
pub(crate) fn get32(b: &[u8], at: usize) -> u32 {
    u32::from_be_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}
#[inline(always)]
pub(crate) fn put16(b: &mut [u8], at: usize, v: u16) {
    b[at..at + 2].copy_from_slice(&v.to_be_bytes());
}
#[inline(always)]
pub(crate) fn put32(b: &mut [u8], at: usize, v: u32) {
    b[at..at + 4].copy_from_slice(&v.to_be_bytes());
}

/// Take the first `len` bytes of `buf` for emitting, write the head, return the slice.
pub(crate) fn emit_head(buf: &mut [u8], kind: RecordType, len: usize) -> Result<&mut [u8]> {
    let out = buf.get_mut(..len).ok_or(Error::Exhausted)?;
    out[0] = kind.into();
    out[1] = len as u8;
    Ok(out)
}

/// Check a record slice has at least `len` bytes.
#[inline(always)]
pub(crate) fn need(rec: &[u8], len: usize) -> Result<()> {
    if rec.len() < len { Err(too_short(rec)) } else { Ok(()) }
}

/// The error for a record slice shorter than its type needs.
#[cold]
pub(crate) fn too_short(rec: &[u8]) -> Error {
    match rec {
        [k, l, ..] => Error::BadRecordLength { kind: *k, len: *l },
        _ => Error::Truncated,
    }
}

/// Cell ids are 14 bits; emit refuses bigger values.
#[inline(always)]
pub(crate) fn check_cell(cell: u16) -> Result<()> {
    if cell > crate::ALL_CELLS { Err(Error::Value) } else { Ok(()) }
}
