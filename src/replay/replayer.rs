//! The replay engine: frames are decoded as the daemon's ingress decodes them
//! (src/runtime/daemon/ingress.rs: source box check, sequence tracking, only DATA / EVENT /
//! STATUS / KEYFRAME records reach the pipeline, a frame's records follow its `Frame` item), the
//! newest robot state is held as the RTDE latest-value slot holds it, and every tick runs
//! [`Pipeline::tick`] at the virtual time given.

use std::collections::VecDeque;

use skin_protocol::Record;

use super::{CommandSample, Timed};
use crate::config::{Config, SkinMode};
use crate::pipeline::{Pipeline, RobotInput, SkinInput, TickInput};
use crate::runtime::stats::{SeqEvent, SeqTracker};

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
    pub robot_states: u64,
    pub ticks: u64,
}

pub struct Replayer {
    pipeline: Pipeline,
    boxes: Vec<(u16, SeqTracker)>,
    pending: VecDeque<Timed>,
    robot: Option<RobotInput>,
    counters: ReplayCounters,
}

impl Replayer {
    pub fn new(config: &Config, mode: SkinMode) -> Self {
        Self {
            pipeline: Pipeline::new(config, mode, false),
            boxes: config.skin.boxes.iter().map(|b| (b.id, SeqTracker::new(64))).collect(),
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
        let Some((_, seq)) = self.boxes.iter_mut().find(|(id, _)| *id == header.box_id) else {
            self.counters.foreign_sources += 1;
            return;
        };
        self.counters.frames += 1;
        let event = seq.observe(header.sequence);
        let gaps = match event {
            SeqEvent::Duplicate => {
                self.counters.duplicates += 1;
                return;
            }
            SeqEvent::Gap(g) => g,
            _ => 0,
        };
        self.counters.sequence_gaps += u64::from(gaps);
        self.pipeline.on_skin(&SkinInput::Frame { box_id: header.box_id, arrival_ns, gaps });
        for r in records {
            self.counters.records += 1;
            if matches!(r, Record::Data(_) | Record::Event(_) | Record::Status(_) | Record::Keyframe(_)) {
                self.pipeline.on_skin(&SkinInput::Record(r));
            }
        }
    }

    pub fn pipeline(&self) -> &Pipeline {
        &self.pipeline
    }

    pub fn counters(&self) -> ReplayCounters {
        self.counters
    }
}
