//! [`SharedNoise`]: the daemon's noise collection between its ingress tasks (which feed decoded
//! samples) and the control socket (start, stop, report). Time is passed in (sans-IO).
//!
//! The ingress side never blocks: [`SharedNoise::is_collecting`] is one atomic load per frame,
//! and [`SharedNoise::push_batch`] takes the lock with `try_lock` once per batch; a batch that
//! meets the lock held (a report being copied) is dropped and counted in the report's `ignored`.
//! [`SharedNoise::report`] copies the collector under the lock and builds the JSON-bound report
//! outside it.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Mutex, TryLockError};

use crate::calibration::{NoiseCollector, NoiseReport};

#[derive(Debug)]
struct Session {
    collector: NoiseCollector,
    started_ns: Option<u64>,
    last_ns: Option<u64>,
}

#[derive(Debug)]
pub struct SharedNoise {
    collecting: AtomicBool,
    dropped_samples: AtomicU64,
    inner: Mutex<Session>,
}

impl SharedNoise {
    /// One accumulator per cell, in the cell table's order.
    pub fn new(cell_ids: &[u16]) -> Self {
        Self {
            collecting: AtomicBool::new(false),
            dropped_samples: AtomicU64::new(0),
            inner: Mutex::new(Session { collector: NoiseCollector::new(cell_ids), started_ns: None, last_ns: None }),
        }
    }

    pub fn is_collecting(&self) -> bool {
        self.collecting.load(Ordering::Acquire)
    }

    /// Forgets everything and starts collecting; elapsed time counts from the first sample.
    pub fn start(&self) {
        let mut s = self.inner.lock().unwrap_or_else(|e| e.into_inner());
        s.collector.reset();
        s.started_ns = None;
        s.last_ns = None;
        self.dropped_samples.store(0, Ordering::Relaxed);
        self.collecting.store(true, Ordering::Release);
    }

    pub fn stop(&self) {
        self.collecting.store(false, Ordering::Release);
    }

    /// Feeds samples `(cell index, [force1, force2, force3, proximity])` received at `now_ns`
    /// (the daemon's monotonic clock). Does nothing when not collecting; never blocks.
    pub fn push_batch(&self, now_ns: u64, samples: impl IntoIterator<Item = (usize, [u16; 4])>) {
        if !self.is_collecting() {
            return;
        }
        let guard = match self.inner.try_lock() {
            Ok(g) => Some(g),
            Err(TryLockError::Poisoned(p)) => Some(p.into_inner()),
            Err(TryLockError::WouldBlock) => None,
        };
        match guard {
            Some(mut s) => {
                s.started_ns.get_or_insert(now_ns);
                s.last_ns = Some(s.last_ns.map_or(now_ns, |l| l.max(now_ns)));
                for (i, raw) in samples {
                    s.collector.push(i, raw);
                }
            }
            None => {
                let n = samples.into_iter().count() as u64;
                self.dropped_samples.fetch_add(n, Ordering::Relaxed);
            }
        }
    }

    /// The statistics so far (`ignored` includes samples dropped while the lock was busy).
    pub fn report(&self, with_histograms: bool) -> NoiseReport {
        let (collector, elapsed_s) = {
            let s = self.inner.lock().unwrap_or_else(|e| e.into_inner());
            let elapsed = match (s.started_ns, s.last_ns) {
                (Some(a), Some(b)) => b.saturating_sub(a) as f64 * 1e-9,
                _ => 0.0,
            };
            (s.collector.clone(), elapsed)
        };
        let mut r = collector.report(self.is_collecting(), elapsed_s, with_histograms);
        r.ignored += self.dropped_samples.load(Ordering::Relaxed);
        r
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn collects_only_between_start_and_stop_and_times_from_the_first_sample() {
        let n = SharedNoise::new(&[1, 2]);
        n.push_batch(0, [(0, [4; 4])]);
        assert_eq!(n.report(false).cells[0].channels[0].n, 0, "not collecting yet");
        n.start();
        n.push_batch(1_000_000_000, [(0, [4, 4, 4, 600]), (1, [5, 5, 5, 610])]);
        n.push_batch(3_500_000_000, [(0, [5, 4, 4, 600]), (7, [0; 4])]);
        let r = n.report(true);
        assert!(r.collecting);
        assert_eq!(r.elapsed_s, 2.5);
        assert_eq!(r.ignored, 1);
        assert_eq!((r.cells[0].channels[0].n, r.cells[1].channels[0].n), (2, 1));
        assert!(r.cells[0].channels[0].histogram.is_some());
        n.stop();
        n.push_batch(9_000_000_000, [(0, [9; 4])]);
        let r = n.report(false);
        assert!(!r.collecting);
        assert_eq!((r.cells[0].channels[0].n, r.elapsed_s), (2, 2.5));
        n.start();
        assert_eq!(n.report(false).cells[0].channels[0].n, 0, "start forgets");
    }

    #[test]
    fn a_busy_lock_drops_and_counts_instead_of_blocking() {
        let n = SharedNoise::new(&[1]);
        n.start();
        let guard = n.inner.lock().unwrap();
        n.push_batch(5, [(0, [4; 4]), (0, [4; 4]), (0, [4; 4])]);
        drop(guard);
        n.push_batch(6, [(0, [4; 4])]);
        let r = n.report(false);
        assert_eq!((r.ignored, r.cells[0].channels[0].n), (3, 1));
    }
}
