//! The ingress task of one interface box: batched receive -> source check -> decode -> the
//! bounded SPSC queue to the control thread.
//!
//! Full-queue policy: the producer drops the newest item and counts it (`queue_drops`); the
//! control thread never waits. In event mode a dropped record is lost state, so after a drop the
//! ingress asks the box for a KEYFRAME (at most once per 100 ms) and the snapshot restores every
//! cell. A frame's records are queued only if the whole frame fits, so a drop never leaves half
//! a frame behind.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use skin_protocol::Record;

use super::commands::BoxCommander;
use crate::pipeline::SkinInput;
use crate::runtime::control_socket::SharedNoise;
use crate::runtime::doorbell::Doorbell;
use crate::runtime::net::{AsyncIngress, Source};
use crate::runtime::queue::RecordProducer;
use crate::runtime::rt::monotonic_ns;
use crate::runtime::stats::{BoxCounters, SeqEvent, SeqTracker};
use crate::skin::CellIndex;

/// Records decoded from one frame at most (a 1500-byte frame holds at most 92 DATA records).
const MAX_RECORDS: usize = 160;

/// The ingress task of one box: its socket and its frame handler.
pub struct Ingress {
    pub socket: AsyncIngress,
    pub frames: FrameHandler,
}

impl Ingress {
    /// Receives until the control thread is gone. Receive errors are logged and retried.
    pub async fn run(mut self) {
        let box_id = self.frames.box_id;
        loop {
            let frames = &mut self.frames;
            match self.socket.recv(|bytes, _source: Source| frames.on_frame(bytes, monotonic_ns())).await {
                Ok(batch) => {
                    BoxCounters::add(&self.frames.counters.foreign_sources, batch.rejected as u64);
                    BoxCounters::add(&self.frames.counters.malformed_frames, batch.malformed as u64);
                }
                Err(e) => {
                    tracing::error!(box_id, "skin ingress receive failed: {e}");
                    tokio::time::sleep(std::time::Duration::from_millis(100)).await;
                }
            }
            if self.frames.queue.is_abandoned() {
                return;
            }
        }
    }
}

/// Decodes one box's frames into the queue; everything but the socket.
pub struct FrameHandler {
    pub box_id: u16,
    pub queue: RecordProducer<SkinInput>,
    pub counters: Arc<BoxCounters>,
    pub seq: SeqTracker,
    pub index: Arc<CellIndex>,
    pub noise: Arc<SharedNoise>,
    pub commander: Arc<BoxCommander>,
    /// Newest ACKed command sequence of this box.
    pub acked: Arc<AtomicU64>,
    /// Rung after records that can change the skin state were queued (ends a rest at once).
    pub doorbell: Arc<Doorbell>,
    last_keyframe_request_ns: u64,
    records: Vec<Record>,
    noise_batch: Vec<(usize, [u16; 4])>,
}

impl FrameHandler {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        box_id: u16,
        queue: RecordProducer<SkinInput>,
        counters: Arc<BoxCounters>,
        index: Arc<CellIndex>,
        noise: Arc<SharedNoise>,
        commander: Arc<BoxCommander>,
        acked: Arc<AtomicU64>,
        doorbell: Arc<Doorbell>,
    ) -> Self {
        Self {
            box_id,
            queue,
            counters,
            seq: SeqTracker::new(64),
            index,
            noise,
            commander,
            acked,
            doorbell,
            last_keyframe_request_ns: 0,
            records: vec![Record::Unknown { kind: 0, len: 0 }; MAX_RECORDS],
            noise_batch: Vec::with_capacity(MAX_RECORDS),
        }
    }

    /// One datagram / Ethernet payload from an accepted source.
    pub fn on_frame(&mut self, bytes: &[u8], arrival_ns: u64) {
        BoxCounters::add(&self.counters.bytes, bytes.len() as u64);
        let (header, mut records) = match skin_protocol::decode(bytes) {
            Ok(v) => v,
            Err(e) => {
                BoxCounters::add(&self.counters.malformed_frames, 1);
                tracing::debug!(box_id = self.box_id, "malformed skin frame: {e:?}");
                return;
            }
        };
        if header.box_id != self.box_id {
            // A configured source speaking for another box: not ours.
            BoxCounters::add(&self.counters.foreign_sources, 1);
            return;
        }
        // decode() checked the whole record chain; only a frame with more records than any
        // 1500-byte frame can hold is left over here.
        let n = records.fill(&mut self.records);
        if records.remaining() != 0 {
            BoxCounters::add(&self.counters.malformed_frames, 1);
            return;
        }
        BoxCounters::add(&self.counters.frames, 1);
        self.counters.last_frame_ns.store(arrival_ns, Ordering::Relaxed);
        let event = self.seq.observe(header.sequence);
        self.counters.count_seq(event);
        if matches!(event, SeqEvent::Duplicate) {
            return;
        }
        let gaps = if let SeqEvent::Gap(g) = event { g } else { 0 };

        // Only records the control thread uses are queued; ACKs and unknown records end here.
        let mut queued = 0usize;
        for r in &self.records[..n] {
            match r {
                Record::Ack(a) => {
                    self.acked.fetch_max(u64::from(a.sequence), Ordering::Relaxed);
                }
                Record::Data(_) | Record::Event(_) | Record::Status(_) | Record::Keyframe(_) => queued += 1,
                Record::Command(_) | Record::Unknown { .. } => {}
            }
        }
        BoxCounters::add(&self.counters.records, n as u64);
        if self.queue.free() < queued + 1 {
            // The whole frame (its marker and its records) is dropped and counted.
            BoxCounters::add(&self.counters.queue_drops, queued as u64 + 1);
            self.request_keyframe(arrival_ns);
            return;
        }
        self.queue.push(SkinInput::Frame { box_id: self.box_id, arrival_ns, gaps });
        let collecting = self.noise.is_collecting();
        self.noise_batch.clear();
        let mut news = false;
        for r in &self.records[..n] {
            match r {
                Record::Data(s) => {
                    if collecting {
                        match self.index.get(s.cell) {
                            Some(i) => self.noise_batch.push((i, [s.force[0], s.force[1], s.force[2], s.proximity])),
                            None => BoxCounters::add(&self.counters.unknown_cells, 1),
                        }
                    } else if self.index.get(s.cell).is_none() {
                        BoxCounters::add(&self.counters.unknown_cells, 1);
                    }
                }
                Record::Event(e) if self.index.get(e.cell).is_none() => {
                    BoxCounters::add(&self.counters.unknown_cells, 1);
                }
                _ => {}
            }
            if matches!(r, Record::Data(_) | Record::Event(_) | Record::Status(_) | Record::Keyframe(_)) {
                self.queue.push(SkinInput::Record(*r));
            }
            // Heartbeats (STATUS) alone wait for the next tick; anything that may move the
            // skin state wakes a resting control loop.
            news |= matches!(r, Record::Data(_) | Record::Event(_) | Record::Keyframe(_));
        }
        if news {
            self.doorbell.ring();
        }
        if collecting && !self.noise_batch.is_empty() {
            self.noise.push_batch(arrival_ns, self.noise_batch.iter().copied());
        }
        if self.queue.take_dropped() {
            self.request_keyframe(arrival_ns);
        }
    }

    fn request_keyframe(&mut self, now_ns: u64) {
        if now_ns.saturating_sub(self.last_keyframe_request_ns) >= 100_000_000 {
            self.last_keyframe_request_ns = now_ns;
            BoxCounters::add(&self.counters.keyframe_requests, 1);
            self.commander.request_keyframe();
        }
    }
}
