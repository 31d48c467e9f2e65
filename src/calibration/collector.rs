//! Per-cell, per-channel streaming statistics: Welford mean/variance, min/max, rail hits and a
//! histogram. Preallocated at construction; [`NoiseCollector::push`] never allocates.

use serde::{Deserialize, Serialize};

use super::histogram::CountHistogram;
use super::{FORCE_MAX, PROXIMITY_BIN_WIDTH, PROXIMITY_MAX};

/// Channels per cell: force 1-3, proximity, and the sum of the three forces (F_c of Alg. 1).
pub const CHANNELS: usize = 5;
/// Index of the proximity channel.
pub const PROXIMITY: usize = 3;
/// Index of the force-sum channel (raw 0..=3069).
pub const FC_SUM: usize = 4;
/// The share of all samples left out at each end of a channel's swing ([`ChannelStats::span`]):
/// 0.5 %, six samples of a 5 s collection at 250 Hz (a 25 ms brush).
pub const SPAN_TRIM: f64 = 0.005;
/// A channel with more of its samples outside its noise window was touched during the collection.
pub const TOUCHED_FRACTION: f64 = 0.05;

/// Streaming statistics of one channel.
#[derive(Debug, Clone)]
struct ChannelAcc {
    n: u64,
    mean: f64,
    m2: f64,
    min: u32,
    max: u32,
    /// Samples at 0 / at the channel's full scale.
    at_zero: u64,
    at_full: u64,
    full: u32,
    hist: CountHistogram,
}

impl ChannelAcc {
    fn new(width: u32, full: u32) -> Self {
        Self {
            n: 0,
            mean: 0.0,
            m2: 0.0,
            min: u32::MAX,
            max: 0,
            at_zero: 0,
            at_full: 0,
            full,
            hist: CountHistogram::new(width),
        }
    }

    fn clear(&mut self) {
        self.n = 0;
        self.mean = 0.0;
        self.m2 = 0.0;
        self.min = u32::MAX;
        self.max = 0;
        self.at_zero = 0;
        self.at_full = 0;
        self.hist.clear();
    }

    fn add(&mut self, x: u32) {
        // Welford's online update.
        self.n += 1;
        let xf = f64::from(x);
        let delta = xf - self.mean;
        self.mean += delta / self.n as f64;
        self.m2 += delta * (xf - self.mean);
        self.min = self.min.min(x);
        self.max = self.max.max(x);
        self.at_zero += u64::from(x == 0);
        self.at_full += u64::from(x >= self.full);
        self.hist.add(x);
    }

    fn stats(&self, with_hist: bool) -> ChannelStats {
        let n = self.n;
        ChannelStats {
            n,
            mean: self.mean,
            variance: if n > 1 { self.m2 / (n - 1) as f64 } else { 0.0 },
            min: if n > 0 { self.min } else { 0 },
            max: self.max,
            // Unknown when the rank falls outside the window (touches, not noise).
            p95: if n > 0 { self.hist.quantile_upper(0.95) } else { None },
            span: self.hist.trimmed_span(SPAN_TRIM),
            outside: self.hist.outside_fraction(),
            at_zero: self.at_zero,
            at_full_scale: self.at_full,
            full_scale: self.full,
            histogram: with_hist.then(|| {
                // A report's histogram has its window, even before the samples it waits for.
                let mut h = self.hist.clone();
                h.place();
                h
            }),
        }
    }
}

/// Statistics of one channel of one cell, in raw counts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChannelStats {
    pub n: u64,
    pub mean: f64,
    /// Sample variance (n - 1) [counts^2].
    pub variance: f64,
    pub min: u32,
    pub max: u32,
    /// 95th percentile [counts] (upper edge of its histogram bin); `None` without samples, or
    /// when more than 5 % of the samples lie outside the histogram's window (touched).
    pub p95: Option<f64>,
    /// The noise's range [counts]: the samples inside the histogram's window less [`SPAN_TRIM`]
    /// of them at each end, so that neither a touch or a glitch outside the window nor a brush of
    /// a few samples inside it widens it. `None` when no sample lies in the window.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub span: Option<(u32, u32)>,
    /// The fraction of the samples outside the histogram's window: above 5 %, the channel was
    /// touched (or moved) during the collection.
    #[serde(default)]
    pub outside: f64,
    /// Samples at 0 and at (or above) `full_scale`.
    pub at_zero: u64,
    pub at_full_scale: u64,
    /// The largest raw value of the channel (1023, 65535, or 3069 for the force sum).
    pub full_scale: u32,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub histogram: Option<CountHistogram>,
}

/// Statistics of one cell: channels force 1-3, proximity, force sum.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CellNoise {
    pub id: u16,
    pub channels: Vec<ChannelStats>,
}

/// What the control socket's `noise_fetch` returns.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NoiseReport {
    /// Whether a collection is running.
    pub collecting: bool,
    /// Seconds of samples collected (the daemon's clock).
    pub elapsed_s: f64,
    /// Samples for cell indices the collector does not know (ignored).
    pub ignored: u64,
    pub cells: Vec<CellNoise>,
}

/// The accumulator for all cells, indexed like the cell table.
#[derive(Debug, Clone)]
pub struct NoiseCollector {
    ids: Vec<u16>,
    acc: Vec<[ChannelAcc; CHANNELS]>,
    ignored: u64,
}

impl NoiseCollector {
    /// One accumulator per cell id, in the controller's cell order.
    pub fn new(cell_ids: &[u16]) -> Self {
        let f = u32::from(FORCE_MAX);
        let acc = cell_ids
            .iter()
            .map(|_| {
                [
                    ChannelAcc::new(1, f),
                    ChannelAcc::new(1, f),
                    ChannelAcc::new(1, f),
                    ChannelAcc::new(PROXIMITY_BIN_WIDTH, u32::from(PROXIMITY_MAX)),
                    ChannelAcc::new(1, 3 * f),
                ]
            })
            .collect();
        Self { ids: cell_ids.to_vec(), acc, ignored: 0 }
    }

    pub fn cells(&self) -> usize {
        self.ids.len()
    }

    /// Forgets everything collected (a new collection starts).
    pub fn reset(&mut self) {
        self.acc.iter_mut().flatten().for_each(ChannelAcc::clear);
        self.ignored = 0;
    }

    /// One raw sample of cell `index`: `[force1, force2, force3, proximity]` counts. Force counts
    /// above 1023 are clamped to 1023 (10-bit channels). Unknown indices are counted and ignored.
    pub fn push(&mut self, index: usize, raw: [u16; 4]) {
        let Some(cell) = self.acc.get_mut(index) else {
            self.ignored += 1;
            return;
        };
        let f = raw.map(|r| u32::from(r.min(FORCE_MAX)));
        for c in 0..3 {
            cell[c].add(f[c]);
        }
        cell[PROXIMITY].add(u32::from(raw[3]));
        cell[FC_SUM].add(f[0] + f[1] + f[2]);
    }

    /// The statistics so far; histograms only when asked (they make the report large).
    pub fn report(&self, collecting: bool, elapsed_s: f64, with_histograms: bool) -> NoiseReport {
        NoiseReport {
            collecting,
            elapsed_s,
            ignored: self.ignored,
            cells: self
                .ids
                .iter()
                .zip(&self.acc)
                .map(|(&id, ch)| CellNoise { id, channels: ch.iter().map(|c| c.stats(with_histograms)).collect() })
                .collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn welford_matches_the_two_pass_formulas() {
        let mut c = NoiseCollector::new(&[7]);
        let xs: [u16; 6] = [4, 5, 3, 4, 6, 2];
        for &x in &xs {
            c.push(0, [x, 2 * x, 0, 1000 + x]);
        }
        c.push(3, [0; 4]);
        let r = c.report(true, 1.0, false);
        assert_eq!(r.ignored, 1);
        let s = &r.cells[0].channels;
        let mean = 4.0;
        let var = xs.iter().map(|&x| (f64::from(x) - mean).powi(2)).sum::<f64>() / 5.0;
        assert_eq!(s[0].n, 6);
        assert!((s[0].mean - mean).abs() < 1e-12);
        assert!((s[0].variance - var).abs() < 1e-12);
        assert!((s[1].variance - 4.0 * var).abs() < 1e-12);
        assert_eq!((s[0].min, s[0].max), (2, 6));
        assert_eq!(s[2].at_zero, 6);
        assert_eq!(s[2].variance, 0.0);
        assert!((s[PROXIMITY].mean - 1004.0).abs() < 1e-12);
        assert!((s[FC_SUM].mean - 12.0).abs() < 1e-12);
        assert!(s[0].histogram.is_none());
        // 6 samples: rank ceil(0.95 * 6) = 6, the maximum.
        assert_eq!(s[0].p95, Some(6.0));
    }

    #[test]
    fn forces_are_clamped_and_rails_counted() {
        let mut c = NoiseCollector::new(&[1]);
        c.push(0, [1023, 5000, 0, u16::MAX]);
        let r = c.report(false, 0.0, true);
        let s = &r.cells[0].channels;
        assert_eq!((s[0].at_full_scale, s[1].at_full_scale, s[1].max), (1, 1, 1023));
        assert_eq!(s[PROXIMITY].at_full_scale, 1);
        assert_eq!(s[FC_SUM].max, 2046);
        assert_eq!(s[0].histogram.as_ref().map(|h| h.total()), Some(1));
    }

    #[test]
    fn reset_forgets_everything() {
        let mut c = NoiseCollector::new(&[1, 2]);
        for i in 0..10 {
            c.push(i % 2, [i as u16; 4]);
        }
        c.push(9, [0; 4]);
        c.reset();
        let r = c.report(true, 0.0, true);
        assert_eq!(r.ignored, 0);
        for cell in &r.cells {
            for ch in &cell.channels {
                assert_eq!((ch.n, ch.max, ch.p95), (0, 0, None));
                assert_eq!(ch.histogram.as_ref().unwrap().total(), 0);
            }
        }
        // A fresh window: the samples after a reset place it again.
        c.push(0, [500, 0, 0, 0]);
        assert_eq!(c.report(true, 0.0, false).cells[0].channels[0].p95, Some(500.0));
    }

    /// The daemon keeps one NoiseCollector and `reset()`s it for each `skinctl tune`: a first
    /// collection with a touch must leave nothing behind (no coarser bins, no other window), so a
    /// second, clean collection reports what a fresh collector reports.
    #[test]
    fn a_reset_collection_is_binned_as_finely_as_a_new_one() {
        let idle = |c: &mut NoiseCollector| {
            for k in 0..1250u16 {
                let f = 4 + k % 3; // sums 13, 16, 19
                c.push(0, [f, f, f + 1, 700]);
            }
        };
        let mut fresh = NoiseCollector::new(&[1]);
        idle(&mut fresh);
        let mut reused = NoiseCollector::new(&[1]);
        reused.push(0, [700, 700, 700, 700]); // a touch in the first collection
        idle(&mut reused);
        reused.reset();
        idle(&mut reused);
        let (r, f) = (reused.report(false, 5.0, true), fresh.report(false, 5.0, true));
        assert_eq!(r.cells[0].channels[FC_SUM].p95, Some(19.0));
        assert_eq!(r, f, "a second collection after reset() differs from a fresh one");
    }

    /// A touch of one cell in the middle of an idle collection leaves that cell's force-sum P95
    /// at the noise's (it is one sample in 1251): the window does not widen for it.
    #[test]
    fn a_touch_during_the_collection_leaves_the_p95_at_the_noise() {
        let mut c = NoiseCollector::new(&[1]);
        for k in 0..1250u16 {
            if k == 600 {
                c.push(0, [700, 700, 700, 700]);
            }
            let f = 4 + k % 3;
            c.push(0, [f, f, f + 1, 700]);
        }
        let s = &c.report(false, 5.0, true).cells[0].channels[FC_SUM];
        assert_eq!((s.p95, s.max), (Some(19.0), 2100));
        assert_eq!(s.histogram.as_ref().map(|h| (h.width, h.overflow)), Some((1, 1)));
    }

    /// More than 5 % of the samples outside the window (a skin touched for much of the tune):
    /// the P95 is unknown (the proposal flags the cell as touched); the span is the noise's, the
    /// samples inside the window.
    #[test]
    fn a_skin_touched_for_much_of_the_collection_has_no_p95() {
        let mut c = NoiseCollector::new(&[1]);
        for k in 0..1000u16 {
            let f = if k % 10 == 9 { 600 } else { 4 };
            c.push(0, [f, f, f, 700]);
        }
        let s = &c.report(false, 5.0, false).cells[0].channels[FC_SUM];
        assert_eq!((s.p95, s.max, s.span), (None, 1800, Some((12, 12))));
        assert!((s.outside - 0.1).abs() < 1e-12, "{}", s.outside);
    }
}
