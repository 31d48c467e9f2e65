//! The frame: a 20-byte header followed by `record_count` records (SPEC.md section 3).
use crate::record::{self, Records};
use crate::{Error, MAGIC, Result, VERSION};

mod field {
    use core::ops::Range;
    pub const MAGIC: Range<usize> = 0..2;
    pub const VERSION: usize = 2;
    pub const FLAGS: usize = 3;
    pub const BOX_ID: Range<usize> = 4..6;
    pub const RECORD_COUNT: Range<usize> = 6..8;
    pub const SEQUENCE: Range<usize> = 8..12;
    pub const TIMESTAMP: Range<usize> = 12..20;
    pub const RECORDS: usize = 20;
}

/// Length of the frame header in bytes.
pub const HEADER_LEN: usize = field::RECORDS;

/// Frame flags (byte 3). Bits not named here are reserved: senders write 0, v1 receivers ignore
/// them and count frames that carry any ([`Flags::unknown_bits`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct Flags(pub u8);

impl Flags {
    /// No flag set.
    pub const NONE: Flags = Flags(0);
    /// The frame goes PC -> box and carries COMMAND records.
    pub const COMMAND: Flags = Flags(0x01);
    /// First frame after the sender (re)started: its sequence restarts here, no gap is counted.
    pub const RESTART: Flags = Flags(0x02);
    /// The box dropped records (queue overflow) since its previous frame.
    pub const OVERFLOW: Flags = Flags(0x04);
    /// All bits defined by version 1.
    pub const KNOWN: u8 = 0x07;

    /// True when every bit of `other` is set.
    pub const fn contains(self, other: Flags) -> bool {
        self.0 & other.0 == other.0
    }
    /// Reserved bits that are set (0 for a v1 sender).
    pub const fn unknown_bits(self) -> u8 {
        self.0 & !Self::KNOWN
    }
    /// Union of two flag sets.
    pub const fn union(self, other: Flags) -> Flags {
        Flags(self.0 | other.0)
    }
}

/// A read/write view over the bytes of a frame.
#[derive(Debug, Clone)]
pub struct Frame<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> Frame<T> {
    /// Wrap a buffer without checks. Getters may then panic on a short buffer; use for emitting.
    pub const fn new_unchecked(buffer: T) -> Frame<T> {
        Frame { buffer }
    }

    /// Wrap a buffer and [`check_len`](Self::check_len) it. Untrusted input always goes through here.
    pub fn new_checked(buffer: T) -> Result<Frame<T>> {
        let frame = Self::new_unchecked(buffer);
        frame.check_len()?;
        Ok(frame)
    }

    /// Check that the header is complete and that `record_count` records follow, each with a
    /// length byte of at least 2 (and at least its v1 length for known types) that stays inside the
    /// buffer. Bytes after the last record are padding and ignored. After this passes no getter and
    /// no iteration over [`records`](Self::records) can panic.
    pub fn check_len(&self) -> Result<()> {
        let buf = self.buffer.as_ref();
        if buf.len() < HEADER_LEN {
            return Err(Error::Truncated);
        }
        let count = u16::from_be_bytes([buf[6], buf[7]]);
        let mut rest = &buf[HEADER_LEN..];
        for _ in 0..count {
            let (kind, len) = match rest {
                [k, l, ..] => (*k, *l),
                _ => return Err(Error::Truncated),
            };
            if len < record::min_len(kind) {
                return Err(Error::BadRecordLength { kind, len });
            }
            rest = rest.get(usize::from(len)..).ok_or(Error::Truncated)?;
        }
        Ok(())
    }

    /// The wrapped buffer.
    pub fn into_inner(self) -> T {
        self.buffer
    }

    fn b(&self) -> &[u8] {
        self.buffer.as_ref()
    }

    /// Bytes 0..2, [`MAGIC`] in a valid frame.
    pub fn magic(&self) -> [u8; 2] {
        let b = self.b();
        [b[field::MAGIC.start], b[field::MAGIC.start + 1]]
    }
    /// Byte 2: protocol version.
    pub fn version(&self) -> u8 {
        self.b()[field::VERSION]
    }
    /// Byte 3: flags.
    pub fn flags(&self) -> Flags {
        Flags(self.b()[field::FLAGS])
    }
    /// Bytes 4..6: interface-box id.
    pub fn box_id(&self) -> u16 {
        be16(&self.b()[field::BOX_ID])
    }
    /// Bytes 6..8: number of records.
    pub fn record_count(&self) -> u16 {
        be16(&self.b()[field::RECORD_COUNT])
    }
    /// Bytes 8..12: per-sender, per-direction frame sequence number.
    pub fn sequence(&self) -> u32 {
        let b = &self.b()[field::SEQUENCE];
        u32::from_be_bytes([b[0], b[1], b[2], b[3]])
    }
    /// Bytes 12..20: sender clock in ns (box: sampling instant of the frame's DATA records).
    pub fn timestamp_ns(&self) -> u64 {
        let b = &self.b()[field::TIMESTAMP];
        u64::from_be_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]])
    }
    /// Bytes from 20 on: the records (and any padding).
    pub fn records_bytes(&self) -> &[u8] {
        &self.b()[field::RECORDS..]
    }
    /// Allocation-free iterator over the records.
    pub fn records(&self) -> Records<'_> {
        Records::new(self.records_bytes(), self.record_count())
    }
}

impl<'a> Frame<&'a [u8]> {
    /// Iterator over the records that borrows the underlying buffer, not the view.
    pub fn into_records(self) -> Records<'a> {
        let count = self.record_count();
        Records::new(&self.buffer[field::RECORDS..], count)
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> Frame<T> {
    fn bm(&mut self) -> &mut [u8] {
        self.buffer.as_mut()
    }
    /// Set bytes 0..2.
    pub fn set_magic(&mut self, magic: [u8; 2]) {
        self.bm()[field::MAGIC].copy_from_slice(&magic);
    }
    /// Set byte 2.
    pub fn set_version(&mut self, version: u8) {
        self.bm()[field::VERSION] = version;
    }
    /// Set byte 3.
    pub fn set_flags(&mut self, flags: Flags) {
        self.bm()[field::FLAGS] = flags.0;
    }
    /// Set bytes 4..6.
    pub fn set_box_id(&mut self, id: u16) {
        self.bm()[field::BOX_ID].copy_from_slice(&id.to_be_bytes());
    }
    /// Set bytes 6..8.
    pub fn set_record_count(&mut self, count: u16) {
        self.bm()[field::RECORD_COUNT].copy_from_slice(&count.to_be_bytes());
    }
    /// Set bytes 8..12.
    pub fn set_sequence(&mut self, seq: u32) {
        self.bm()[field::SEQUENCE].copy_from_slice(&seq.to_be_bytes());
    }
    /// Set bytes 12..20.
    pub fn set_timestamp_ns(&mut self, ns: u64) {
        self.bm()[field::TIMESTAMP].copy_from_slice(&ns.to_be_bytes());
    }
    /// Mutable records area.
    pub fn records_bytes_mut(&mut self) -> &mut [u8] {
        &mut self.bm()[field::RECORDS..]
    }
}

fn be16(b: &[u8]) -> u16 {
    u16::from_be_bytes([b[0], b[1]])
}

/// The validated header fields of a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct FrameHeader {
    /// Byte 3.
    pub flags: Flags,
    /// Interface-box id: the sender's id upstream, the addressed box downstream.
    pub box_id: u16,
    /// Frame sequence number (gap detection, ACK matching).
    pub sequence: u32,
    /// Sender clock in ns.
    pub timestamp_ns: u64,
    /// Number of records that follow.
    pub record_count: u16,
}

impl FrameHeader {
    /// Parse the header of a checked frame: magic and version must match.
    pub fn parse<T: AsRef<[u8]>>(frame: &Frame<T>) -> Result<FrameHeader> {
        if frame.b().len() < HEADER_LEN {
            return Err(Error::Truncated);
        }
        if frame.magic() != MAGIC {
            return Err(Error::BadMagic);
        }
        if frame.version() != VERSION {
            return Err(Error::UnsupportedVersion(frame.version()));
        }
        Ok(FrameHeader {
            flags: frame.flags(),
            box_id: frame.box_id(),
            sequence: frame.sequence(),
            timestamp_ns: frame.timestamp_ns(),
            record_count: frame.record_count(),
        })
    }

    /// Header length on the wire.
    pub const fn buffer_len(&self) -> usize {
        HEADER_LEN
    }

    /// Write magic, version 1 and the fields into the first 20 bytes of `frame`.
    /// Returns [`Error::Exhausted`] if the buffer is shorter than the header.
    pub fn emit<T: AsRef<[u8]> + AsMut<[u8]>>(&self, frame: &mut Frame<T>) -> Result<()> {
        if frame.b().len() < HEADER_LEN {
            return Err(Error::Exhausted);
        }
        frame.set_magic(MAGIC);
        frame.set_version(VERSION);
        frame.set_flags(self.flags);
        frame.set_box_id(self.box_id);
        frame.set_record_count(self.record_count);
        frame.set_sequence(self.sequence);
        frame.set_timestamp_ns(self.timestamp_ns);
        Ok(())
    }
}
