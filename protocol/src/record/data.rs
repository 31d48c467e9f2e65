//! DATA record (type 0x01, 16 bytes): one cell sample.
//!
//! ```text
//! 0      type = 0x01
//! 1      length = 16
//! 2..4   rr cccccc cccccccc      cell id (14 bits), rr reserved
//! 4..8   rr [force0:10][force1:10][force2:10]
//! 8..10  proximity u16
//! 10..14 rr [accel_x:10][accel_y:10][accel_z:10]   two's complement, 1/256 g
//! 14     temperature0 i8, 0.5 degC
//! 15     temperature1 i8, 0.5 degC
//! ```
//! Decoding is two 32-bit loads, two 16-bit loads and shifts.
use super::{DATA_LEN, RecordType, check_cell, emit_head, get16, get32, put16, put32, too_short};
use crate::{Error, Result};

/// Length of the 14-byte sample body shared by DATA and KEYFRAME records.
pub(crate) const SAMPLE_BODY_LEN: usize = 14;

/// One sample of one cell, raw units (SPEC.md 4.1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct CellSample {
    /// Cell id, 0..=0x3FFE.
    pub cell: u16,
    /// Capacitive force channels, 0..=1023 (1/1024 of full scale).
    pub force: [u16; 3],
    /// Proximity, 0..=65535 (1/65536 of full scale).
    pub proximity: u16,
    /// Acceleration x, y, z in 1/256 g, -512..=511 (+-2 g).
    pub accel: [i16; 3],
    /// Two temperatures in 0.5 degC steps (-64.0 ..= +63.5 degC).
    pub temperature: [i8; 2],
}

/// Sign-extend the 10-bit field whose lowest bit is bit `lsb` of `w`: shift it to the top, then
/// arithmetic-shift it down (two instructions).
#[inline(always)]
fn sext10(w: u32, lsb: u32) -> i16 {
    (((w << (22 - lsb)) as i32) >> 22) as i16
}

#[inline(always)]
fn pack3(a: u32, b: u32, c: u32) -> u32 {
    ((a & 0x3FF) << 20) | ((b & 0x3FF) << 10) | (c & 0x3FF)
}

impl CellSample {
    /// Force channel in units of full scale (0.0 ..= 1023/1024).
    pub fn force_fraction(&self, channel: usize) -> f32 {
        f32::from(self.force[channel % 3]) / 1024.0
    }
    /// Proximity in units of full scale.
    pub fn proximity_fraction(&self) -> f32 {
        f32::from(self.proximity) / 65536.0
    }
    /// Acceleration in g.
    pub fn accel_g(&self) -> [f32; 3] {
        self.accel.map(|a| f32::from(a) / 256.0)
    }
    /// Temperatures in degC.
    pub fn temperature_c(&self) -> [f32; 2] {
        self.temperature.map(|t| f32::from(t) * 0.5)
    }

    /// Decode the 14-byte sample body (record bytes 2..16). Reserved bits are ignored.
    #[inline(always)]
    pub(crate) fn parse_body(b: &[u8; SAMPLE_BODY_LEN]) -> CellSample {
        let f = get32(b, 2);
        let a = get32(b, 8);
        CellSample {
            cell: get16(b, 0) & 0x3FFF,
            force: [((f >> 20) & 0x3FF) as u16, ((f >> 10) & 0x3FF) as u16, (f & 0x3FF) as u16],
            proximity: get16(b, 6),
            accel: [sext10(a, 20), sext10(a, 10), sext10(a, 0)],
            temperature: [b[12] as i8, b[13] as i8],
        }
    }

    /// Check the fields fit their wire widths.
    pub(crate) fn check(&self) -> Result<()> {
        check_cell(self.cell)?;
        if self.force.iter().any(|&f| f > 1023) || self.accel.iter().any(|&a| !(-512..=511).contains(&a)) {
            return Err(Error::Value);
        }
        Ok(())
    }

    /// Encode the 14-byte sample body (record bytes 2..16); reserved bits are written as 0.
    pub(crate) fn emit_body(&self, b: &mut [u8]) {
        put16(b, 0, self.cell);
        put32(b, 2, pack3(self.force[0].into(), self.force[1].into(), self.force[2].into()));
        put16(b, 6, self.proximity);
        put32(b, 8, pack3(self.accel[0] as u32, self.accel[1] as u32, self.accel[2] as u32));
        b[12] = self.temperature[0] as u8;
        b[13] = self.temperature[1] as u8;
    }

    /// Parse a DATA record (type byte not checked; at least 16 bytes).
    #[inline(always)]
    pub fn parse(rec: &[u8]) -> Result<CellSample> {
        let Some(r) = rec.first_chunk::<DATA_LEN>() else { return Err(too_short(rec)) };
        Ok(CellSample::from_record(r))
    }

    /// Decode a 16-byte DATA record: two 32-bit loads, two 16-bit loads, shifts.
    #[inline(always)]
    pub(crate) fn from_record(r: &[u8; DATA_LEN]) -> CellSample {
        // Infallible: 16 - 2 = 14 (the compiler removes the check).
        let body: &[u8; SAMPLE_BODY_LEN] = r[2..].try_into().unwrap_or(&[0; SAMPLE_BODY_LEN]);
        CellSample::parse_body(body)
    }

    /// Record length on the wire: 16.
    pub const fn buffer_len(&self) -> usize {
        DATA_LEN
    }

    /// Write the DATA record at the start of `buf`. Fails with [`Error::Value`] when a field does
    /// not fit (the cell id 0x3FFF is accepted but means "all cells" and no cell has it).
    pub fn emit(&self, buf: &mut [u8]) -> Result<usize> {
        self.check()?;
        let out = emit_head(buf, RecordType::Data, DATA_LEN)?;
        self.emit_body(&mut out[2..]);
        Ok(DATA_LEN)
    }
}
