//! The bounded, wait-free single-producer single-consumer record queue (ingress -> control).
//!
//! A thin wrapper over [`rtrb`] (a wait-free SPSC ring buffer, allocated once at construction)
//! that adds the daemon's full-queue policy and counters.
//!
//! # Full-queue policy
//!
//! The producer (the ingress task of one box) never waits for the consumer (the control thread):
//! when the queue is full, [`RecordProducer::push`] **drops the newest record** (the one being
//! pushed), counts it and returns `false`. The records already queued stay in order. Dropping the
//! newest keeps the queue single-producer/single-consumer (dropping the oldest would need the
//! producer to pop, which rtrb's SPSC contract forbids) and never blocks either side.
//!
//! What a drop costs depends on the skin mode:
//!
//! - **Data mode**: every cell is re-sent every sample period (4 ms at 250 Hz), so a dropped
//!   sample is replaced by the next one; the drop is counted and nothing else is needed.
//! - **Event mode**: a cell only sends when its value changed by more than F_z,e,th (Alg. 5), so a
//!   dropped event loses state: the control thread would keep the cell's old value until the
//!   cell changes again. After a drop the ingress must therefore ask the box for a keyframe (a
//!   full snapshot of every cell). [`RecordProducer::take_dropped`] returns `true` once per burst
//!   of drops ("dropped since the last check") and clears the flag, so the ingress sends exactly
//!   one keyframe request per burst.
//!
//! The consumer drains at most a given number of records per tick ([`RecordConsumer::drain`]) so
//! that a flood cannot make one tick take unbounded time; what is left is taken on the next tick.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

/// Single-writer increment (see [`QueueCounters`]).
#[inline]
fn bump(a: &AtomicU64, by: u64) {
    a.store(a.load(Ordering::Relaxed).wrapping_add(by), Ordering::Relaxed);
}

/// Counters shared by both ends of one queue (read by the stats reader at any time). Each counter
/// has one writer (`pushed`/`dropped`: the producer, `popped`: the consumer), so it is updated with
/// a relaxed load + store instead of a locked read-modify-write.
#[derive(Debug, Default)]
pub struct QueueCounters {
    pushed: AtomicU64,
    dropped: AtomicU64,
    popped: AtomicU64,
}

impl QueueCounters {
    /// Records accepted into the queue.
    pub fn pushed(&self) -> u64 {
        self.pushed.load(Ordering::Relaxed)
    }
    /// Records dropped because the queue was full.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }
    /// Records taken out by the consumer.
    pub fn popped(&self) -> u64 {
        self.popped.load(Ordering::Relaxed)
    }
}

/// Creates a queue holding at most `capacity` records (allocated here, once).
pub fn record_queue<T: Send>(capacity: usize) -> (RecordProducer<T>, RecordConsumer<T>) {
    let (producer, consumer) = rtrb::RingBuffer::new(capacity.max(1));
    let counters = Arc::new(QueueCounters::default());
    let dropped_flag = Arc::new(AtomicBool::new(false));
    (
        RecordProducer { inner: producer, counters: counters.clone(), dropped_flag: dropped_flag.clone() },
        RecordConsumer { inner: consumer, counters, dropped_flag },
    )
}

/// The ingress end.
pub struct RecordProducer<T> {
    inner: rtrb::Producer<T>,
    counters: Arc<QueueCounters>,
    dropped_flag: Arc<AtomicBool>,
}

impl<T> RecordProducer<T> {
    /// Pushes `record`; if the queue is full the record is dropped, counted and `false` returned.
    /// Wait-free, never allocates.
    pub fn push(&mut self, record: T) -> bool {
        match self.inner.push(record) {
            Ok(()) => {
                bump(&self.counters.pushed, 1);
                true
            }
            Err(rtrb::PushError::Full(_)) => {
                bump(&self.counters.dropped, 1);
                self.dropped_flag.store(true, Ordering::Relaxed);
                false
            }
        }
    }

    /// `true` if a record was dropped since the last call (then clears the flag). In event mode
    /// the ingress answers `true` with a keyframe request to the box.
    pub fn take_dropped(&mut self) -> bool {
        self.dropped_flag.swap(false, Ordering::Relaxed)
    }

    /// Free slots right now.
    pub fn free(&self) -> usize {
        self.inner.slots()
    }

    pub fn capacity(&self) -> usize {
        self.inner.buffer().capacity()
    }

    /// `true` once the consumer is gone (the control thread stopped).
    pub fn is_abandoned(&self) -> bool {
        self.inner.is_abandoned()
    }

    pub fn counters(&self) -> Arc<QueueCounters> {
        self.counters.clone()
    }
}

/// The control-thread end.
pub struct RecordConsumer<T> {
    inner: rtrb::Consumer<T>,
    counters: Arc<QueueCounters>,
    dropped_flag: Arc<AtomicBool>,
}

impl<T> RecordConsumer<T> {
    /// One record, if any. Wait-free.
    pub fn pop(&mut self) -> Option<T> {
        let r = self.inner.pop().ok();
        if r.is_some() {
            bump(&self.counters.popped, 1);
        }
        r
    }

    /// Hands at most `max` queued records to `f` in arrival order; returns how many. Wait-free
    /// and bounded: a flood is spread over several ticks.
    pub fn drain(&mut self, max: usize, mut f: impl FnMut(T)) -> usize {
        let n = self.inner.slots().min(max);
        for _ in 0..n {
            match self.inner.pop() {
                Ok(r) => f(r),
                Err(_) => unreachable_pop(),
            }
        }
        if n > 0 {
            bump(&self.counters.popped, n as u64);
        }
        n
    }

    /// Records waiting now.
    pub fn len(&self) -> usize {
        self.inner.slots()
    }

    pub fn is_empty(&self) -> bool {
        self.inner.is_empty()
    }

    /// `true` if the producer dropped a record that nobody has acknowledged through
    /// [`RecordProducer::take_dropped`] yet (does not clear the flag).
    pub fn drop_pending(&self) -> bool {
        self.dropped_flag.load(Ordering::Relaxed)
    }

    /// `true` once the producer is gone (the ingress task ended).
    pub fn is_abandoned(&self) -> bool {
        self.inner.is_abandoned()
    }

    pub fn counters(&self) -> Arc<QueueCounters> {
        self.counters.clone()
    }
}

/// `slots()` counted records that only this consumer can remove, so pop cannot fail here.
#[cold]
fn unreachable_pop() {
    debug_assert!(false, "SPSC pop failed after slots() reported records");
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn full_queue_drops_newest_and_counts() {
        let (mut p, mut c) = record_queue::<u32>(4);
        assert_eq!(p.capacity(), 4);
        for i in 0..4 {
            assert!(p.push(i));
        }
        assert!(!p.push(100));
        assert!(!p.push(101));
        let k = p.counters();
        assert_eq!((k.pushed(), k.dropped()), (4, 2));
        assert!(c.drop_pending());
        assert!(p.take_dropped());
        assert!(!p.take_dropped(), "flag is per burst");
        let mut got = Vec::new();
        assert_eq!(c.drain(usize::MAX, |r| got.push(r)), 4);
        assert_eq!(got, vec![0, 1, 2, 3], "queued records kept, newest dropped");
        assert!(p.push(5));
        assert!(!p.take_dropped());
        assert_eq!(c.pop(), Some(5));
        assert_eq!(c.pop(), None);
        assert_eq!(k.popped(), 5);
    }

    #[test]
    fn drain_is_bounded_and_ordered() {
        let (mut p, mut c) = record_queue::<u32>(16);
        for i in 0..10 {
            p.push(i);
        }
        let mut got = Vec::new();
        assert_eq!(c.drain(3, |r| got.push(r)), 3);
        assert_eq!(c.len(), 7);
        assert_eq!(c.drain(100, |r| got.push(r)), 7);
        assert_eq!(got, (0..10).collect::<Vec<_>>());
        assert!(c.is_empty());
        drop(p);
        assert!(c.is_abandoned());
    }
}
