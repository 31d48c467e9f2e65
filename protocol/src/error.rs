//! The one error type of the crate.
use core::fmt;

/// Why a buffer could not be decoded or a value could not be encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Error {
    /// The buffer ends before the frame header or before a record the header announces.
    Truncated,
    /// The frame does not begin with [`crate::MAGIC`].
    BadMagic,
    /// The frame carries a protocol version this crate does not speak.
    UnsupportedVersion(u8),
    /// A record's length byte is below 2, or below the v1 length of its (known) type.
    BadRecordLength {
        /// Record type byte.
        kind: u8,
        /// Length byte found.
        len: u8,
    },
    /// A raw Ethernet frame with another EtherType than [`crate::ETHERTYPE`].
    EtherType(u16),
    /// Encoding: the output buffer is too small (or the frame already holds 65535 records).
    Exhausted,
    /// Encoding: a field value does not fit its wire width (cell id > 0x3FFF, force > 1023, ...).
    Value,
}

/// `Result` with [`Error`].
pub type Result<T> = core::result::Result<T, Error>;

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Error::Truncated => write!(f, "truncated frame"),
            Error::BadMagic => write!(f, "not a skin frame (bad magic)"),
            Error::UnsupportedVersion(v) => write!(f, "unsupported protocol version {v}"),
            Error::BadRecordLength { kind, len } => write!(f, "record type 0x{kind:02x} has bad length {len}"),
            Error::EtherType(t) => write!(f, "EtherType 0x{t:04x} is not 0x88b5"),
            Error::Exhausted => write!(f, "output buffer too small"),
            Error::Value => write!(f, "field value out of range for its wire width"),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for Error {}
