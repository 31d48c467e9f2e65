//! Per-box skin freshness: when each configured interface box was last heard (a frame, and in
//! event mode a heartbeat), and which box is the stalest.
//!
//! The supervisor's skin checks (skin silence in data mode, missed heartbeats in event mode)
//! must see the *stalest* box: with two boxes, the newest frame over both would hide a box that
//! went silent, and the skin it serves would be blind without a fault. A box not heard yet is
//! reported as such, so the daemon does not become Ready before every box has spoken.

use crate::skin::SkinMode;

/// One box's newest signals [ns].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct BoxFreshness {
    id: u16,
    last_frame_ns: Option<u64>,
    last_heartbeat_ns: Option<u64>,
}

/// The stalest box for one mode's freshness signal.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Stalest {
    pub box_id: u16,
    /// Its newest signal (a frame in data mode, a heartbeat in event mode); None: not heard yet.
    pub last_ns: Option<u64>,
}

/// Freshness of every configured box, allocated once.
#[derive(Debug, Clone)]
pub struct SkinFreshness {
    boxes: Vec<BoxFreshness>,
}

impl SkinFreshness {
    /// One entry per configured box id (duplicates are kept once).
    pub fn new(box_ids: impl IntoIterator<Item = u16>) -> Self {
        let mut boxes: Vec<BoxFreshness> = Vec::new();
        for id in box_ids {
            if !boxes.iter().any(|b| b.id == id) {
                boxes.push(BoxFreshness { id, last_frame_ns: None, last_heartbeat_ns: None });
            }
        }
        Self { boxes }
    }

    /// A frame of `box_id` arrived at `arrival_ns`. A box that is not configured (the ingress
    /// drops those; a replayed stream may carry one) changes nothing.
    pub fn on_frame(&mut self, box_id: u16, arrival_ns: u64) {
        if let Some(b) = self.boxes.iter_mut().find(|b| b.id == box_id) {
            b.last_frame_ns = Some(b.last_frame_ns.map_or(arrival_ns, |t| t.max(arrival_ns)));
        }
    }

    /// A heartbeat (STATUS record) of `box_id`'s frame that arrived at `arrival_ns`: the box is
    /// named with it, since a drain may end inside a frame and its heartbeat then comes after
    /// another box's frame.
    pub fn on_heartbeat_of(&mut self, box_id: u16, arrival_ns: u64) {
        if let Some(b) = self.boxes.iter_mut().find(|b| b.id == box_id) {
            b.last_heartbeat_ns = Some(b.last_heartbeat_ns.map_or(arrival_ns, |t| t.max(arrival_ns)));
        }
    }

    /// Switching into event mode: every box's heartbeat counts from its newest frame, so the
    /// switch does not fault on heartbeats that data mode never needed.
    pub fn entering_event_mode(&mut self) {
        for b in &mut self.boxes {
            b.last_heartbeat_ns = b.last_heartbeat_ns.max(b.last_frame_ns);
        }
    }

    /// The box whose `mode` signal is the oldest (a box not heard yet first; ties: the first
    /// configured); None when no box is configured.
    pub fn stalest(&self, mode: SkinMode) -> Option<Stalest> {
        let signal = |b: &BoxFreshness| match mode {
            SkinMode::Data => b.last_frame_ns,
            SkinMode::Event => b.last_heartbeat_ns,
        };
        // Option's order puts None (not heard yet) before every Some.
        self.boxes.iter().min_by_key(|b| signal(b)).map(|b| Stalest { box_id: b.id, last_ns: signal(b) })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_stalest_box_is_reported_and_a_silent_box_is_not_hidden_by_a_talking_one() {
        let mut f = SkinFreshness::new([1, 2]);
        assert_eq!(f.stalest(SkinMode::Data), Some(Stalest { box_id: 1, last_ns: None }));
        f.on_frame(1, 100);
        assert_eq!(f.stalest(SkinMode::Data), Some(Stalest { box_id: 2, last_ns: None }), "box 2 not heard yet");
        f.on_frame(2, 150);
        f.on_frame(1, 400);
        f.on_frame(1, 300); // late frame: the newest stays
        assert_eq!(f.stalest(SkinMode::Data), Some(Stalest { box_id: 2, last_ns: Some(150) }));
        f.on_frame(9, 500); // not configured
        assert_eq!(f.stalest(SkinMode::Data), Some(Stalest { box_id: 2, last_ns: Some(150) }));
    }

    #[test]
    fn heartbeats_belong_to_the_frame_that_carried_them() {
        let mut f = SkinFreshness::new([1, 2]);
        f.on_frame(1, 100);
        f.on_heartbeat_of(1, 100);
        f.on_frame(2, 120);
        assert_eq!(f.stalest(SkinMode::Event), Some(Stalest { box_id: 2, last_ns: None }));
        f.on_heartbeat_of(2, 120);
        f.on_frame(1, 200); // frame without a heartbeat
        assert_eq!(f.stalest(SkinMode::Event), Some(Stalest { box_id: 1, last_ns: Some(100) }));
        f.on_heartbeat_of(1, 90); // a late frame's heartbeat: the newest stays
        assert_eq!(f.stalest(SkinMode::Event), Some(Stalest { box_id: 1, last_ns: Some(100) }));
        f.entering_event_mode();
        assert_eq!(f.stalest(SkinMode::Event), Some(Stalest { box_id: 2, last_ns: Some(120) }));
        f.on_frame(9, 300); // an unknown box's heartbeat is nobody's
        f.on_heartbeat_of(9, 300);
        assert_eq!(f.stalest(SkinMode::Event), Some(Stalest { box_id: 2, last_ns: Some(120) }));
    }

    #[test]
    fn no_box_no_stalest() {
        assert_eq!(SkinFreshness::new([]).stalest(SkinMode::Data), None);
    }
}
