//! A preallocated, allocation-free log-linear histogram of nanoseconds.
//!
//! # Buckets
//!
//! Values below 2^M (M = [`MANTISSA_BITS`] = 7, i.e. below 128 ns) each get their own bucket. A
//! larger value v with leading bit e (2^e <= v < 2^(e+1)) falls into one of 2^M equal-width buckets
//! of the octave [2^e, 2^(e+1)), selected by the M bits after the leading one. The relative width of
//! a bucket is therefore at most 2^-M = 0.78 %, from 128 ns up to the full u64 range, in
//! (65 - M) * 2^M = 7424 counters (58 KiB) allocated once by [`LatencyHistogram::new`].
//!
//! # Threads
//!
//! Counters are `AtomicU64`, written by **one** recording thread (the control thread) with a
//! relaxed load + store, which is as cheap as a plain increment (no locked instruction), and read
//! by any thread at any time for a [`HistogramSnapshot`]. A snapshot taken during recording may be
//! off by the few values recorded while it was copied; it never blocks the recorder. Two threads
//! recording into the same histogram at once may lose counts (never memory safety).
//!
//! Percentiles are reported as the upper edge of the bucket that holds them, capped at the exact
//! maximum, so they never under-state the latency by more than one bucket width.

use std::sync::atomic::{AtomicU64, Ordering};

use serde::{Deserialize, Serialize};

/// Bits of sub-bucket resolution per octave.
pub const MANTISSA_BITS: u32 = 7;
const SUB: usize = 1 << MANTISSA_BITS;
/// Number of buckets.
pub const BUCKETS: usize = (65 - MANTISSA_BITS as usize) * SUB;

/// Bucket of `v`, O(1).
#[inline]
pub fn bucket_index(v: u64) -> usize {
    if v < SUB as u64 {
        return v as usize;
    }
    let e = 63 - v.leading_zeros(); // >= M
    let shift = e - MANTISSA_BITS;
    let m = ((v >> shift) as usize) - SUB; // 0..SUB
    SUB + (shift as usize) * SUB + m
}

/// The smallest and largest value in bucket `i`.
pub fn bucket_range(i: usize) -> (u64, u64) {
    if i < SUB {
        return (i as u64, i as u64);
    }
    let shift = ((i - SUB) / SUB) as u32;
    let m = ((i - SUB) % SUB) as u64;
    let lo = (SUB as u64 + m) << shift;
    let width = 1u64 << shift;
    (lo, lo.saturating_add(width - 1))
}

/// The recording side: preallocated, O(1) `record`, snapshot from any thread.
pub struct LatencyHistogram {
    counts: Box<[AtomicU64]>,
    count: AtomicU64,
    sum: AtomicU64,
    min: AtomicU64,
    max: AtomicU64,
}

impl Default for LatencyHistogram {
    fn default() -> Self {
        Self::new()
    }
}

impl std::fmt::Debug for LatencyHistogram {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LatencyHistogram").field("count", &self.count.load(Ordering::Relaxed)).finish_non_exhaustive()
    }
}

#[inline]
fn bump(a: &AtomicU64, by: u64) {
    // Single writer: load + store is enough and avoids a locked read-modify-write.
    a.store(a.load(Ordering::Relaxed).wrapping_add(by), Ordering::Relaxed);
}

impl LatencyHistogram {
    /// Allocates all buckets (the only allocation this type ever makes).
    pub fn new() -> Self {
        Self {
            counts: (0..BUCKETS).map(|_| AtomicU64::new(0)).collect(),
            count: AtomicU64::new(0),
            sum: AtomicU64::new(0),
            min: AtomicU64::new(u64::MAX),
            max: AtomicU64::new(0),
        }
    }

    /// Records one value [ns]. O(1), no allocation, no lock. One recording thread at a time.
    #[inline]
    pub fn record(&self, v: u64) {
        bump(&self.counts[bucket_index(v)], 1);
        bump(&self.count, 1);
        bump(&self.sum, v);
        if v < self.min.load(Ordering::Relaxed) {
            self.min.store(v, Ordering::Relaxed);
        }
        if v > self.max.load(Ordering::Relaxed) {
            self.max.store(v, Ordering::Relaxed);
        }
    }

    pub fn count(&self) -> u64 {
        self.count.load(Ordering::Relaxed)
    }

    pub fn max(&self) -> u64 {
        self.max.load(Ordering::Relaxed)
    }

    /// Resets all counters. Call only from the recording thread (or while nobody records).
    pub fn reset(&self) {
        for c in self.counts.iter() {
            c.store(0, Ordering::Relaxed);
        }
        self.count.store(0, Ordering::Relaxed);
        self.sum.store(0, Ordering::Relaxed);
        self.min.store(u64::MAX, Ordering::Relaxed);
        self.max.store(0, Ordering::Relaxed);
    }

    /// A copy of the counters (allocates on the caller's thread; the recorder is not disturbed).
    pub fn snapshot(&self) -> HistogramSnapshot {
        let counts: Vec<u64> = self.counts.iter().map(|c| c.load(Ordering::Relaxed)).collect();
        let count = counts.iter().sum();
        HistogramSnapshot {
            counts,
            count,
            sum: self.sum.load(Ordering::Relaxed),
            min: self.min.load(Ordering::Relaxed),
            max: self.max.load(Ordering::Relaxed),
        }
    }
}

/// A copy of a histogram's counters, for percentiles and reports.
#[derive(Debug, Clone, PartialEq)]
pub struct HistogramSnapshot {
    counts: Vec<u64>,
    count: u64,
    sum: u64,
    min: u64,
    max: u64,
}

impl HistogramSnapshot {
    pub fn count(&self) -> u64 {
        self.count
    }

    /// Largest value recorded (0 when empty).
    pub fn max(&self) -> u64 {
        self.max
    }

    /// Smallest value recorded (0 when empty).
    pub fn min(&self) -> u64 {
        if self.count == 0 { 0 } else { self.min }
    }

    pub fn mean(&self) -> f64 {
        if self.count == 0 { 0.0 } else { self.sum as f64 / self.count as f64 }
    }

    /// The value at quantile `q` in [0, 1] (upper edge of its bucket, capped at the maximum);
    /// 0 when empty.
    pub fn quantile(&self, q: f64) -> u64 {
        if self.count == 0 {
            return 0;
        }
        let q = if q.is_finite() { q.clamp(0.0, 1.0) } else { 1.0 };
        // Rank of the wanted value, 1-based: ceil(q * n), at least 1.
        let rank = ((q * self.count as f64).ceil() as u64).clamp(1, self.count);
        let mut seen = 0u64;
        for (i, &c) in self.counts.iter().enumerate() {
            seen += c;
            if seen >= rank {
                return bucket_range(i).1.min(self.max).max(self.min());
            }
        }
        self.max
    }

    /// Values recorded that are certainly above `v` (buckets entirely above it).
    pub fn count_above(&self, v: u64) -> u64 {
        let start = bucket_index(v) + 1;
        self.counts.get(start..).map_or(0, |c| c.iter().sum())
    }

    /// Non-empty buckets as `(lowest value, highest value, count)`, for plots and exports.
    pub fn buckets(&self) -> impl Iterator<Item = (u64, u64, u64)> + '_ {
        self.counts.iter().enumerate().filter(|(_, c)| **c > 0).map(|(i, &c)| {
            let (lo, hi) = bucket_range(i);
            (lo, hi, c)
        })
    }

    /// The usual latency summary.
    pub fn summary(&self) -> LatencySummary {
        LatencySummary {
            count: self.count,
            min_ns: self.min(),
            mean_ns: self.mean(),
            p50_ns: self.quantile(0.50),
            p99_ns: self.quantile(0.99),
            p999_ns: self.quantile(0.999),
            max_ns: self.max,
        }
    }

    /// Adds another snapshot's counts (e.g. to merge runs).
    pub fn merge(&mut self, other: &HistogramSnapshot) {
        for (a, b) in self.counts.iter_mut().zip(&other.counts) {
            *a += *b;
        }
        self.count += other.count;
        self.sum = self.sum.wrapping_add(other.sum);
        self.min = self.min.min(other.min);
        self.max = self.max.max(other.max);
    }
}

/// Percentiles for reports and the control socket [ns].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LatencySummary {
    pub count: u64,
    pub min_ns: u64,
    pub mean_ns: f64,
    pub p50_ns: u64,
    pub p99_ns: u64,
    pub p999_ns: u64,
    pub max_ns: u64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buckets_are_contiguous_and_narrow() {
        assert_eq!(BUCKETS, 7424);
        let mut prev_hi = None;
        for i in 0..BUCKETS {
            let (lo, hi) = bucket_range(i);
            if let Some(p) = prev_hi {
                assert_eq!(lo, p + 1, "bucket {i} starts where {} ended", i - 1);
            }
            assert_eq!(bucket_index(lo), i);
            assert_eq!(bucket_index(hi), i);
            if lo >= 128 {
                assert!(((hi - lo + 1) as f64) / (lo as f64) <= 1.0 / 128.0 + 1e-12);
            }
            prev_hi = Some(hi);
        }
        assert_eq!(prev_hi, Some(u64::MAX));
        assert_eq!(bucket_index(u64::MAX), BUCKETS - 1);
    }

    #[test]
    fn percentiles_of_a_known_distribution() {
        let h = LatencyHistogram::new();
        // 1..=100_000 ns, one each.
        for v in 1..=100_000u64 {
            h.record(v);
        }
        let s = h.snapshot();
        assert_eq!(s.count(), 100_000);
        assert_eq!((s.min(), s.max()), (1, 100_000));
        for (q, exact) in [(0.5, 50_000u64), (0.99, 99_000), (0.999, 99_900)] {
            let got = s.quantile(q);
            assert!(got >= exact, "q{q}: {got} under-states {exact}");
            assert!((got - exact) as f64 <= exact as f64 / 128.0, "q{q}: {got} vs {exact}");
        }
        assert_eq!(s.quantile(1.0), 100_000);
        assert!((s.mean() - 50_000.5).abs() < 1e-6);
        let sum = s.summary();
        assert_eq!(sum.max_ns, 100_000);
        assert_eq!(sum.p50_ns, s.quantile(0.5));
    }

    #[test]
    fn outlier_shows_in_max_and_tail_only() {
        let h = LatencyHistogram::new();
        for _ in 0..9_999 {
            h.record(40_000);
        }
        h.record(2_500_000);
        assert_eq!(h.snapshot().count_above(2_000_000), 1);
        assert_eq!(h.snapshot().count_above(39_000), 10_000);
        assert_eq!(h.snapshot().buckets().map(|b| b.2).collect::<Vec<_>>(), vec![9_999, 1]);
        let s = h.snapshot().summary();
        assert!(s.p50_ns >= 40_000 && s.p50_ns <= 40_000 + 40_000 / 128);
        assert!(s.p99_ns < 41_000);
        assert_eq!(s.max_ns, 2_500_000);
        assert_eq!(h.snapshot().quantile(0.99995), 2_500_000);
    }

    #[test]
    fn empty_reset_and_merge() {
        let h = LatencyHistogram::new();
        let e = h.snapshot();
        assert_eq!((e.count(), e.quantile(0.99), e.max(), e.min(), e.mean()), (0, 0, 0, 0, 0.0));
        h.record(5);
        h.record(u64::MAX);
        let mut a = h.snapshot();
        assert_eq!(a.quantile(1.0), u64::MAX);
        h.reset();
        assert_eq!(h.count(), 0);
        h.record(7);
        a.merge(&h.snapshot());
        assert_eq!((a.count(), a.min(), a.max()), (3, 5, u64::MAX));
        assert_eq!(a.quantile(0.0), 5);
    }
}
