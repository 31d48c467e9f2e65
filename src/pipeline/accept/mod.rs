//! Frame acceptance of one interface box: which of its decoded frames are applied, and the
//! records each one gives. One implementation, used by the daemon's ingress
//! (`daemon::ingress`) and by the replay (`replay::Replayer`), so that a replay decides
//! as the daemon decides.
//!
//! For a frame whose header names the box ([`FrameAcceptor::accept`]):
//!
//! 1. Records: the records the PC uses (DATA, EVENT, STATUS, KEYFRAME, ACK) are kept in at most
//!    [`MAX_RECORDS`] preallocated slots; records of unknown types (SPEC.md 5) and COMMAND records
//!    (PC -> box, nothing for the PC) take no slot, so any number of them costs no good record.
//!    More used records than [`MAX_RECORDS`] only fit a frame longer than a 1500-byte MTU allows
//!    (SPEC.md 2): that frame is malformed and nothing of it is used.
//! 2. Sequence (SPEC.md 3.3, [`SeqTracker`]): a frame with RESTART starts the box's sequence
//!    afresh (no gap, no duplicate; the same RESTART frame again is a duplicate); a duplicate or
//!    a frame outside the sequence window is counted and not applied; a gap is counted and
//!    reported; a late frame is applied with its own [`Accepted::order`], so the skin state
//!    applies its records only where they are newer than what a cell holds.
//! 3. Counting into the box's [`BoxCounters`]: frames, frames with reserved flag bits
//!    (`unknown_flags`), restarts, sequence events, box overflows; for an applied frame its
//!    records, their kinds and its records of unknown types (`unknown_records`), the two counters
//!    SPEC.md 5 names: they show a box that speaks a later protocol version.

pub mod counters;
pub mod sequence;

use skin_protocol::{Flags, FrameHeader, Mode, Record, Records};

use crate::skin::SkinMode;
use counters::{BoxCounters, RecordKind};
use sequence::{SeqEvent, SeqTracker};

/// Box -> PC records kept from one frame at most: EVENT, 10 bytes, is the shortest of them, so a
/// 1500-byte frame holds (1500 - 20) / 10 = 148.
pub const MAX_RECORDS: usize = skin_protocol::EVENTS_PER_ETHERNET_FRAME;

/// Why a frame is not applied.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refused {
    /// More used records than [`MAX_RECORDS`] (counted in `malformed_frames`).
    TooManyRecords,
    /// A frame received before (counted in `duplicates`).
    Duplicate,
    /// A frame outside the sequence window: stale, or far ahead (counted in `out_of_window`).
    OutOfWindow,
    /// A frame with the COMMAND flag: a PC's frame to a box (SPEC 3.2: the PC ignores them; a
    /// capture of the skin network holds skind's own), counted in `foreign_sources`. Its sequence
    /// is the PC's, so it must not reach the box's sequence tracker.
    CommandFrame,
}

/// What an applied frame says besides its records.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Accepted {
    /// Frames lost just before this one, inside the sequence window (a gap, not a silence). The
    /// frames lost before a resync are counted in `sequence_gaps` but not here: the box was
    /// silent for longer than the window, which the silence and heartbeat checks report, and a
    /// box that comes back is no gap storm.
    pub gaps: u32,
    /// The frame starts a new sequence without RESTART (SPEC.md 3.3's resync).
    pub resynced: bool,
    /// The frame carries RESTART: the box (re)started and forgot every command.
    pub restarted: bool,
    /// The box flagged OVERFLOW: it dropped records itself.
    pub overflow: bool,
    /// The frame's place in the box's sending order ([`SeqTracker::order_of`]): larger is newer,
    /// across restarts too.
    pub order: u64,
    /// A late (reordered) frame: older than the newest frame applied before it.
    pub late: bool,
}

impl Accepted {
    /// Frames of the box may have been lost before this one (a gap or the box's overflow).
    pub fn frames_lost(&self) -> bool {
        self.gaps > 0 || self.overflow || self.resynced
    }
}

/// Sequence state and record slots of one box; allocates only in [`FrameAcceptor::new`].
pub struct FrameAcceptor {
    seq: SeqTracker,
    /// Sequence and timestamp of the RESTART frame that started the current sequence: the same
    /// frame again (a network duplicate) must not start it once more.
    restart_frame: Option<(u32, u64)>,
    records: Vec<Record>,
    kept: usize,
}

impl Default for FrameAcceptor {
    fn default() -> Self {
        Self::new()
    }
}

impl FrameAcceptor {
    pub fn new() -> Self {
        Self {
            seq: SeqTracker::new(),
            restart_frame: None,
            records: vec![Record::Unknown { kind: 0, len: 0 }; MAX_RECORDS],
            kept: 0,
        }
    }

    /// Decides on one decoded frame of this box (the caller checked the header's box id) and
    /// counts it into `counters`. On `Ok` the frame's used records are [`records`](Self::records).
    pub fn accept(
        &mut self,
        header: &FrameHeader,
        mut records: Records<'_>,
        counters: &BoxCounters,
        arrival_ns: u64,
    ) -> Result<Accepted, Refused> {
        self.kept = 0;
        if header.flags.contains(Flags::COMMAND) {
            BoxCounters::add(&counters.foreign_sources, 1);
            return Err(Refused::CommandFrame);
        }
        let total = records.remaining();
        let mut unknown = 0u64;
        let used = |r: &Record| {
            unknown += u64::from(matches!(r, Record::Unknown { .. }));
            is_used(r)
        };
        let Some(kept) = records.fill_kept(&mut self.records, used) else {
            BoxCounters::add(&counters.malformed_frames, 1);
            return Err(Refused::TooManyRecords);
        };
        BoxCounters::add(&counters.frames, 1);
        if header.flags.unknown_bits() != 0 {
            BoxCounters::add(&counters.unknown_flags, 1);
        }
        counters.last_frame_ns.store(arrival_ns, std::sync::atomic::Ordering::Relaxed);
        // SPEC 3.3: a frame with RESTART starts the box's sequence afresh (no gap, no duplicate),
        // unless it is the frame that started the current one, received again.
        let this_frame = (header.sequence, header.timestamp_ns);
        let restarted = header.flags.contains(Flags::RESTART) && self.restart_frame != Some(this_frame);
        if restarted {
            self.seq.restart();
            self.restart_frame = Some(this_frame);
            BoxCounters::add(&counters.restarts, 1);
        }
        let event = self.seq.observe(header.sequence);
        counters.count_seq(event);
        match event {
            SeqEvent::Duplicate => return Err(Refused::Duplicate),
            SeqEvent::OutOfWindow => return Err(Refused::OutOfWindow),
            _ => {}
        }
        let overflow = header.flags.contains(Flags::OVERFLOW);
        if overflow {
            BoxCounters::add(&counters.box_overflows, 1);
        }
        self.kept = kept;
        BoxCounters::add(&counters.records, u64::from(total));
        if unknown > 0 {
            BoxCounters::add(&counters.unknown_records, unknown);
        }
        let mut kinds = [0u64; RecordKind::COUNT];
        for r in self.records() {
            if let Some(k) = RecordKind::of(r) {
                kinds[k as usize] += 1;
            }
        }
        for (counter, &k) in counters.kinds.iter().zip(&kinds) {
            if k > 0 {
                BoxCounters::add(counter, k);
            }
        }
        let order = self.seq.order_of(event, header.sequence);
        let restarted = restarted || matches!(event, SeqEvent::Resync { lost: None });
        let (gaps, resynced) = match event {
            SeqEvent::Gap(n) => (n, false),
            SeqEvent::Resync { .. } => (0, true),
            _ => (0, false),
        };
        Ok(Accepted { gaps, resynced, restarted, overflow, order, late: event == SeqEvent::Late })
    }

    /// The used records of the frame last accepted (empty after a refused one), in frame order.
    pub fn records(&self) -> &[Record] {
        &self.records[..self.kept]
    }

    /// The first mode other than `commanded` that the accepted frame's records show their cells
    /// in (DATA, EVENT, or the mode a KEYFRAME names): the box streams in another mode.
    pub fn other_mode(&self, commanded: SkinMode) -> Option<SkinMode> {
        self.records().iter().filter_map(record_mode).find(|&m| m != commanded)
    }
}

/// The records the PC uses from a box's frame.
fn is_used(r: &Record) -> bool {
    matches!(r, Record::Data(_) | Record::Event(_) | Record::Status(_) | Record::Keyframe(_) | Record::Ack(_))
}

/// The mode a record shows its cell in (DATA, EVENT, or the mode a KEYFRAME names); `None` for
/// records that tell nothing about it.
fn record_mode(r: &Record) -> Option<SkinMode> {
    match r {
        Record::Data(_) => Some(SkinMode::Data),
        Record::Event(_) => Some(SkinMode::Event),
        Record::Keyframe(k) => match k.mode {
            Mode::Data => Some(SkinMode::Data),
            Mode::Event => Some(SkinMode::Event),
            Mode::Unknown(_) => None,
        },
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use skin_protocol::{CellSample, Modality, Status};

    use super::*;

    fn frame(sequence: u32, flags: Flags, records: &[Record]) -> Vec<u8> {
        let header = FrameHeader { flags, box_id: 1, sequence, timestamp_ns: 0, record_count: 0 };
        let mut buf = [0u8; 1500];
        let n = skin_protocol::emit_frame(&header, records, &mut buf).unwrap();
        buf[..n].to_vec()
    }

    fn accept(a: &mut FrameAcceptor, c: &BoxCounters, bytes: &[u8]) -> Result<Accepted, Refused> {
        let (header, records) = skin_protocol::decode(bytes).unwrap();
        a.accept(&header, records, c, 1)
    }

    /// The most EVENT records a 1500-byte frame holds are all kept; one more used record than
    /// the slots (only in a frame longer than the MTU) makes the frame malformed.
    #[test]
    fn a_full_ethernet_frame_of_events_is_kept_and_a_longer_one_refused() {
        let (mut a, c) = (FrameAcceptor::new(), BoxCounters::new());
        let event = Record::Event(skin_protocol::Event { cell: 3, modality: Modality::Force, ..Default::default() });
        let full = frame(0, Flags::NONE, &[event; MAX_RECORDS]);
        assert_eq!(full.len(), 1500);
        assert!(accept(&mut a, &c, &full).is_ok());
        assert_eq!(a.records().len(), 148);
        let header = FrameHeader { box_id: 1, sequence: 1, ..Default::default() };
        let mut buf = [0u8; 1600];
        let n = skin_protocol::emit_frame(&header, &[event; MAX_RECORDS + 1], &mut buf).unwrap();
        assert_eq!(accept(&mut a, &c, &buf[..n]), Err(Refused::TooManyRecords));
        assert!(a.records().is_empty());
        let s = c.snapshot(1);
        assert_eq!((s.frames, s.records, s.malformed_frames, s.kinds.force_events), (1, 148, 1, 148));
    }

    #[test]
    fn a_restart_frame_starts_the_sequence_afresh_and_a_duplicate_is_refused() {
        let (mut a, c) = (FrameAcceptor::new(), BoxCounters::new());
        let status = [Record::Status(Status::default())];
        for seq in 0..10 {
            assert!(accept(&mut a, &c, &frame(seq, Flags::NONE, &status)).is_ok());
        }
        let restart = accept(&mut a, &c, &frame(0, Flags::RESTART, &status)).unwrap();
        assert_eq!((restart.gaps, restart.restarted, restart.overflow, restart.late), (0, true, false, false));
        for seq in 1..10 {
            assert!(accept(&mut a, &c, &frame(seq, Flags::NONE, &status)).is_ok(), "frame {seq} after the restart");
        }
        assert_eq!(accept(&mut a, &c, &frame(9, Flags::NONE, &status)), Err(Refused::Duplicate));
        let gap = accept(&mut a, &c, &frame(12, Flags::OVERFLOW, &status)).unwrap();
        assert_eq!((gap.gaps, gap.overflow, gap.frames_lost()), (2, true, true));
        let s = c.snapshot(1);
        assert_eq!((s.frames, s.restarts, s.duplicates, s.sequence_gaps, s.box_overflows), (22, 1, 1, 2, 1));
        assert_eq!(s.kinds.heartbeats, 21, "the duplicate's records are not counted");
    }

    /// A capture of the skin network holds skind's own commands (source port 50100, the PC's
    /// sequence 1, 2, ...). Taken as the box's, one would reset its sequence and fake thousands of
    /// lost frames at the next box frame (a gap storm).
    #[test]
    fn a_pcs_command_frame_is_refused_and_leaves_the_boxs_sequence_alone() {
        let (mut a, c) = (FrameAcceptor::new(), BoxCounters::new());
        let status = [Record::Status(Status::default())];
        for seq in 5000..5010 {
            assert!(accept(&mut a, &c, &frame(seq, Flags::NONE, &status)).is_ok());
        }
        let request = [Record::Command(skin_protocol::Command::RequestKeyframe { cell: skin_protocol::ALL_CELLS })];
        assert_eq!(accept(&mut a, &c, &frame(2, Flags::COMMAND, &request)), Err(Refused::CommandFrame));
        assert!(a.records().is_empty());
        assert_eq!(accept(&mut a, &c, &frame(5010, Flags::NONE, &status)).unwrap().gaps, 0);
        let s = c.snapshot(1);
        assert_eq!((s.frames, s.foreign_sources, s.sequence_gaps, s.restarts), (11, 1, 0, 0));
    }

    /// SPEC.md 3.3: a single frame far behind or far ahead is not newer and not a gap; it is
    /// counted, not applied, and the box's own next frame is in order.
    #[test]
    fn a_stray_frame_far_behind_or_ahead_is_out_of_the_window_and_changes_nothing() {
        let (mut a, c) = (FrameAcceptor::new(), BoxCounters::new());
        let status = [Record::Status(Status::default())];
        for seq in 10_000..10_010 {
            assert!(accept(&mut a, &c, &frame(seq, Flags::NONE, &status)).is_ok());
        }
        for stray in [10_009 - 5000, 10_009u32.wrapping_add((1 << 31) - 2), 10_009 + 66] {
            assert_eq!(accept(&mut a, &c, &frame(stray, Flags::NONE, &status)), Err(Refused::OutOfWindow));
            assert!(a.records().is_empty());
        }
        let next = accept(&mut a, &c, &frame(10_010, Flags::NONE, &status)).unwrap();
        assert_eq!((next.gaps, next.late, next.restarted), (0, false, false));
        let s = c.snapshot(1);
        assert_eq!((s.out_of_window, s.sequence_gaps, s.restarts, s.resyncs, s.duplicates), (3, 0, 0, 0, 0));
        assert_eq!(s.kinds.heartbeats, 11, "the stray frames' records are not counted");
    }

    /// A late frame is applied with an order below the newest's, once; the same RESTART frame
    /// received twice starts the sequence once.
    #[test]
    fn a_late_frame_is_ordered_before_the_newest_and_a_repeated_restart_frame_is_a_duplicate() {
        let (mut a, c) = (FrameAcceptor::new(), BoxCounters::new());
        let status = [Record::Status(Status::default())];
        let first = accept(&mut a, &c, &frame(0, Flags::RESTART, &status)).unwrap();
        let o: Vec<u64> =
            [1u32, 2, 4].iter().map(|&s| accept(&mut a, &c, &frame(s, Flags::NONE, &status)).unwrap().order).collect();
        let late = accept(&mut a, &c, &frame(3, Flags::NONE, &status)).unwrap();
        assert!(late.late && late.order > o[1] && late.order < o[2], "{late:?} {o:?}");
        assert_eq!(accept(&mut a, &c, &frame(3, Flags::NONE, &status)), Err(Refused::Duplicate));
        assert_eq!(accept(&mut a, &c, &frame(0, Flags::RESTART, &status)), Err(Refused::Duplicate));
        assert!(first.order < o[0]);
        // A new boot's RESTART frame (another timestamp) does start it again.
        let header = FrameHeader { flags: Flags::RESTART, box_id: 1, sequence: 0, timestamp_ns: 9, record_count: 0 };
        let mut buf = [0u8; 64];
        let n = skin_protocol::emit_frame(&header, &status, &mut buf).unwrap();
        let reboot = accept(&mut a, &c, &buf[..n]).unwrap();
        assert!(reboot.restarted && reboot.order > o[2]);
        let s = c.snapshot(1);
        assert_eq!((s.restarts, s.duplicates, s.reordered), (2, 2, 1));
    }

    #[test]
    fn the_other_mode_is_what_the_records_show() {
        let (mut a, c) = (FrameAcceptor::new(), BoxCounters::new());
        let data = Record::Data(CellSample { cell: 1, ..Default::default() });
        accept(&mut a, &c, &frame(0, Flags::NONE, &[Record::Status(Status::default()), data])).unwrap();
        assert_eq!((a.other_mode(SkinMode::Event), a.other_mode(SkinMode::Data)), (Some(SkinMode::Data), None));
    }
}
