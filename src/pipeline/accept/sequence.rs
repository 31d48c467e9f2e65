//! Sequence tracking of one box's frames (SPEC.md 3.3), as plain arithmetic: no clock, no
//! allocation.
//!
//! [`SeqTracker::observe`] classifies each frame's 32-bit sequence number against the newest one
//! seen and gives every frame it lets through its **order**: a 64-bit number that grows with the
//! box's sending order and across its restarts, so that the skin state can tell which of two
//! frames is newer (a late frame never overrides what a newer one set, `pipeline::SkinState`).
//!
//! With d = (seq - newest) mod 2^32 and W = [`SEQUENCE_WINDOW`]:
//!
//! | d | event | applied | order |
//! |---|---|---|---|
//! | 1 | [`SeqEvent::InOrder`] | yes | newest's + 1 |
//! | 2 ..= W + 1 | [`SeqEvent::Gap`]`(d - 1)`: d - 1 frames lost | yes | newest's + d |
//! | 0, or 1 ..= W behind and already received | [`SeqEvent::Duplicate`] | no | |
//! | 1 ..= W behind, not received yet | [`SeqEvent::Late`] (reordered) | yes | newest's - behind |
//! | anything else | [`SeqEvent::OutOfWindow`] | no | |
//!
//! A frame out of the window neither moves the newest number nor counts gaps: one stray frame,
//! however far ahead or behind, changes nothing. The sequence starts anew only
//! - on a frame with RESTART ([`SeqTracker::restart`]), or
//! - on a **resync**: [`RESYNC_FRAMES`] frames out of the window in a row, each 1 ..= W + 1 ahead
//!   of the one before, with no frame inside the window between them ([`SeqEvent::Resync`]; a
//!   box that rebooted while its RESTART frame was lost, or came back after losing more than W
//!   frames). Only the last of them is applied. A resync ahead of the newest counts the frames
//!   between as lost; one behind it is counted as a restart.

/// Frames behind the newest that still count as late (reordered) rather than out of the window,
/// and the largest jump ahead that counts as a gap (SPEC.md 3.3): 64 frames, 85 ms of a 253-cell
/// box in data mode (750 frames/s), 6 s of an idle box in event mode.
pub use skin_protocol::SEQUENCE_WINDOW;

/// Frames out of the window in a row that start a new sequence without RESTART.
pub const RESYNC_FRAMES: u32 = 4;

/// How one frame's sequence number relates to the stream seen before it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SeqEvent {
    /// The first frame seen (or the first after a RESTART).
    First,
    /// newest + 1.
    InOrder,
    /// newest + 1 + n: n frames were skipped (lost, or still to come late).
    Gap(u32),
    /// The newest again, or a late frame received before: not applied.
    Duplicate,
    /// Behind the newest by 1 ..= [`SEQUENCE_WINDOW`] and not received before: a reordered
    /// frame. It is applied where it is newer than what a cell holds. Its number was counted as
    /// part of a gap when the newer frame came; gaps are not subtracted again (they count what
    /// was missing when the newer frame arrived).
    Late,
    /// Outside the window: not applied, and the newest stays.
    OutOfWindow,
    /// The [`RESYNC_FRAMES`]th frame out of the window in a row: the sequence starts anew here.
    /// `lost`: frames skipped between the newest and this run when it lies ahead; `None` when it
    /// lies behind (the box restarted its counter).
    Resync { lost: Option<u32> },
}

impl SeqEvent {
    /// Whether the frame's records are applied.
    pub fn applied(self) -> bool {
        !matches!(self, SeqEvent::Duplicate | SeqEvent::OutOfWindow)
    }

    /// Frames lost before this one, as counted in `sequence_gaps`.
    pub fn gaps(self) -> u32 {
        match self {
            SeqEvent::Gap(n) | SeqEvent::Resync { lost: Some(n) } => n,
            _ => 0,
        }
    }
}

/// A run of frames out of the window that may become the new sequence.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Candidate {
    /// The run's first sequence number and its newest.
    first: u32,
    last: u32,
    frames: u32,
}

/// Tracks one box's stream: the newest sequence number, which of the [`SEQUENCE_WINDOW`] before
/// it were received, and the order of the newest.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SeqTracker {
    newest: Option<u32>,
    /// Bit i set: newest - 1 - i was received.
    received: u64,
    /// How far behind the newest the current sequence reaches (at most [`SEQUENCE_WINDOW`]):
    /// frames further behind are older than its start (a RESTART or a resync).
    history: u32,
    /// Order of the newest frame; 0 before the first.
    order: u64,
    candidate: Option<Candidate>,
}

impl SeqTracker {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn newest(&self) -> Option<u32> {
        self.newest
    }

    /// The order of the frame last observed when it was applied (see the module documentation);
    /// it only grows.
    pub fn order(&self) -> u64 {
        self.order
    }

    /// The order a frame classified `event` gets: [`Self::order`] for the newest, less for a late
    /// frame. Call right after [`Self::observe`].
    pub fn order_of(&self, event: SeqEvent, seq: u32) -> u64 {
        match (event, self.newest) {
            (SeqEvent::Late, Some(newest)) => self.order - u64::from(newest.wrapping_sub(seq)),
            _ => self.order,
        }
    }

    /// A frame with RESTART: the box (re)started its counter. The next [`Self::observe`] is
    /// [`SeqEvent::First`], with an order above every order given before.
    pub fn restart(&mut self) {
        self.newest = None;
    }

    /// Classifies `seq` and updates the stream.
    pub fn observe(&mut self, seq: u32) -> SeqEvent {
        let Some(newest) = self.newest else {
            self.start(seq);
            return SeqEvent::First;
        };
        let ahead = seq.wrapping_sub(newest);
        let behind = newest.wrapping_sub(seq);
        if behind == 0 {
            self.candidate = None;
            return SeqEvent::Duplicate;
        }
        if (1..=SEQUENCE_WINDOW + 1).contains(&ahead) {
            self.candidate = None;
            self.advance(seq, ahead);
            return if ahead == 1 { SeqEvent::InOrder } else { SeqEvent::Gap(ahead - 1) };
        }
        if behind <= self.history {
            self.candidate = None;
            let bit = 1u64 << (behind - 1);
            if self.received & bit != 0 {
                return SeqEvent::Duplicate;
            }
            self.received |= bit;
            return SeqEvent::Late;
        }
        self.out_of_window(newest, seq)
    }

    /// A frame outside the window: the candidate run grows, or a new one starts.
    fn out_of_window(&mut self, newest: u32, seq: u32) -> SeqEvent {
        let run = match self.candidate {
            Some(c) if (1..=SEQUENCE_WINDOW + 1).contains(&seq.wrapping_sub(c.last)) => {
                Candidate { last: seq, frames: c.frames + 1, ..c }
            }
            _ => Candidate { first: seq, last: seq, frames: 1 },
        };
        if run.frames < RESYNC_FRAMES {
            self.candidate = Some(run);
            return SeqEvent::OutOfWindow;
        }
        let d = run.first.wrapping_sub(newest);
        let lost = (d < 1 << 31).then(|| d - 1);
        self.start(seq);
        SeqEvent::Resync { lost }
    }

    /// A new sequence starts at `seq`: nothing behind it belongs to it.
    fn start(&mut self, seq: u32) {
        self.newest = Some(seq);
        self.received = 0;
        self.history = 0;
        self.candidate = None;
        self.order += 1;
    }

    /// The newest moves `ahead` numbers forward to `seq`.
    fn advance(&mut self, seq: u32, ahead: u32) {
        // The old newest becomes bit ahead - 1; the numbers skipped were not received.
        let kept = if ahead >= 64 { 0 } else { self.received << ahead };
        let old_newest = if ahead <= 64 { 1u64 << (ahead - 1) } else { 0 };
        self.received = kept | old_newest;
        self.history = (self.history + ahead).min(SEQUENCE_WINDOW);
        self.newest = Some(seq);
        self.order += u64::from(ahead);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn observe_all(t: &mut SeqTracker, seqs: &[u32]) -> Vec<SeqEvent> {
        seqs.iter().map(|&s| t.observe(s)).collect()
    }

    #[test]
    fn in_order_gap_duplicate_late() {
        let mut t = SeqTracker::new();
        assert_eq!(t.observe(10), SeqEvent::First);
        assert_eq!(t.observe(11), SeqEvent::InOrder);
        assert_eq!(t.observe(11), SeqEvent::Duplicate);
        assert_eq!(t.observe(15), SeqEvent::Gap(3));
        let o15 = t.order();
        assert_eq!(t.observe(13), SeqEvent::Late);
        assert_eq!(t.order_of(SeqEvent::Late, 13), o15 - 2);
        assert_eq!(t.observe(13), SeqEvent::Duplicate, "a late frame received twice");
        assert_eq!(t.observe(11), SeqEvent::Duplicate, "received before the gap");
        assert_eq!(t.observe(14), SeqEvent::Late);
        assert_eq!(t.newest(), Some(15));
        assert_eq!(t.observe(16), SeqEvent::InOrder);
        assert_eq!(t.order(), o15 + 1);
    }

    #[test]
    fn wraps_around_u32() {
        let mut t = SeqTracker::new();
        t.observe(u32::MAX - 1);
        assert_eq!(t.observe(u32::MAX), SeqEvent::InOrder);
        assert_eq!(t.observe(0), SeqEvent::InOrder);
        assert_eq!(t.observe(3), SeqEvent::Gap(2));
        assert_eq!(t.observe(u32::MAX), SeqEvent::Duplicate);
        assert_eq!(t.observe(1), SeqEvent::Late);
        assert_eq!(t.newest(), Some(3));
        let mut t = SeqTracker::new();
        t.observe(u32::MAX - 2);
        assert_eq!(t.observe(1), SeqEvent::Gap(3));
    }

    /// The window's edges: 64 behind is late, 65 out of it; 65 ahead is a gap of 64, 66 out.
    #[test]
    fn the_window_is_exactly_sequence_window_frames_each_way() {
        let mut t = SeqTracker::new();
        observe_all(&mut t, &[930, 990, 1000]);
        assert_eq!(t.observe(1000 - SEQUENCE_WINDOW), SeqEvent::Late);
        assert_eq!(t.observe(1000 - SEQUENCE_WINDOW - 1), SeqEvent::OutOfWindow);
        assert_eq!(t.observe(1000 + SEQUENCE_WINDOW + 2), SeqEvent::OutOfWindow);
        assert_eq!(t.observe(1000 + SEQUENCE_WINDOW + 1), SeqEvent::Gap(SEQUENCE_WINDOW));
        // After a jump of 65 the old newest is out of the window, the number after it is late.
        assert_eq!(t.observe(1000), SeqEvent::OutOfWindow);
        assert_eq!(t.observe(1001), SeqEvent::Late);
        assert_eq!(t.observe(1001), SeqEvent::Duplicate);
    }

    /// One stray frame, however far off, is neither a gap nor a restart and leaves the stream
    /// as it was (SPEC.md 3.3).
    #[test]
    fn a_single_stray_frame_changes_nothing() {
        for stray in [5000u32.wrapping_neg(), (1 << 31) - 2, 1 << 31, 100, 1 << 20] {
            let mut t = SeqTracker::new();
            t.observe(10_000);
            let order = t.order();
            assert_eq!(t.observe(10_000u32.wrapping_add(stray)), SeqEvent::OutOfWindow, "stray {stray}");
            assert_eq!((t.newest(), t.order()), (Some(10_000), order));
            assert_eq!(t.observe(10_001), SeqEvent::InOrder);
        }
    }

    #[test]
    fn a_run_out_of_the_window_resyncs_and_a_frame_inside_breaks_the_run() {
        let mut t = SeqTracker::new();
        t.observe(7);
        let before = t.order();
        // Three far frames, then the real stream: no resync.
        let ev = observe_all(&mut t, &[90_000, 90_001, 90_002, 8, 90_003]);
        assert_eq!(
            ev,
            [
                SeqEvent::OutOfWindow,
                SeqEvent::OutOfWindow,
                SeqEvent::OutOfWindow,
                SeqEvent::InOrder,
                SeqEvent::OutOfWindow
            ]
        );
        // Four in a row (a loss inside the run is fine): the sequence starts anew, ahead.
        let ev = observe_all(&mut t, &[90_004, 90_006, 90_007]);
        assert_eq!(ev[2], SeqEvent::Resync { lost: Some(90_003 - 8 - 1) });
        assert_eq!(t.newest(), Some(90_007));
        assert!(t.order() > before);
        assert_eq!(t.observe(90_008), SeqEvent::InOrder);
        // A box that restarted its counter without the RESTART frame: a resync behind.
        let ev = observe_all(&mut t, &[0, 1, 2, 3]);
        assert_eq!(
            ev,
            [SeqEvent::OutOfWindow, SeqEvent::OutOfWindow, SeqEvent::OutOfWindow, SeqEvent::Resync { lost: None }]
        );
        assert_eq!(ev[3].gaps(), 0);
        // Frames scattered out of the window never form a run.
        let mut t = SeqTracker::new();
        t.observe(0);
        let ev = observe_all(&mut t, &[1 << 20, 1 << 21, 1 << 22, 1 << 23, 1 << 24]);
        assert!(ev.iter().all(|e| *e == SeqEvent::OutOfWindow), "{ev:?}");
    }

    #[test]
    fn a_restart_starts_afresh_with_a_higher_order() {
        let mut t = SeqTracker::new();
        observe_all(&mut t, &[100, 101, 102]);
        let before = t.order();
        t.restart();
        assert_eq!(t.observe(0), SeqEvent::First);
        assert!(t.order() > before);
        assert_eq!(t.observe(1), SeqEvent::InOrder);
        assert_eq!(t.observe(101), SeqEvent::OutOfWindow, "the old counter's frames are out of the window");
        // Behind the restart's first frame is older than the new sequence, not late.
        let mut t = SeqTracker::new();
        observe_all(&mut t, &[100, 101]);
        t.restart();
        assert_eq!(
            observe_all(&mut t, &[10, 12, 11, 9]),
            [SeqEvent::First, SeqEvent::Gap(1), SeqEvent::Late, SeqEvent::OutOfWindow]
        );
    }

    /// Property: the order of every applied frame is unique, and it is larger than every earlier
    /// applied frame's unless that frame is a late one.
    #[test]
    fn orders_are_unique_and_grow_with_the_newest() {
        let mut rng = 0x2545_f491_4f6c_dd1du64;
        let mut t = SeqTracker::new();
        let mut seen = std::collections::HashSet::new();
        let mut seq = 0u32;
        for _ in 0..20_000 {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            let r = (rng % 100) as u32;
            let s = match r {
                0..=79 => {
                    seq = seq.wrapping_add(1 + (r % 3));
                    seq
                }
                80..=94 => seq.wrapping_sub(r % 70),
                95..=98 => (rng >> 32) as u32,
                _ => {
                    t.restart();
                    seq = (rng >> 40) as u32;
                    seq
                }
            };
            let newest_before = t.order();
            let e = t.observe(s);
            if e.applied() {
                let o = t.order_of(e, s);
                assert!(seen.insert(o), "order {o} given twice ({e:?})");
                if e != SeqEvent::Late {
                    assert!(o > newest_before, "{e:?}");
                } else {
                    assert!(o < newest_before);
                }
            }
        }
    }
}
