//! A fixed-bin histogram whose window is placed at the median of the first [`HELD`] samples and
//! never moves: later samples outside it are counted exactly in `underflow` / `overflow`.

use serde::{Deserialize, Serialize};

/// Bins per histogram.
pub const BINS: usize = 256;
/// The median of the held samples lands in this bin: the window reaches 64 bins below it and 191
/// above (noise above the baseline and touches are positive).
const ANCHOR_BIN: i64 = 64;
/// Samples held before the window is placed at their median.
pub const HELD: usize = 32;

/// Counts per bin; bin b covers `[origin + b * width, origin + (b + 1) * width)` counts.
///
/// The first [`HELD`] samples are held in a fixed array; the window is then placed so that their
/// median lies in bin 64, and they are binned. One glitch among them (a hand just leaving the
/// skin as the collection starts) cannot move a median of 32, so it cannot place the window
/// above the noise. From then on the window never moves and never widens: a sample outside it
/// (a later touch) goes to `underflow` or `overflow`, so a glitch costs neither resolution nor
/// the percentile. [`CountHistogram::quantile_upper`] returns `None` when the quantile's rank falls
/// among those outliers (then more than `1 - q` of the samples lie outside the window); a
/// quantile asked before [`HELD`] samples places the window on a copy at the median of those held.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CountHistogram {
    pub origin: i64,
    pub width: u32,
    pub bins: Vec<u32>,
    pub underflow: u64,
    pub overflow: u64,
    /// Samples held until the window is placed (not in a report: a report's histogram is placed).
    #[serde(skip)]
    held: [u32; HELD],
    #[serde(skip)]
    held_n: usize,
}

impl CountHistogram {
    /// An empty histogram; `width` >= 1. The window is placed after [`HELD`] samples.
    pub fn new(width: u32) -> Self {
        Self {
            origin: i64::MIN,
            width: width.max(1),
            bins: vec![0; BINS],
            underflow: 0,
            overflow: 0,
            held: [0; HELD],
            held_n: 0,
        }
    }

    /// Forgets every sample: afterwards the histogram is what [`CountHistogram::new`] made (the width
    /// never changes).
    pub fn clear(&mut self) {
        self.origin = i64::MIN;
        self.bins.iter_mut().for_each(|b| *b = 0);
        self.underflow = 0;
        self.overflow = 0;
        self.held = [0; HELD];
        self.held_n = 0;
    }

    pub fn total(&self) -> u64 {
        self.bins.iter().map(|&b| u64::from(b)).sum::<u64>() + self.underflow + self.overflow + self.held_n as u64
    }

    /// Adds one sample [counts]. Never allocates.
    pub fn add(&mut self, x: u32) {
        if self.bins.len() != BINS {
            return; // not a histogram this module made (a malformed deserialised one)
        }
        if self.origin == i64::MIN {
            self.held[self.held_n] = x;
            self.held_n += 1;
            if self.held_n == HELD {
                self.place();
            }
            return;
        }
        self.bin(x);
    }

    /// Places the window now if it is not placed yet (fewer than [`HELD`] samples so far): at the
    /// (lower) median of the samples held, which are then binned. Never allocates.
    pub fn place(&mut self) {
        if self.origin != i64::MIN || self.held_n == 0 || self.bins.len() != BINS {
            return;
        }
        let mut sorted = self.held;
        let held = &mut sorted[..self.held_n];
        held.sort_unstable();
        let median = i64::from(held[(held.len() - 1) / 2]);
        let w = i64::from(self.width);
        self.origin = (median / w - ANCHOR_BIN) * w;
        let n = self.held_n;
        self.held_n = 0;
        for k in 0..n {
            self.bin(self.held[k]);
        }
        self.held = [0; HELD];
    }

    fn bin(&mut self, x: u32) {
        let b = (i64::from(x) - self.origin).div_euclid(i64::from(self.width));
        if b < 0 {
            self.underflow += 1;
        } else if b >= BINS as i64 {
            self.overflow += 1;
        } else {
            self.bins[b as usize] = self.bins[b as usize].saturating_add(1);
        }
    }

    /// The range of the samples inside the window without `trim` of them at each end: the lower
    /// edge of the bin that holds in-window rank `trim * n_in + 1` and the upper edge of the one
    /// that holds rank `n_in - trim * n_in` [counts]. A touch or a glitch outside the window, and up
    /// to `trim * n_in` extreme samples inside it (a brush of a few samples), do not widen it.
    /// `None` only when nothing lies in the window.
    pub fn trimmed_span(&self, trim: f64) -> Option<(u32, u32)> {
        if self.origin == i64::MIN && self.held_n > 0 {
            let mut placed = self.clone();
            placed.place();
            return placed.trimmed_span(trim);
        }
        let n: u64 = self.bins.iter().map(|&b| u64::from(b)).sum();
        if self.origin == i64::MIN || self.bins.len() != BINS || n == 0 {
            return None;
        }
        let trim = trim.clamp(0.0, 0.5);
        // In-window ranks (1-based) of the lowest and the highest sample kept.
        let cut = (trim * n as f64).floor() as u64;
        let low_rank = (cut + 1).min(n);
        let high_rank = (n - cut).max(low_rank);
        let (mut seen, mut lo, mut hi) = (0u64, None, None);
        for (b, &c) in self.bins.iter().enumerate() {
            if c == 0 {
                continue;
            }
            let before = seen;
            seen += u64::from(c);
            if lo.is_none() && seen >= low_rank && before < low_rank {
                lo = Some(b as i64);
            }
            if seen >= high_rank && before < high_rank {
                hi = Some(b as i64);
            }
        }
        let (lo, hi) = (lo?, hi?);
        let w = i64::from(self.width);
        let lo = (self.origin + lo * w).max(0);
        let hi = (self.origin + (hi + 1) * w - 1).max(0);
        Some((u32::try_from(lo).unwrap_or(u32::MAX), u32::try_from(hi).unwrap_or(u32::MAX)))
    }

    /// The fraction of the samples that lie outside the window (under- and overflow).
    pub fn outside_fraction(&self) -> f64 {
        let n = self.total();
        if n == 0 || self.origin == i64::MIN { 0.0 } else { (self.underflow + self.overflow) as f64 / n as f64 }
    }

    /// The q-quantile (0 < q <= 1) as the upper edge of the bin that holds it [counts], or `None`
    /// when the histogram is empty or the quantile's rank falls in the under- or overflow.
    pub fn quantile_upper(&self, q: f64) -> Option<f64> {
        if self.origin == i64::MIN && self.held_n > 0 {
            let mut placed = self.clone();
            placed.place();
            return placed.quantile_upper(q);
        }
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
        let mut h = CountHistogram::new(1);
        for x in 1..=100u32 {
            h.add(x);
        }
        assert_eq!(h.total(), 100);
        assert_eq!(h.origin, 16 - 64, "the median of the first 32 samples (1..=32) is 16");
        assert_eq!(h.quantile_upper(0.95), Some(95.0));
        assert_eq!(h.quantile_upper(0.5), Some(50.0));
        assert_eq!(h.quantile_upper(1.0), Some(100.0));
    }

    #[test]
    fn wide_bins_round_up_to_the_bin_edge() {
        let mut h = CountHistogram::new(16);
        for x in [1000u32, 1001, 1015, 1016] {
            h.add(x);
        }
        assert_eq!(h.origin, i64::MIN, "4 samples held: no window yet");
        // Placed on a copy at the lower median 1001: origin (1001 / 16 - 64) * 16 = -32, bins
        // 992..=1007 and 1008..=1023.
        assert_eq!(h.quantile_upper(0.5), Some(1007.0));
        assert_eq!(h.quantile_upper(0.75), Some(1023.0));
        h.place();
        assert_eq!((h.origin, h.total(), h.bins[64], h.bins[65]), (-32, 4, 2, 2));
    }

    /// One glitch first, then the idle noise: the glitch is an overflow, the noise keeps its
    /// one-count bins and its exact 95th percentile.
    #[test]
    fn a_first_sample_glitch_costs_neither_resolution_nor_the_percentile() {
        let mut h = CountHistogram::new(1);
        h.add(900);
        for k in 0..1250u32 {
            h.add(13 + k % 4);
        }
        // The median of 900, 13, 14, 15, 16, 13, ... (32 samples) is 14.
        assert_eq!((h.width, h.origin, h.underflow, h.overflow, h.total()), (1, 14 - 64, 0, 1, 1251));
        assert_eq!(h.quantile_upper(0.95), Some(16.0));
        assert_eq!(h.quantile_upper(1.0), None, "the maximum is the glitch, outside the window");
    }

    /// A touch in the middle of a 5 s idle collection (one force-sum sample at 2000 counts after
    /// 600 idle ones) is an overflow: the bins stay one count wide and the P95 is the noise's.
    #[test]
    fn a_later_touch_does_not_change_the_p95_of_the_idle_noise() {
        let mut h = CountHistogram::new(1);
        for k in 0..1250u32 {
            if k == 600 {
                h.add(2000);
            }
            h.add(13 + k % 4); // 13..=16
        }
        assert_eq!((h.width, h.overflow, h.total()), (1, 1, 1251));
        assert_eq!(h.quantile_upper(0.95), Some(16.0), "width now {}", h.width);
    }

    /// The window never moves: samples below and above it are counted exactly, and a quantile
    /// whose rank falls among them is unknown (the caller falls back to the maximum).
    #[test]
    fn samples_outside_the_window_are_counted_and_a_quantile_among_them_is_unknown() {
        let mut h = CountHistogram::new(1);
        for _ in 0..HELD {
            h.add(100);
        }
        assert_eq!(h.origin, 36, "100 in bin 64: 36..=291");
        h.add(10);
        h.add(35);
        h.add(36);
        h.add(291);
        h.add(292);
        h.add(u32::MAX);
        assert_eq!((h.width, h.origin, h.underflow, h.overflow, h.total()), (1, 36, 2, 2, 38));
        assert_eq!((h.bins[0], h.bins[64], h.bins[255]), (1, 32, 1));
        assert_eq!(h.quantile_upper(0.01), None, "rank 1 is an underflow");
        // Ranks 36 and 37 of 38: the last bin and the first overflow.
        assert_eq!(h.quantile_upper(0.5), Some(100.0));
        assert_eq!(h.quantile_upper(35.5 / 38.0), Some(291.0));
        assert_eq!(h.quantile_upper(36.5 / 38.0), None, "rank 37 is an overflow");
        h.clear();
        assert_eq!(h.total(), 0);
        assert_eq!(h.quantile_upper(0.5), None);
    }

    /// `clear` makes the histogram what `new` made: a second collection is binned as the first.
    #[test]
    fn a_cleared_histogram_equals_a_new_one() {
        let mut h = CountHistogram::new(16);
        for x in [5000u32, 9, 700, 65535, 3] {
            h.add(x);
        }
        h.clear();
        assert_eq!(h, CountHistogram::new(16));
        let mut fresh = CountHistogram::new(16);
        for x in (0..100u32).map(|k| 600 + k % 7) {
            h.add(x);
            fresh.add(x);
        }
        assert_eq!(h, fresh);
    }

    #[test]
    fn extreme_samples_are_counted_without_overflowing_the_arithmetic() {
        let mut h = CountHistogram::new(16);
        for x in [0u32, u32::MAX, 7, 1 << 31] {
            h.add(x);
        }
        assert_eq!(h.total(), 4);
        // Placed at the lower median 7: origin -1024, window -1024..=3071.
        assert_eq!(h.quantile_upper(0.5), Some(15.0));
        h.place();
        assert_eq!((h.origin, h.underflow, h.overflow), (-1024, 0, 2));
        assert_eq!(h.quantile_upper(1.0), None);
    }

    /// A report's histogram round-trips through JSON; the held samples are not part of it (a
    /// report's histogram is placed first), and a report without them still reads.
    #[test]
    fn a_placed_histogram_round_trips_through_json() {
        let mut h = CountHistogram::new(1);
        for x in [13u32, 14, 2000] {
            h.add(x);
        }
        h.place();
        let json = serde_json::to_string(&h).unwrap();
        assert!(!json.contains("held"), "{json}");
        let back: CountHistogram = serde_json::from_str(&json).unwrap();
        assert_eq!(back, h);
        assert_eq!(back.quantile_upper(0.5), Some(14.0));
    }
}
