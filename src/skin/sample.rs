//! Raw cell samples and their normalisation to F_c and F_p.
//!
//! A channel value is normalised as `(raw / full_scale - baseline) * scale` with the per-cell,
//! per-channel `baseline` and `scale` of the cell table (`Cell::baseline`, `Cell::scale`, channels
//! [force1, force2, force3, proximity]). Negative results (a channel below its baseline: noise or
//! a drifted baseline) are clamped to 0 **per channel, before the 3 force channels are summed**,
//! so a channel that reads below its baseline cannot cancel real pressure on another channel.
//! F_c is the sum of the 3 clamped force channels; F_p is the clamped proximity channel.

use super::Cell;

/// Full scale of a force channel: 10-bit counts (steps of 1/1024, skin-hardware.md).
pub const FORCE_FULL_SCALE: f64 = 1024.0;
/// Full scale of the proximity channel: 16-bit counts (steps of 1/65536).
pub const PROXIMITY_FULL_SCALE: f64 = 65536.0;

/// One raw sample of a cell's tactile channels, as counts (independent of the wire format).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RawSample {
    /// The 3 capacitive force channels, 10-bit counts (values above 1023 are taken as they are).
    pub force: [u16; 3],
    /// The proximity channel, 16-bit counts.
    pub proximity: u16,
}

/// Per-cell baselines and scales, in cell-index order (allocation-free lookups).
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    baseline: Vec<[f64; 4]>,
    scale: Vec<[f64; 4]>,
}

#[inline]
fn channel(raw: u16, full_scale: f64, baseline: f64, scale: f64) -> f64 {
    let v = (f64::from(raw) / full_scale - baseline) * scale;
    // Clamp negatives (and a NaN from a broken calibration) to 0.
    if v > 0.0 { v } else { 0.0 }
}

impl Calibration {
    /// Replaces the per-cell baselines (same order as the table); extra or missing rows are
    /// ignored. Allocation-free.
    pub fn set_baselines(&mut self, baselines: &[[f64; 4]]) {
        for (b, new) in self.baseline.iter_mut().zip(baselines) {
            *b = *new;
        }
    }

    /// From the cell table, index i = table row i.
    pub fn new(cells: &[Cell]) -> Self {
        Self { baseline: cells.iter().map(|c| c.baseline).collect(), scale: cells.iter().map(|c| c.scale).collect() }
    }

    /// Number of cells.
    pub fn len(&self) -> usize {
        self.baseline.len()
    }

    /// True when there are no cells.
    pub fn is_empty(&self) -> bool {
        self.baseline.is_empty()
    }

    /// F_c of cell `index`: sum of the 3 normalised, clamped force channels. `None` for an
    /// index out of range.
    #[inline]
    pub fn force(&self, index: usize, force: [u16; 3]) -> Option<f64> {
        let (b, s) = (self.baseline.get(index)?, self.scale.get(index)?);
        Some((0..3).map(|c| channel(force[c], FORCE_FULL_SCALE, b[c], s[c])).sum())
    }

    /// F_p of cell `index`: the normalised, clamped proximity channel.
    #[inline]
    pub fn proximity(&self, index: usize, proximity: u16) -> Option<f64> {
        let (b, s) = (self.baseline.get(index)?, self.scale.get(index)?);
        Some(channel(proximity, PROXIMITY_FULL_SCALE, b[3], s[3]))
    }

    /// (F_c, F_p) of cell `index`.
    #[inline]
    pub fn normalise(&self, index: usize, raw: &RawSample) -> Option<(f64, f64)> {
        Some((self.force(index, raw.force)?, self.proximity(index, raw.proximity)?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Matrix4;

    fn cell(baseline: [f64; 4], scale: [f64; 4]) -> Cell {
        Cell { id: 1, link: 1, box_id: 1, pose: Matrix4::identity(), baseline, scale }
    }

    #[test]
    fn normalises_per_channel_and_clamps_before_summing() {
        let cal = Calibration::new(&[cell([0.004, 0.004, 0.5, 0.01], [2.0, 1.0, 1.0, 4.0])]);
        let raw = RawSample { force: [104, 4, 0], proximity: 6554 };
        let (fc, fp) = cal.normalise(0, &raw).unwrap();
        // ch1: (104/1024 - 0.004) * 2; ch2: 4/1024 - 0.004 < 0 -> 0; ch3: 0 - 0.5 < 0 -> 0.
        let ch1 = (104.0 / 1024.0 - 0.004) * 2.0;
        assert!((fc - ch1).abs() < 1e-15, "{fc} vs {ch1}");
        assert!((fp - (6554.0 / 65536.0 - 0.01) * 4.0).abs() < 1e-15);
        assert_eq!(cal.normalise(1, &raw), None);
    }

    #[test]
    fn nan_calibration_gives_zero() {
        let cal = Calibration::new(&[cell([f64::NAN; 4], [1.0; 4])]);
        assert_eq!(cal.normalise(0, &RawSample { force: [1023; 3], proximity: 65535 }), Some((0.0, 0.0)));
    }
}
