//! EVENT record (type 0x02, 10 bytes): one send-on-delta event.
//!
//! ```text
//! 0     type = 0x02
//! 1     length = 10
//! 2..4  cell id (14 bits, top 2 bits reserved)
//! 4     modality (0 force, 1 proximity, 2 acceleration, 3 temperature)
//! 5     channel within the modality (force 0..2, proximity 0, accel 0..2 = x,y,z, temperature 0..1)
//! 6..8  new value, u16 (force, proximity) or i16 two's complement (acceleration, temperature)
//! 8..10 time offset after the frame timestamp, in microseconds
//! ```
use super::{EVENT_LEN, RecordType, check_cell, emit_head, get16, put16, too_short};
use crate::Result;

/// Sensor modality of a cell (event records, thresholds, masks).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Modality {
    /// 0: capacitive force, 3 channels, 10-bit.
    #[default]
    Force,
    /// 1: proximity, 1 channel, 16-bit.
    Proximity,
    /// 2: acceleration, 3 channels (x, y, z), 1/256 g.
    Acceleration,
    /// 3: temperature, 2 channels, 0.5 degC.
    Temperature,
    /// Any other value.
    Unknown(u8),
}

impl From<u8> for Modality {
    fn from(b: u8) -> Modality {
        match b {
            0 => Modality::Force,
            1 => Modality::Proximity,
            2 => Modality::Acceleration,
            3 => Modality::Temperature,
            n => Modality::Unknown(n),
        }
    }
}

impl From<Modality> for u8 {
    fn from(m: Modality) -> u8 {
        match m {
            Modality::Force => 0,
            Modality::Proximity => 1,
            Modality::Acceleration => 2,
            Modality::Temperature => 3,
            Modality::Unknown(n) => n,
        }
    }
}

/// Per-cell mask of event modalities (bit n = modality n). Bits 4..7 reserved.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct EventMask(pub u8);

impl EventMask {
    /// Force events.
    pub const FORCE: EventMask = EventMask(0x01);
    /// Proximity events.
    pub const PROXIMITY: EventMask = EventMask(0x02);
    /// Acceleration events.
    pub const ACCELERATION: EventMask = EventMask(0x04);
    /// Temperature events.
    pub const TEMPERATURE: EventMask = EventMask(0x08);
    /// All four modalities.
    pub const ALL: EventMask = EventMask(0x0F);
    /// True when events of `m` are enabled.
    pub fn allows(self, m: Modality) -> bool {
        let bit = u8::from(m);
        bit < 8 && self.0 & (1 << bit) != 0
    }
}

/// One send-on-delta event (SPEC.md 4.2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct Event {
    /// Cell id.
    pub cell: u16,
    /// Modality of the channel that changed.
    pub modality: Modality,
    /// Channel within the modality.
    pub channel: u8,
    /// New value, raw 16 bits; see [`Event::value_i32`] for the signed modalities.
    pub value: u16,
    /// Microseconds after the frame's `timestamp_ns`.
    pub time_offset_us: u16,
}

impl Event {
    /// The value as a number: sign-extended for acceleration and temperature.
    pub fn value_i32(&self) -> i32 {
        match self.modality {
            Modality::Acceleration | Modality::Temperature => i32::from(self.value as i16),
            _ => i32::from(self.value),
        }
    }

    /// Absolute event time: frame timestamp plus the offset.
    pub fn time_ns(&self, frame_timestamp_ns: u64) -> u64 {
        frame_timestamp_ns.wrapping_add(u64::from(self.time_offset_us) * 1000)
    }

    /// Parse an EVENT record (type byte not checked; at least 10 bytes).
    #[inline(always)]
    pub fn parse(rec: &[u8]) -> Result<Event> {
        let Some(r) = rec.first_chunk::<EVENT_LEN>() else { return Err(too_short(rec)) };
        Ok(Event::from_record(r))
    }

    /// Decode a 10-byte EVENT record.
    #[inline(always)]
    pub(crate) fn from_record(r: &[u8; EVENT_LEN]) -> Event {
        Event {
            cell: get16(r, 2) & 0x3FFF,
            modality: Modality::from(r[4]),
            channel: r[5],
            value: get16(r, 6),
            time_offset_us: get16(r, 8),
        }
    }

    /// Record length on the wire: 10.
    pub const fn buffer_len(&self) -> usize {
        EVENT_LEN
    }

    /// Write the EVENT record at the start of `buf`.
    pub fn emit(&self, buf: &mut [u8]) -> Result<usize> {
        check_cell(self.cell)?;
        let out = emit_head(buf, RecordType::Event, EVENT_LEN)?;
        put16(out, 2, self.cell);
        out[4] = self.modality.into();
        out[5] = self.channel;
        put16(out, 6, self.value);
        put16(out, 8, self.time_offset_us);
        Ok(EVENT_LEN)
    }
}
