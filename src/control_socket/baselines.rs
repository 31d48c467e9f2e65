//! [`BaselineSlot`]: per-cell baselines from `set_baselines`, handed to the control thread at a
//! tick boundary, whole. The same sequence lock as [`super::ParamsSlot`], over `4 x cells` atomic
//! words allocated once; the control thread copies into its own preallocated table.

use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering, fence};
use std::sync::{Arc, Mutex};

use super::proto::CellBaseline;

const READ_ATTEMPTS: usize = 8;

#[derive(Debug)]
pub struct BaselineSlot {
    seq: AtomicU64,
    words: Vec<AtomicU64>,
    /// Cell id -> index in the controller's cell table.
    index: HashMap<u16, usize>,
    writer: Mutex<()>,
}

impl BaselineSlot {
    /// `ids[i]` and `initial[i]` describe cell index i (the cell table's order).
    pub fn new(ids: &[u16], initial: &[[f64; 4]]) -> Self {
        let words = (0..ids.len())
            .flat_map(|i| initial.get(i).copied().unwrap_or_default())
            .map(|v| AtomicU64::new(v.to_bits()))
            .collect();
        let index = ids.iter().enumerate().map(|(i, &id)| (id, i)).collect();
        Self { seq: AtomicU64::new(0), words, index, writer: Mutex::new(()) }
    }

    pub fn cells(&self) -> usize {
        self.words.len() / 4
    }

    /// Applies some cells' new baselines as one new version. Unknown ids refuse the whole update.
    pub fn publish(&self, cells: &[CellBaseline]) -> Result<u64, String> {
        let unknown: Vec<u16> = cells.iter().filter(|c| !self.index.contains_key(&c.id)).map(|c| c.id).collect();
        if !unknown.is_empty() {
            return Err(format!("unknown cell id(s) {unknown:?}: nothing changed"));
        }
        let _w = self.writer.lock().unwrap_or_else(|e| e.into_inner());
        let s = self.seq.load(Ordering::Relaxed);
        self.seq.store(s + 1, Ordering::Relaxed);
        fence(Ordering::Release);
        for c in cells {
            let i = self.index[&c.id];
            for (k, v) in c.baseline.iter().enumerate() {
                self.words[4 * i + k].store(v.to_bits(), Ordering::Relaxed);
            }
        }
        self.seq.store(s + 2, Ordering::Release);
        Ok((s + 2) / 2)
    }

    pub fn version(&self) -> u64 {
        self.seq.load(Ordering::Acquire) / 2
    }

    /// Copies the whole table into `out` (`out.len()` must be `cells()`); the version copied, or
    /// `None` when writes kept disturbing the copy (then `out` may be partly overwritten: callers
    /// copy into a scratch table, see [`BaselineReader`]).
    fn try_copy(&self, out: &mut [[f64; 4]]) -> Option<u64> {
        if out.len() != self.cells() {
            return None;
        }
        for _ in 0..READ_ATTEMPTS {
            let s1 = self.seq.load(Ordering::Acquire);
            if s1 & 1 == 1 {
                std::hint::spin_loop();
                continue;
            }
            for (i, cell) in out.iter_mut().enumerate() {
                for (k, v) in cell.iter_mut().enumerate() {
                    *v = f64::from_bits(self.words[4 * i + k].load(Ordering::Relaxed));
                }
            }
            fence(Ordering::Acquire);
            if self.seq.load(Ordering::Relaxed) == s1 {
                return Some(s1 / 2);
            }
        }
        None
    }
}

/// The control thread's side: `poll()` at the start of a tick; when it returns true, `table()`
/// holds the new baselines (index = cell index). Allocates only in `new`.
#[derive(Debug)]
pub struct BaselineReader {
    slot: Arc<BaselineSlot>,
    version: u64,
    table: Vec<[f64; 4]>,
    scratch: Vec<[f64; 4]>,
}

impl BaselineReader {
    pub fn new(slot: Arc<BaselineSlot>) -> Self {
        let n = slot.cells();
        let mut r = Self { slot, version: u64::MAX, table: vec![[0.0; 4]; n], scratch: vec![[0.0; 4]; n] };
        // Wait out a write in progress at construction (not on the tick).
        while !r.poll() {
            std::thread::yield_now();
        }
        r
    }

    /// True when a newer table was copied in.
    pub fn poll(&mut self) -> bool {
        if self.slot.version() == self.version {
            return false;
        }
        match self.slot.try_copy(&mut self.scratch) {
            Some(v) if v != self.version => {
                std::mem::swap(&mut self.table, &mut self.scratch);
                self.version = v;
                true
            }
            _ => false,
        }
    }

    pub fn table(&self) -> &[[f64; 4]] {
        &self.table
    }
}

#[cfg(test)]
mod tests {
    use std::sync::atomic::AtomicBool;

    use super::*;

    #[test]
    fn updates_by_id_and_refuses_unknown_ids() {
        let slot = Arc::new(BaselineSlot::new(&[10, 20, 30], &[[0.004; 4], [0.005; 4], [0.006; 4]]));
        let mut r = BaselineReader::new(slot.clone());
        assert_eq!(r.table()[1], [0.005; 4]);
        assert!(!r.poll());
        let e =
            slot.publish(&[CellBaseline { id: 20, baseline: [0.1; 4] }, CellBaseline { id: 99, baseline: [0.2; 4] }]);
        assert!(e.unwrap_err().contains("[99]"));
        assert!(!r.poll(), "a refused update publishes nothing");
        assert_eq!(slot.publish(&[CellBaseline { id: 30, baseline: [0.1, 0.2, 0.3, 0.4] }]), Ok(1));
        assert!(r.poll());
        assert_eq!(r.table(), &[[0.004; 4], [0.005; 4], [0.1, 0.2, 0.3, 0.4]]);
        assert!(!r.poll());
    }

    /// A writer publishes tables in which every word equals the update's number; the reader must
    /// only ever see uniform tables.
    #[test]
    fn concurrent_updates_never_tear() {
        let ids: Vec<u16> = (1..=253).collect();
        let slot = Arc::new(BaselineSlot::new(&ids, &vec![[0.0; 4]; 253]));
        let stop = Arc::new(AtomicBool::new(false));
        let reader = {
            let (slot, stop) = (slot.clone(), stop.clone());
            std::thread::spawn(move || {
                let mut r = BaselineReader::new(slot);
                let mut seen = 0;
                while !stop.load(Ordering::Relaxed) {
                    if r.poll() {
                        let first = r.table()[0][0];
                        assert!(r.table().iter().flatten().all(|&v| v == first), "torn table");
                        seen += 1;
                    }
                }
                seen
            })
        };
        for n in 1..=1000u32 {
            let cells: Vec<CellBaseline> =
                ids.iter().map(|&id| CellBaseline { id, baseline: [f64::from(n); 4] }).collect();
            slot.publish(&cells).unwrap();
        }
        stop.store(true, Ordering::Relaxed);
        reader.join().unwrap();
        assert_eq!(slot.version(), 1000);
    }
}
