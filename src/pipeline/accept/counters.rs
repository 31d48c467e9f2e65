//! Per-box ingress counters and the sequence-gap tracker.
//!
//! [`BoxCounters`] are relaxed atomics: the ingress task of one box, their only writer,
//! increments them; the control-socket task reads a [`BoxCountersSnapshot`] (serde) at any time.
//! Counters only grow.
//!
//! The sequence numbers they count are classified by [`super::sequence::SeqTracker`].

use std::sync::atomic::{AtomicU64, Ordering};

use serde::{Deserialize, Serialize};

use super::sequence::SeqEvent;

/// The ingress counters of one interface box.
#[derive(Debug, Default)]
pub struct BoxCounters {
    pub frames: AtomicU64,
    pub records: AtomicU64,
    pub bytes: AtomicU64,
    pub malformed_frames: AtomicU64,
    pub foreign_sources: AtomicU64,
    pub unknown_cells: AtomicU64,
    /// Records of a type this version does not know, skipped by their length (SPEC.md 5); in the
    /// frames applied (as `records`).
    pub unknown_records: AtomicU64,
    /// Frames (counted in `frames`) whose header sets reserved flag bits (SPEC.md 5). Either
    /// counter above 0: the box speaks a later protocol version than this daemon.
    pub unknown_flags: AtomicU64,
    /// Frames lost: sequence numbers skipped (SPEC.md 3.3: [`SeqEvent::gaps`]).
    pub sequence_gaps: AtomicU64,
    /// Frames received again (the newest, or a late one already applied): not applied.
    pub duplicates: AtomicU64,
    /// Late (reordered) frames inside the sequence window: applied where newer than a cell's state.
    pub reordered: AtomicU64,
    /// Frames outside the sequence window (stale, or far ahead): not applied.
    pub out_of_window: AtomicU64,
    /// New sequences started without RESTART (a run of frames outside the window).
    pub resyncs: AtomicU64,
    /// Frames with RESTART, and resyncs behind the newest (the box restarted its counter).
    pub restarts: AtomicU64,
    /// ACKs naming a COMMAND sequence this daemon never sent (or long forgot): not taken for an
    /// answer.
    pub unsolicited_acks: AtomicU64,
    /// Frames dropped whole because the queue to the control thread could not take them
    /// (runtime::queue's full-queue policy).
    pub queue_drops: AtomicU64,
    /// Datagrams the kernel dropped on this box's socket before skind read them (receive buffer
    /// full; from any source, SO_RXQ_OVFL).
    pub kernel_drops: AtomicU64,
    /// Frames in which the box flagged OVERFLOW (it dropped records itself).
    pub box_overflows: AtomicU64,
    /// Keyframe requests sent because event-mode state may have been lost (a sequence gap, a
    /// box overflow, a kernel or queue drop).
    pub keyframe_requests: AtomicU64,
    /// SET_MODE sent again because the box streamed in another mode than commanded, or
    /// restarted (and so forgot the command).
    pub mode_resends: AtomicU64,
    /// Arrival of the newest frame counted in `frames` [ns, monotonic]; 0: none yet.
    pub last_frame_ns: AtomicU64,
    /// Records of the counted frames by kind, indexed by [`RecordKind`].
    pub kinds: [AtomicU64; RecordKind::COUNT],
}

/// What a record from a box is, for [`BoxCounters::kinds`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RecordKind {
    Data,
    ForceEvent,
    ProximityEvent,
    /// An event of a modality the controller does not use (acceleration, temperature, unknown):
    /// the daemon asks the boxes for none (`pipeline::EVENT_MODALITIES`).
    OtherEvent,
    Keyframe,
    Heartbeat,
}

impl RecordKind {
    pub const COUNT: usize = 6;

    /// The kind of a box -> PC record; `None` for ACKs, commands and unknown records.
    pub fn of(r: &skin_protocol::Record) -> Option<RecordKind> {
        use skin_protocol::{Modality, Record};
        Some(match r {
            Record::Data(_) => RecordKind::Data,
            Record::Event(e) => match e.modality {
                Modality::Force => RecordKind::ForceEvent,
                Modality::Proximity => RecordKind::ProximityEvent,
                _ => RecordKind::OtherEvent,
            },
            Record::Keyframe(_) => RecordKind::Keyframe,
            Record::Status(_) => RecordKind::Heartbeat,
            Record::Ack(_) | Record::Command(_) | Record::Unknown { .. } => return None,
        })
    }
}

/// [`BoxCounters::kinds`] as numbers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct RecordKinds {
    pub data: u64,
    pub force_events: u64,
    pub proximity_events: u64,
    /// Events of modalities the controller does not use; 0 unless a box ignores the event mask.
    pub other_events: u64,
    pub keyframes: u64,
    pub heartbeats: u64,
}

impl std::fmt::Display for RecordKinds {
    /// `data 0, force events 12, proximity events 40, other events 0, keyframe 253, heartbeats 10`
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "data {}, force events {}, proximity events {}, other events {}, keyframe {}, heartbeats {}",
            self.data, self.force_events, self.proximity_events, self.other_events, self.keyframes, self.heartbeats
        )
    }
}

impl BoxCounters {
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds `n` to a counter. A box's counters have one writer, its ingress task (a task never
    /// runs on two threads at once), so this is a relaxed load and store, not a locked
    /// read-modify-write (as the queue's counters); readers see every value it stores.
    #[inline]
    pub fn add(counter: &AtomicU64, n: u64) {
        counter.store(counter.load(Ordering::Relaxed).wrapping_add(n), Ordering::Relaxed);
    }

    /// Accounts for one [`SeqEvent`].
    pub fn count_seq(&self, e: SeqEvent) {
        match e {
            SeqEvent::First | SeqEvent::InOrder => {}
            SeqEvent::Gap(n) => Self::add(&self.sequence_gaps, u64::from(n)),
            SeqEvent::Duplicate => Self::add(&self.duplicates, 1),
            SeqEvent::Late => Self::add(&self.reordered, 1),
            SeqEvent::OutOfWindow => Self::add(&self.out_of_window, 1),
            SeqEvent::Resync { lost } => {
                Self::add(&self.resyncs, 1);
                match lost {
                    Some(n) => Self::add(&self.sequence_gaps, u64::from(n)),
                    None => Self::add(&self.restarts, 1),
                }
            }
        }
    }

    pub fn snapshot(&self, box_id: u16) -> BoxCountersSnapshot {
        let l = |a: &AtomicU64| a.load(Ordering::Relaxed);
        BoxCountersSnapshot {
            box_id,
            frames: l(&self.frames),
            records: l(&self.records),
            bytes: l(&self.bytes),
            malformed_frames: l(&self.malformed_frames),
            foreign_sources: l(&self.foreign_sources),
            unknown_cells: l(&self.unknown_cells),
            unknown_records: l(&self.unknown_records),
            unknown_flags: l(&self.unknown_flags),
            sequence_gaps: l(&self.sequence_gaps),
            duplicates: l(&self.duplicates),
            reordered: l(&self.reordered),
            out_of_window: l(&self.out_of_window),
            resyncs: l(&self.resyncs),
            restarts: l(&self.restarts),
            unsolicited_acks: l(&self.unsolicited_acks),
            queue_drops: l(&self.queue_drops),
            kernel_drops: l(&self.kernel_drops),
            box_overflows: l(&self.box_overflows),
            keyframe_requests: l(&self.keyframe_requests),
            mode_resends: l(&self.mode_resends),
            last_frame_ns: l(&self.last_frame_ns),
            kinds: self.kinds(),
        }
    }

    pub fn kinds(&self) -> RecordKinds {
        let k = |kind: RecordKind| self.kinds[kind as usize].load(Ordering::Relaxed);
        RecordKinds {
            data: k(RecordKind::Data),
            force_events: k(RecordKind::ForceEvent),
            proximity_events: k(RecordKind::ProximityEvent),
            other_events: k(RecordKind::OtherEvent),
            keyframes: k(RecordKind::Keyframe),
            heartbeats: k(RecordKind::Heartbeat),
        }
    }
}

/// A copy of [`BoxCounters`] for the control socket and reports. On the control socket it is
/// part of each box's status (`control_socket::BoxStatus`), spelt `id` and `malformed` there; a
/// field an older daemon does not send reads as 0.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct BoxCountersSnapshot {
    #[serde(rename = "id")]
    pub box_id: u16,
    pub frames: u64,
    pub records: u64,
    pub bytes: u64,
    #[serde(rename = "malformed")]
    pub malformed_frames: u64,
    pub foreign_sources: u64,
    pub unknown_cells: u64,
    #[serde(default)]
    pub unknown_records: u64,
    #[serde(default)]
    pub unknown_flags: u64,
    pub sequence_gaps: u64,
    pub duplicates: u64,
    pub reordered: u64,
    #[serde(default)]
    pub out_of_window: u64,
    #[serde(default)]
    pub resyncs: u64,
    pub restarts: u64,
    #[serde(default)]
    pub unsolicited_acks: u64,
    pub queue_drops: u64,
    #[serde(default)]
    pub kernel_drops: u64,
    #[serde(default)]
    pub box_overflows: u64,
    pub keyframe_requests: u64,
    #[serde(default)]
    pub mode_resends: u64,
    /// Arrival of the newest frame [ns, monotonic]; 0: none yet. Not sent: the status says how
    /// long ago instead (`last_heard_ms`).
    #[serde(skip)]
    pub last_frame_ns: u64,
    #[serde(default)]
    pub kinds: RecordKinds,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counters_accumulate_and_serialise() {
        let c = BoxCounters::new();
        let mut t = super::super::sequence::SeqTracker::new();
        for s in [1u32, 2, 5, 5, 4, 9, 0xFFFF_0000] {
            c.count_seq(t.observe(s));
            BoxCounters::add(&c.frames, 1);
        }
        BoxCounters::add(&c.bytes, 1500);
        let s = c.snapshot(7);
        assert_eq!((s.box_id, s.frames, s.bytes), (7, 7, 1500));
        assert_eq!((s.sequence_gaps, s.duplicates, s.reordered, s.out_of_window), (2 + 3, 1, 1, 1));
        let json = serde_json::to_string(&s).unwrap();
        assert!(json.contains("\"sequence_gaps\":5"), "{json}");
        let back: BoxCountersSnapshot = serde_json::from_str(&json).unwrap();
        assert_eq!(back, s);
    }
}
