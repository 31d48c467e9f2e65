//! The bounded, wait-free single-producer single-consumer record queue (ingress -> control).
//!
//! A thin wrapper over [`rtrb`] (a wait-free SPSC ring buffer, allocated once at construction)
//! that adds the daemon's full-queue policy and counters.
//!
//! # Full-queue policy
//!
//! This is the one place the policy is described; the ingress and docs/runtime.md refer here.
//!
//! The producer never waits for the consumer, and the consumer never waits for the producer.
//! What does not fit is **dropped whole, newest first, and counted** ([`QueueCounters::dropped`],
//! in items); the items already queued stay in order. Dropping the newest keeps the queue
//! single-producer/single-consumer (dropping the oldest would need the producer to pop, which
//! rtrb's SPSC contract forbids). Two ways to push:
//!
//! - [`RecordProducer::push_all`]: a batch of `n` items goes in whole or not at all (one check of
//!   the free slots, one commit). The skin ingress pushes each frame so, its `Frame` marker and
//!   its records: the queue only ever holds whole frames (none is dropped in part). The control
//!   thread drains at most `DRAIN_PER_TICK` items per box per tick, so after a backlog a tick may
//!   take the first part of a frame and the next tick the rest. The ingress counts each dropped frame in the box's `queue_drops` (frames) and, since in event
//!   mode a dropped frame is lost skin state (a cell only sends again when its value changes by
//!   more than F_z,e,th, Alg. 5), asks the box for a keyframe (a snapshot of every cell).
//! - [`RecordProducer::push`]: one item; when the queue is full it is dropped and `false`
//!   returned (the trace recorder's rows).
//!
//! In data mode a dropped sample is replaced by the cell's next sample one period later.
//!
//! The consumer drains at most a given number of records per tick ([`RecordConsumer::drain`]) so
//! that a flood cannot make one tick take unbounded time; what is left is taken on the next tick.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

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
    /// Items accepted into the queue.
    pub fn pushed(&self) -> u64 {
        self.pushed.load(Ordering::Relaxed)
    }
    /// Items dropped because the queue was full (a batch of [`RecordProducer::push_all`] counts
    /// all its items).
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }
    /// Items taken out by the consumer.
    pub fn popped(&self) -> u64 {
        self.popped.load(Ordering::Relaxed)
    }
}

/// Creates a queue holding at most `capacity` records (allocated here, once).
pub fn record_queue<T: Send>(capacity: usize) -> (RecordProducer<T>, RecordConsumer<T>) {
    let (producer, consumer) = rtrb::RingBuffer::new(capacity.max(1));
    let counters = Arc::new(QueueCounters::default());
    (RecordProducer { inner: producer, counters: counters.clone() }, RecordConsumer { inner: consumer, counters })
}

/// The ingress end.
pub struct RecordProducer<T> {
    inner: rtrb::Producer<T>,
    counters: Arc<QueueCounters>,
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
                false
            }
        }
    }

    /// Pushes the `n` items of `items` whole, or none of them when fewer than `n` slots are free:
    /// then the `n` are counted as dropped and `false` returned (the full-queue policy above).
    /// `items` should yield `n` items; extra ones are not taken, missing ones leave the batch
    /// shorter. Wait-free, one commit for the batch, never allocates.
    pub fn push_all(&mut self, n: usize, items: impl IntoIterator<Item = T>) -> bool {
        match self.inner.write_chunk_uninit(n) {
            Ok(chunk) => {
                let pushed = chunk.fill_from_iter(items);
                bump(&self.counters.pushed, pushed as u64);
                true
            }
            Err(rtrb::chunks::ChunkError::TooFewSlots(_)) => {
                bump(&self.counters.dropped, n as u64);
                false
            }
        }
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
        let mut got = Vec::new();
        assert_eq!(c.drain(usize::MAX, |r| got.push(r)), 4);
        assert_eq!(got, vec![0, 1, 2, 3], "queued records kept, newest dropped");
        assert!(p.push(5));
        assert_eq!(c.pop(), Some(5));
        assert_eq!(c.pop(), None);
        assert_eq!(k.popped(), 5);
    }

    /// A batch goes in whole or not at all, and across the ring's wrap-around.
    #[test]
    fn push_all_takes_a_whole_batch_or_none_of_it() {
        let (mut p, mut c) = record_queue::<u32>(8);
        assert!(p.push_all(5, 0..5));
        assert!(!p.push_all(4, 10..14), "3 slots free: none of the 4 is pushed");
        let k = p.counters();
        assert_eq!((k.pushed(), k.dropped()), (5, 4));
        assert!(p.push_all(3, 20..23), "exactly the free slots");
        let mut got = Vec::new();
        c.drain(usize::MAX, |r| got.push(r));
        assert_eq!(got, [0, 1, 2, 3, 4, 20, 21, 22]);
        assert!(p.push_all(8, 30..38), "an empty queue takes its capacity, wrapping round");
        got.clear();
        c.drain(usize::MAX, |r| got.push(r));
        assert_eq!(got, (30..38).collect::<Vec<_>>());
        assert_eq!((k.pushed(), k.dropped(), k.popped()), (16, 4, 16));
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
