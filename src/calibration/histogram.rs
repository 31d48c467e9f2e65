//! A fixed-bin histogram whose window holds every sample: placed around the first sample, it
//! widens (merging bins) and moves when a sample falls outside it.

use serde::{Deserialize, Serialize};

/// Bins per histogram.
pub const BINS: usize = 256;
/// The first sample lands in this bin: the window reaches 64 bins below it and 191 above.
const ANCHOR_BIN: i64 = 64;

/// Counts per bin; bin b covers `[origin + b * width, origin + (b + 1) * width)` counts.
///
/// The window never misses a sample, so a percentile never falls outside it: a glitch as the
/// first sample (a hand just leaving the skin) cannot place the window above every later sample
/// and make the 95th percentile unknown. A sample outside the window re-places it at the
/// smallest width `initial width * 2^k` that holds every sample so far, origin a multiple of
/// that width; each old bin then lies wholly inside one new bin (both are aligned), so the
/// counts move exactly, and the glitch costs resolution (wider bins), never the percentile.
/// `underflow` and `overflow` stay 0 (kept for readers of older reports).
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
        let x = i64::from(x);
        if self.origin == i64::MIN {
            let w = i64::from(self.width);
            self.origin = (x / w - ANCHOR_BIN) * w;
        }
        if self.bins.len() != BINS {
            return; // not a histogram this module made (a malformed deserialised one)
        }
        let w = i64::from(self.width);
        let mut b = (x - self.origin).div_euclid(w);
        if !(0..BINS as i64).contains(&b) {
            self.hold(x);
            b = (x - self.origin).div_euclid(i64::from(self.width));
        }
        self.bins[b as usize] = self.bins[b as usize].saturating_add(1);
    }

    /// Re-places the window so that it holds `x` and every sample binned so far.
    fn hold(&mut self, x: i64) {
        let w = i64::from(self.width);
        let first = self.bins.iter().position(|&c| c > 0);
        let last = self.bins.iter().rposition(|&c| c > 0);
        let (lo, hi) = match (first, last) {
            (Some(f), Some(l)) => (x.min(self.origin + f as i64 * w), x.max(self.origin + (l as i64 + 1) * w - 1)),
            _ => (x, x),
        };
        // The smallest width w * 2^k whose aligned window holds lo..=hi (a u32 sample range of
        // 2^32 needs at most 2^24 per bin: k stays small).
        let mut nw = w;
        let mut origin = lo.div_euclid(nw) * nw;
        while hi >= origin + BINS as i64 * nw {
            nw *= 2;
            origin = lo.div_euclid(nw) * nw;
        }
        if nw == w {
            // Same width: keep the data near the anchor bin when it fits, so later drift fits too.
            let centred = (lo.div_euclid(w) - ANCHOR_BIN) * w;
            if hi < centred + BINS as i64 * w && lo >= centred {
                origin = centred;
            }
        }
        let mut moved = [0u32; BINS];
        for (b, &c) in self.bins.iter().enumerate().filter(|(_, c)| **c > 0) {
            let start = self.origin + b as i64 * w;
            let nb = (start - origin).div_euclid(nw) as usize;
            moved[nb] = moved[nb].saturating_add(c);
        }
        self.bins.copy_from_slice(&moved);
        self.origin = origin;
        self.width = u32::try_from(nw).unwrap_or(u32::MAX);
    }

    /// The q-quantile (0 < q <= 1) as the upper edge of the bin that holds it [counts], or `None`
    /// when the histogram is empty (or, for a report of an older daemon, when it lies in the
    /// under- or overflow).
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
    fn the_window_moves_and_widens_to_hold_every_sample() {
        let mut h = Histogram::new(1);
        h.add(100); // origin 36: 36..=291
        h.add(10); // below: same width, re-placed around the data
        assert_eq!((h.width, h.underflow, h.overflow, h.total()), (1, 0, 0, 2));
        assert!(h.origin <= 10 && h.origin + 256 > 100, "origin {}", h.origin);
        h.add(1000); // 10..=1000 needs 991 counts: width 4, origin 8
        assert_eq!((h.width, h.origin, h.total()), (4, 8, 3));
        assert_eq!(h.bins.iter().map(|&c| u64::from(c)).sum::<u64>(), 3, "every sample binned");
        assert_eq!(h.quantile_upper(0.1), Some(11.0));
        assert_eq!(h.quantile_upper(0.5), Some(103.0));
        assert_eq!(h.quantile_upper(1.0), Some(1003.0));
        h.clear();
        assert_eq!(h.total(), 0);
        assert_eq!(h.quantile_upper(0.5), None);
    }

    /// One glitch first, then the idle noise: the 95th percentile is the noise's, within a bin.
    #[test]
    fn a_first_sample_glitch_costs_resolution_not_the_percentile() {
        let mut h = Histogram::new(1);
        h.add(900);
        for k in 0..1250u32 {
            h.add(13 + k % 4);
        }
        assert_eq!((h.width, h.origin), (4, 12));
        assert_eq!(h.quantile_upper(0.95), Some(19.0), "13..=16 in bins 12..=15 and 16..=19");
        assert_eq!(h.quantile_upper(1.0), Some(903.0));
    }

    #[test]
    fn extreme_samples_fit_in_a_window() {
        let mut h = Histogram::new(16);
        for x in [0u32, u32::MAX, 7, 1 << 31] {
            h.add(x);
        }
        assert_eq!(h.total(), 4);
        assert_eq!((h.underflow, h.overflow), (0, 0));
        assert!(h.quantile_upper(1.0).unwrap() >= f64::from(u32::MAX));
    }
}
