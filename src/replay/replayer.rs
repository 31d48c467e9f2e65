//! The replay engine: frames are accepted as the daemon's ingress accepts them, by the same
//! [`FrameAcceptor`] (src/pipeline/accept/mod.rs: source box check, the record limit, RESTART,
//! sequence gaps and duplicates; only DATA / EVENT / STATUS / KEYFRAME records reach the
//! pipeline, a frame's records follow its `Frame` item), the newest robot state is held as the
//! RTDE latest-value slot holds it, and every tick runs [`Pipeline::tick`] at the virtual time
//! given. What the replay cannot do is command a box: a frame whose records show another mode
//! than the replay's (where the daemon sends SET_MODE again) is counted in `other_mode_frames`.

use std::collections::VecDeque;

use skin_protocol::Record;

use super::{CommandSample, Timed};
use crate::pipeline::PipelineParams;
use crate::pipeline::accept::FrameAcceptor;
use crate::pipeline::accept::counters::BoxCounters;
use crate::pipeline::{Pipeline, RobotInput, SkinInput, TickInput};
use crate::skin::SkinMode;

/// What the replay's ingress did (the daemon's box counters, summed over boxes).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReplayCounters {
    pub frames: u64,
    pub records: u64,
    pub malformed_frames: u64,
    /// Frames whose header names a box that is not configured.
    pub foreign_sources: u64,
    pub sequence_gaps: u64,
    pub duplicates: u64,
    /// Late frames inside the sequence window (applied where newer), and frames outside it (not
    /// applied), SPEC.md 3.3.
    pub reordered: u64,
    pub out_of_window: u64,
    /// Records of unknown types and frames with reserved flag bits (SPEC.md 5).
    pub unknown_records: u64,
    pub unknown_flags: u64,
    /// Frames with RESTART (the box's sequence starts afresh).
    pub restarts: u64,
    /// Frames the box flagged OVERFLOW.
    pub box_overflows: u64,
    /// Frames whose records show another mode than the replay's (the daemon would command the box
    /// again).
    pub other_mode_frames: u64,
    pub robot_states: u64,
    pub ticks: u64,
}

/// One configured box: its acceptance state and its counters.
struct BoxStream {
    id: u16,
    accept: FrameAcceptor,
    counters: BoxCounters,
}

pub struct Replayer {
    pipeline: Pipeline,
    mode: SkinMode,
    boxes: Vec<BoxStream>,
    pending: VecDeque<Timed>,
    robot: Option<RobotInput>,
    counters: ReplayCounters,
}

impl Replayer {
    /// A pipeline of `params` in `mode`, and a frame acceptor per configured box.
    pub fn new(params: &PipelineParams, mode: SkinMode) -> Self {
        Self {
            pipeline: Pipeline::new(params, mode, false),
            mode,
            boxes: params
                .skin
                .boxes
                .iter()
                .map(|b| BoxStream { id: b.id, accept: FrameAcceptor::new(), counters: BoxCounters::new() })
                .collect(),
            pending: VecDeque::new(),
            robot: None,
            counters: ReplayCounters::default(),
        }
    }

    /// Queues one input. Inputs must come in non-decreasing arrival order; one that arrives
    /// earlier than its predecessor is applied with it (as a real queue would).
    pub fn push(&mut self, item: Timed) {
        self.pending.push_back(item);
    }

    /// Applies every queued input that has arrived by `now_ns`, then runs one tick.
    pub fn tick(&mut self, now_ns: u64) -> CommandSample {
        while self.pending.front().is_some_and(|i| i.arrival_ns() <= now_ns) {
            match self.pending.pop_front() {
                Some(Timed::Skin { arrival_ns, bytes }) => self.on_frame(&bytes, arrival_ns),
                Some(Timed::Robot(r)) => {
                    self.counters.robot_states += 1;
                    self.robot = Some(r);
                }
                None => break,
            }
        }
        self.counters.ticks += 1;
        let out = self.pipeline.tick(&TickInput { now_ns, robot: self.robot, rtde_connected: true, overruns: 0 });
        CommandSample { t_ns: now_ns, qd_cmd: out.qd_cmd, stop: out.stop_program, tau_skin: out.tau_skin }
    }

    fn on_frame(&mut self, bytes: &[u8], arrival_ns: u64) {
        let Ok((header, records)) = skin_protocol::decode(bytes) else {
            self.counters.malformed_frames += 1;
            return;
        };
        let Some(b) = self.boxes.iter_mut().find(|b| b.id == header.box_id) else {
            self.counters.foreign_sources += 1;
            return;
        };
        let Ok(frame) = b.accept.accept(&header, records, &b.counters, arrival_ns) else {
            return; // a duplicate, out of the sequence window, or too many records: counted
        };
        if b.accept.other_mode(self.mode).is_some() {
            self.counters.other_mode_frames += 1;
        }
        self.pipeline.on_skin(&SkinInput::Frame {
            box_id: header.box_id,
            arrival_ns,
            gaps: frame.gaps,
            order: frame.order,
        });
        for r in b.accept.records() {
            if matches!(r, Record::Data(_) | Record::Event(_) | Record::Status(_) | Record::Keyframe(_)) {
                self.pipeline.on_skin(&SkinInput::Record(*r));
            }
        }
    }

    pub fn pipeline(&self) -> &Pipeline {
        &self.pipeline
    }

    /// The replay's own counters and the box counters, summed over boxes.
    pub fn counters(&self) -> ReplayCounters {
        let mut c = self.counters;
        for b in &self.boxes {
            let s = b.counters.snapshot(b.id);
            c.frames += s.frames;
            c.records += s.records;
            c.malformed_frames += s.malformed_frames;
            // COMMAND frames (a PC's, as in a capture of skind's own commands) count as foreign.
            c.foreign_sources += s.foreign_sources;
            c.sequence_gaps += s.sequence_gaps;
            c.duplicates += s.duplicates;
            c.reordered += s.reordered;
            c.out_of_window += s.out_of_window;
            c.restarts += s.restarts;
            c.unknown_records += s.unknown_records;
            c.unknown_flags += s.unknown_flags;
            c.box_overflows += s.box_overflows;
        }
        c
    }
}
