//! A fixed-bin histogram whose window is anchored at the first sample.

use serde::{Deserialize, Serialize};

/// Bins per histogram.
pub const BINS: usize = 256;
/// The first sample lands in this bin: the window reaches 64 bins below it and 191 above.
const ANCHOR_BIN: i64 = 64;

/// Counts per bin; bin b covers `[origin + b * width, origin + (b + 1) * width)` counts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Histogram {
    pub origin: i64,
    pub width: u32,
    pub bins: Vec<u32>,
    pub underflow: u64,
    pub overflow: u64,
}

impl Histogram {
    /// An empty histogram; `width` >= 1. The window is placed by the first [`Histogram::add`].
    pub fn new(width: u32) -> Self {
        Self { origin: i64::MIN, width: width.max(1), bins: vec![0; BINS], underflow: 0, overflow: 0 }
    }

    pub fn clear(&mut self) {
        self.origin = i64::MIN;
        self.bins.iter_mut().for_each(|b| *b = 0);
        self.underflow = 0;
        self.overflow = 0;
    }

    pub fn total(&self) -> u64 {
        self.bins.iter().map(|&b| u64::from(b)).sum::<u64>() + self.underflow + self.overflow
    }

    /// Adds one sample [counts]. Never allocates.
    pub fn add(&mut self, x: u32) {
        let w = i64::from(self.width);
        let x = i64::from(x);
        if self.origin == i64::MIN {
            self.origin = (x / w - ANCHOR_BIN) * w;
        }
        let b = (x - self.origin).div_euclid(w);
        if b < 0 {
            self.underflow += 1;
        } else if b >= BINS as i64 {
            self.overflow += 1;
        } else {
            self.bins[b as usize] = self.bins[b as usize].saturating_add(1);
        }
    }

    /// The q-quantile (0 < q <= 1) as the upper edge of the bin that holds it [counts], or `None`
    /// when it lies in the under- or overflow (or the histogram is empty).
    pub fn quantile_upper(&self, q: f64) -> Option<f64> {
        let n = self.total();
        if n == 0 || self.bins.len() != BINS {
            return None;
        }
        // Smallest rank r (1-based) with r >= q n.
        let rank = ((q.clamp(0.0, 1.0) * n as f64).ceil() as u64).max(1);
        let mut seen = self.underflow;
        if seen >= rank {
            return None;
        }
        for (b, &c) in self.bins.iter().enumerate() {
            seen += u64::from(c);
            if seen >= rank {
                // The bin holds integer counts origin + b w ..= origin + (b + 1) w - 1.
                return Some((self.origin + (b as i64 + 1) * i64::from(self.width) - 1) as f64);
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantile_of_unit_bins_is_exact() {
        let mut h = Histogram::new(1);
        for x in 1..=100u32 {
            h.add(x);
        }
        assert_eq!(h.total(), 100);
        assert_eq!(h.quantile_upper(0.95), Some(95.0));
        assert_eq!(h.quantile_upper(0.5), Some(50.0));
        assert_eq!(h.quantile_upper(1.0), Some(100.0));
    }

    #[test]
    fn wide_bins_round_up_to_the_bin_edge() {
        let mut h = Histogram::new(16);
        for x in [1000u32, 1001, 1015, 1016] {
            h.add(x);
        }
        // Origin (1000 / 16 - 64) * 16 = -32: bins 992..=1007 and 1008..=1023.
        assert_eq!(h.origin, -32);
        assert_eq!(h.quantile_upper(0.5), Some(1007.0));
        assert_eq!(h.quantile_upper(0.75), Some(1023.0));
    }

    #[test]
    fn out_of_window_samples_are_counted_not_binned() {
        let mut h = Histogram::new(1);
        h.add(100);
        h.add(10); // below origin 36
        h.add(1000); // above origin + 256
        assert_eq!((h.underflow, h.overflow, h.total()), (1, 1, 3));
        assert_eq!(h.quantile_upper(1.0), None);
        assert_eq!(h.quantile_upper(0.1), None);
        assert_eq!(h.quantile_upper(0.5), Some(100.0));
        h.clear();
        assert_eq!(h.total(), 0);
        assert_eq!(h.quantile_upper(0.5), None);
    }
}
