//! COMMAND records (PC -> box, types 0x10..=0x14). Every record addresses one cell or
//! [`crate::ALL_CELLS`] and is answered by one ACK record.
//!
//! ```text
//! SET_MODE         0x10, len 6: 2..4 cell, 4 mode (0 data, 1 event), 5 event mask
//! SET_THRESHOLD    0x11, len 8: 2..4 cell, 4 modality, 5 channel (0xFF = all), 6..8 threshold u16
//! SET_RATE         0x12, len 6: 2..4 cell, 4..6 sample rate in Hz
//! SET_LED          0x13, len 7: 2..4 cell, 4 red, 5 green, 6 blue
//! REQUEST_KEYFRAME 0x14, len 4: 2..4 cell
//! ```
use super::{
    Ack, AckStatus, EventMask, Modality, Mode, REQUEST_KEYFRAME_LEN, RecordType, SET_LED_LEN, SET_MODE_LEN,
    SET_RATE_LEN, SET_THRESHOLD_LEN, check_cell, emit_head, get16, need, put16,
};
use crate::{Error, Result};

/// Threshold channel value meaning "every channel of the modality".
pub const ALL_CHANNELS: u8 = 0xFF;

/// One command from the PC to a box (SPEC.md 4.6).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Command {
    /// Per-cell data/event mode and the mask of modalities that send events.
    SetMode {
        /// Cell id or ALL_CELLS.
        cell: u16,
        /// Transmission mode.
        mode: Mode,
        /// Modalities that send events in event mode.
        event_mask: EventMask,
    },
    /// Per-cell, per-channel send-on-delta threshold, in the channel's raw units.
    SetThreshold {
        /// Cell id or ALL_CELLS.
        cell: u16,
        /// Modality.
        modality: Modality,
        /// Channel, or 0xFF for all channels of the modality.
        channel: u8,
        /// Threshold in raw units (force counts, proximity counts, 1/256 g, 0.5 degC).
        threshold: u16,
    },
    /// Per-cell sample rate (data mode) / sampling rate of the event detector (event mode).
    SetRate {
        /// Cell id or ALL_CELLS.
        cell: u16,
        /// Rate in Hz.
        rate_hz: u16,
    },
    /// Per-cell LED colour.
    SetLed {
        /// Cell id or ALL_CELLS.
        cell: u16,
        /// Red, green, blue.
        rgb: [u8; 3],
    },
    /// Ask for a KEYFRAME snapshot of one cell or of all cells.
    RequestKeyframe {
        /// Cell id or ALL_CELLS.
        cell: u16,
    },
}

impl Command {
    /// Record type of this command.
    pub fn kind(&self) -> RecordType {
        match self {
            Command::SetMode { .. } => RecordType::SetMode,
            Command::SetThreshold { .. } => RecordType::SetThreshold,
            Command::SetRate { .. } => RecordType::SetRate,
            Command::SetLed { .. } => RecordType::SetLed,
            Command::RequestKeyframe { .. } => RecordType::RequestKeyframe,
        }
    }

    /// Cell id the command addresses.
    pub fn cell(&self) -> u16 {
        match *self {
            Command::SetMode { cell, .. }
            | Command::SetThreshold { cell, .. }
            | Command::SetRate { cell, .. }
            | Command::SetLed { cell, .. }
            | Command::RequestKeyframe { cell } => cell,
        }
    }

    /// The ACK a box sends for this command, record `index` of COMMAND frame `sequence`.
    pub fn ack(&self, sequence: u32, index: u8, status: AckStatus) -> Ack {
        Ack { sequence, index, command: self.kind().into(), cell: self.cell(), status }
    }

    /// Parse a COMMAND record; the type byte selects the command.
    pub fn parse(rec: &[u8]) -> Result<Command> {
        need(rec, 2)?;
        let kind = RecordType::from(rec[0]);
        let len = match kind {
            RecordType::SetMode => SET_MODE_LEN,
            RecordType::SetThreshold => SET_THRESHOLD_LEN,
            RecordType::SetRate => SET_RATE_LEN,
            RecordType::SetLed => SET_LED_LEN,
            RecordType::RequestKeyframe => REQUEST_KEYFRAME_LEN,
            _ => return Err(Error::Value),
        };
        need(rec, len)?;
        let cell = get16(rec, 2) & 0x3FFF;
        Ok(match kind {
            RecordType::SetMode => Command::SetMode { cell, mode: Mode::from(rec[4]), event_mask: EventMask(rec[5]) },
            RecordType::SetThreshold => Command::SetThreshold {
                cell,
                modality: Modality::from(rec[4]),
                channel: rec[5],
                threshold: get16(rec, 6),
            },
            RecordType::SetRate => Command::SetRate { cell, rate_hz: get16(rec, 4) },
            RecordType::SetLed => Command::SetLed { cell, rgb: [rec[4], rec[5], rec[6]] },
            _ => Command::RequestKeyframe { cell },
        })
    }

    /// Record length on the wire.
    pub const fn buffer_len(&self) -> usize {
        match self {
            Command::SetMode { .. } => SET_MODE_LEN,
            Command::SetThreshold { .. } => SET_THRESHOLD_LEN,
            Command::SetRate { .. } => SET_RATE_LEN,
            Command::SetLed { .. } => SET_LED_LEN,
            Command::RequestKeyframe { .. } => REQUEST_KEYFRAME_LEN,
        }
    }

    /// Write the COMMAND record at the start of `buf`.
    pub fn emit(&self, buf: &mut [u8]) -> Result<usize> {
        check_cell(self.cell())?;
        let len = self.buffer_len();
        let out = emit_head(buf, self.kind(), len)?;
        put16(out, 2, self.cell());
        match *self {
            Command::SetMode { mode, event_mask, .. } => {
                out[4] = mode.into();
                out[5] = event_mask.0;
            }
            Command::SetThreshold { modality, channel, threshold, .. } => {
                out[4] = modality.into();
                out[5] = channel;
                put16(out, 6, threshold);
            }
            Command::SetRate { rate_hz, .. } => put16(out, 4, rate_hz),
            Command::SetLed { rgb, .. } => out[4..7].copy_from_slice(&rgb),
            Command::RequestKeyframe { .. } => {}
        }
        Ok(len)
    }
}
