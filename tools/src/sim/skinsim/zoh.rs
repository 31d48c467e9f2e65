//! A zero-order-hold decoder of box -> PC frames: each cell's channels hold the last value
//! received (DATA, KEYFRAME or EVENT). For tests, plots and demos; skind's own ingress lives in
//! src/skin.

use std::collections::BTreeMap;

use skin_protocol::{Ack, CellSample, Modality, Record, Status};

/// Decoded state and counters.
#[derive(Debug, Default, Clone)]
pub struct ZohDecoder {
    /// Last value of every channel, per cell id.
    pub cells: BTreeMap<u16, CellSample>,
    /// EVENT records per cell id.
    pub events_per_cell: BTreeMap<u16, u64>,
    pub frames: u64,
    pub bytes: u64,
    pub bad_frames: u64,
    pub data: u64,
    pub events: u64,
    pub keyframes: u64,
    pub statuses: Vec<Status>,
    pub acks: Vec<Ack>,
    /// Frames that carried only STATUS records.
    pub heartbeat_only_frames: u64,
}

impl ZohDecoder {
    pub fn new() -> ZohDecoder {
        ZohDecoder::default()
    }

    /// Feed one frame (UDP payload). Undecodable frames are counted, not fatal.
    pub fn feed(&mut self, frame: &[u8]) {
        self.bytes += frame.len() as u64;
        let Ok((_, records)) = skin_protocol::decode(frame) else {
            self.bad_frames += 1;
            return;
        };
        self.frames += 1;
        let mut only_status = true;
        for r in records {
            if !matches!(r, Record::Status(_)) {
                only_status = false;
            }
            match r {
                Record::Data(s) => {
                    self.data += 1;
                    self.cells.insert(s.cell, s);
                }
                Record::Keyframe(k) => {
                    self.keyframes += 1;
                    self.cells.insert(k.sample.cell, k.sample);
                }
                Record::Event(e) => {
                    self.events += 1;
                    *self.events_per_cell.entry(e.cell).or_default() += 1;
                    let s = self.cells.entry(e.cell).or_insert(CellSample { cell: e.cell, ..Default::default() });
                    let ch = usize::from(e.channel);
                    match e.modality {
                        Modality::Force if ch < 3 => s.force[ch] = e.value,
                        Modality::Proximity if ch == 0 => s.proximity = e.value,
                        Modality::Acceleration if ch < 3 => s.accel[ch] = e.value as i16,
                        Modality::Temperature if ch < 2 => s.temperature[ch] = e.value as i16 as i8,
                        _ => {}
                    }
                }
                Record::Status(s) => self.statuses.push(s),
                Record::Ack(a) => self.acks.push(a),
                _ => {}
            }
        }
        if only_status {
            self.heartbeat_only_frames += 1;
        }
    }
}
