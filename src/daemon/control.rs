//! The control thread's tick: what runs every 2 ms on the pinned SCHED_FIFO thread. It only
//! drains queues, reads latest-value slots, runs the sans-IO pipeline and writes slots: no
//! allocation, no lock, no blocking call.
//!
//! Rest (event mode, nothing touched, arm at rest; see [`crate::pipeline`]): the tick answers
//! [`LoopControl::Rest`] so the loop sleeps `rest_period_ms`, after arming the doorbell the
//! ingress rings when records arrive (and checking, after arming, that none are pending). The
//! RTDE link slows down too ([`LinkFlags::resting`]). The tick that ends a rest rings the link's
//! bell, so the first reaction leaves at once instead of at the link's next rest exchange; so does
//! a tick that ran just after the robot state it would normally precede (a phase slip).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering, fence};

use crossbeam_channel::Receiver;

use super::phase::PhaseLock;
use super::robot_link::{LinkFlags, OutputCommand};
use crate::control::behaviour::Preset;
use crate::control_socket::{BaselineReader, ParamsReader};
use crate::pipeline::supervisor::SupervisorState;
use crate::pipeline::{Pipeline, PipelineStatus, RobotInput, SkinInput, TickInput, TickOutput};
use crate::rtde::RobotState;
use crate::runtime::doorbell::{Doorbell, TaskBell};
use crate::runtime::queue::{RecordConsumer, RecordProducer};
use crate::runtime::rt::{LoopControl, LoopStats, TickContext};
use crate::runtime::slot::{ReadError, SlotReader, SlotWriter, Stamped};
use crate::skin::SkinMode;

/// Requests from the control socket and the shutdown path, applied at a tick boundary.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ControlRequest {
    SetMode(SkinMode),
    SetPreset(Preset),
    Recover,
    Stop,
}

/// One tick's trace for plots (Fig. 7) and recordings (`skind --record`): pushed to an optional
/// bounded queue, drops counted.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TraceSample {
    pub t_ns: u64,
    /// Largest F_z,i of this tick and its cell index (row of the cell table).
    pub fz_max: f64,
    pub fz_cell: usize,
    /// Alg. 1's terms of that cell: contact force alpha_c F_c and proximity force alpha_p F_p
    /// [N] (`SkinState::fusion_terms`; the first paper's Fig. 7c).
    pub fz_terms: [f64; 2],
    pub active_cells: usize,
    pub tau_skin: [f64; 6],
    /// Fused torque of eq. 16.
    pub tau_sum: [f64; 6],
    pub qd_cmd: [f64; 6],
    /// The robot state this tick used (NaN when there was none).
    pub q: [f64; 6],
    pub qd: [f64; 6],
    pub state: SupervisorState,
    pub mode: SkinMode,
}

impl TraceSample {
    pub fn is_active(&self) -> bool {
        self.state == SupervisorState::Active
    }
}

/// Items drained per box queue per tick at most (bounds the tick's work; the rest waits one
/// tick). 253 cells at 250 Hz bring about 130 records per tick.
pub const DRAIN_PER_TICK: usize = 8192;

pub struct ControlLoop {
    pub pipeline: Pipeline,
    pub queues: Vec<RecordConsumer<SkinInput>>,
    pub robot: SlotReader<RobotState>,
    pub command: SlotWriter<OutputCommand>,
    pub status: SlotWriter<PipelineStatus>,
    pub params: ParamsReader,
    pub baselines: BaselineReader,
    pub requests: Receiver<ControlRequest>,
    pub link: Arc<LinkFlags>,
    pub stats: Arc<LoopStats>,
    pub trace: Option<RecordProducer<TraceSample>>,
    /// Set once the controlled stop has finished and the stop command went out.
    pub finished: Arc<AtomicBool>,
    /// Keeps the tick just before the robot state arrives (see [`PhaseLock`]).
    pub phase: PhaseLock,
    /// Rung by the ingress (and the request senders) to end a rest early.
    pub doorbell: Arc<Doorbell>,
    /// Rung by this loop when its command should leave at once (a rest ends, a woken tick, a
    /// phase slip): wakes the RTDE link.
    pub link_bell: Option<Arc<TaskBell>>,
    /// Rung by this loop when the supervisor state changes (wakes the daemon's logging and
    /// systemd notification loop, which otherwise sleeps).
    pub status_bell: Option<Arc<TaskBell>>,
    /// Control periods per resting tick (`rest_period_ms`).
    pub rest_periods: u32,
    stopped_ticks: u32,
    was_resting: bool,
    /// The newest robot state this loop read (kept when a read is contended).
    last_robot: Option<Stamped<RobotState>>,
    last_state: SupervisorState,
}

impl ControlLoop {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        pipeline: Pipeline,
        queues: Vec<RecordConsumer<SkinInput>>,
        robot: SlotReader<RobotState>,
        command: SlotWriter<OutputCommand>,
        status: SlotWriter<PipelineStatus>,
        params: ParamsReader,
        baselines: BaselineReader,
        requests: Receiver<ControlRequest>,
        link: Arc<LinkFlags>,
        stats: Arc<LoopStats>,
        trace: Option<RecordProducer<TraceSample>>,
    ) -> Self {
        Self {
            pipeline,
            queues,
            robot,
            command,
            status,
            params,
            baselines,
            requests,
            link,
            stats,
            trace,
            finished: Arc::new(AtomicBool::new(false)),
            phase: PhaseLock::default(),
            doorbell: Arc::new(Doorbell::new()),
            link_bell: None,
            status_bell: None,
            rest_periods: 1,
            stopped_ticks: 0,
            was_resting: false,
            last_robot: None,
            last_state: SupervisorState::Starting,
        }
    }

    /// One tick (the rt loop's step function).
    pub fn step(&mut self, ctx: TickContext) -> LoopControl {
        let now = ctx.now_ns;
        self.take_requests(now);
        let pipeline = &mut self.pipeline;
        for (k, q) in self.queues.iter_mut().enumerate() {
            q.drain(DRAIN_PER_TICK, |item| pipeline.on_skin_from(k, &item));
        }
        let stamped = self.read_robot();
        // Resting, the link reads states in batches (their stamps are not arrival times), and a
        // woken tick is off the phase: neither moves the lock.
        let shift = match stamped {
            Some(s) if !self.was_resting && !ctx.woken => {
                self.phase.update(ctx.deadline_ns + ctx.period_ns, ctx.period_ns, s.stamp_ns, s.version)
            }
            _ => 0,
        };
        let robot = stamped.map(|s| RobotInput {
            stamp_ns: s.stamp_ns,
            q: s.value.actual_q,
            qd: s.value.actual_qd,
            safety_normal: s.value.safety_ok(),
            // skind's program, not just any: the link confirms it by the counter echo.
            program_playing: s.value.is_playing() && self.link.playing.load(Ordering::Relaxed),
        });
        let out = self.pipeline.tick(&TickInput {
            now_ns: now,
            robot,
            rtde_connected: self.link.connected.load(Ordering::Relaxed),
            overruns: self.stats.overruns(),
        });
        self.command.write(OutputCommand { qd: out.qd_cmd, stop: out.stop_program }, now);
        let status = self.publish_status(now);
        self.push_trace(now, &out, robot.as_ref(), &status);
        if out.stop_program {
            // Keep publishing the stop for a few robot cycles, then end the loop.
            self.stopped_ticks += 1;
            if self.stopped_ticks > 25 || !self.link.connected.load(Ordering::Relaxed) {
                self.finished.store(true, Ordering::Relaxed);
                return LoopControl::Stop;
            }
        }
        self.hand_over_to_link(&ctx, &out, stamped);
        self.next_wait(&out, &status, shift)
    }

    /// New parameters and baselines from the control socket, then its queued requests.
    fn take_requests(&mut self, now: u64) {
        if let Some(p) = self.params.poll() {
            self.pipeline.set_params(&p.thresholds, &p.gains);
        }
        if self.baselines.poll() {
            self.pipeline.set_baselines(self.baselines.table());
        }
        while let Ok(req) = self.requests.try_recv() {
            match req {
                ControlRequest::SetMode(m) => self.pipeline.set_mode(m),
                ControlRequest::SetPreset(p) => self.pipeline.set_preset(p),
                ControlRequest::Recover => {
                    // A refusal (the cause is still present) shows in the status the socket
                    // reports (state and problem); the error is not formatted here.
                    let _ = self.pipeline.request_recovery(now);
                }
                ControlRequest::Stop => self.pipeline.request_stop(),
            }
        }
    }

    /// The newest robot state. A read that overlapped the link's writes every time (wait-free,
    /// so it gives up) keeps the last state read: its stamp still ages, so a link that really
    /// stopped is still caught by the stale-state check; a transient overlap is not a missing
    /// state.
    fn read_robot(&mut self) -> Option<Stamped<RobotState>> {
        match self.robot.read() {
            Ok(s) => {
                self.last_robot = Some(s);
                Some(s)
            }
            Err(ReadError::Contended) => {
                self.link.contended_reads.fetch_add(1, Ordering::Relaxed);
                self.last_robot
            }
            Err(ReadError::Empty) => None,
        }
    }

    /// Publishes the pipeline's status; a supervisor state change rings the status task.
    fn publish_status(&mut self, now: u64) -> PipelineStatus {
        let status = self.pipeline.status();
        self.status.write(status, now);
        if status.state != self.last_state {
            self.last_state = status.state;
            if let Some(bell) = &self.status_bell {
                bell.ring();
            }
        }
        status
    }

    /// One [`TraceSample`] of this tick, when tracing (bounded queue; a full one counts a drop).
    fn push_trace(&mut self, now: u64, out: &TickOutput, robot: Option<&RobotInput>, status: &PipelineStatus) {
        let Some(trace) = self.trace.as_mut() else { return };
        let fz = self.pipeline.skin().fz_all();
        let (fz_cell, fz_max) =
            fz.iter().copied().enumerate().fold((0, 0.0), |best, (i, v)| if v > best.1 { (i, v) } else { best });
        trace.push(TraceSample {
            t_ns: now,
            fz_max,
            fz_cell,
            fz_terms: self.pipeline.skin().fusion_terms(fz_cell),
            active_cells: status.torque.active_cells,
            tau_skin: out.tau_skin,
            tau_sum: out.tau_sum,
            qd_cmd: out.qd_cmd,
            q: robot.map_or([f64::NAN; 6], |r| r.q),
            qd: robot.map_or([f64::NAN; 6], |r| r.qd),
            state: status.state,
            mode: status.mode,
        });
    }

    /// Tells the RTDE link whether it rests, and rings it when the command must go out now
    /// ([`link_must_send_now`]).
    fn hand_over_to_link(&mut self, ctx: &TickContext, out: &TickOutput, stamped: Option<Stamped<RobotState>>) {
        // (The fence pairs with the link's between publishing a state and reading the command:
        // one of the two sees the other's write.)
        fence(Ordering::SeqCst);
        let ring = link_must_send_now(&SendCheck {
            resting: out.resting,
            woken: ctx.woken,
            was_resting: self.was_resting,
            state_read: stamped.map(|s| (s.version, s.stamp_ns)),
            state_version_now: self.robot.version(),
            tick_start_ns: ctx.now_ns,
            period_ns: ctx.period_ns,
        });
        if out.resting != self.was_resting {
            self.was_resting = out.resting;
            self.link.resting.store(out.resting, Ordering::Relaxed);
        }
        if ring {
            if let Some(bell) = &self.link_bell {
                bell.ring();
            }
        }
    }

    /// How the real-time thread waits for the next tick. Event mode with no active cell: the
    /// next touch starts a tick at once (through the doorbell the ingress rings) instead of
    /// waiting up to a period for the grid; resting, the wait is rest_period_ms long.
    fn next_wait(&self, out: &TickOutput, status: &PipelineStatus, shift: i64) -> LoopControl {
        let watch = status.mode == crate::skin::SkinMode::Event
            && status.torque.active_cells == 0
            && !out.stop_program
            && self.rest_periods > 1;
        if out.resting || watch {
            self.doorbell.arm();
            let pending = self.queues.iter().any(|q| !q.is_empty()) || !self.requests.is_empty();
            if !pending {
                return if out.resting { LoopControl::Rest(self.rest_periods) } else { LoopControl::Watch(shift) };
            }
        }
        if shift != 0 { LoopControl::Shift(shift) } else { LoopControl::Continue }
    }
}

/// What [`link_must_send_now`] decides on.
#[derive(Debug, Clone, Copy)]
struct SendCheck {
    /// This tick rests (its command is zero; the link is on its rest exchanges).
    resting: bool,
    /// The ingress woke this tick (skin news while resting or watching).
    woken: bool,
    /// The tick before rested.
    was_resting: bool,
    /// (version, stamp) of the robot state this tick read, if any.
    state_read: Option<(u64, u64)>,
    /// The state slot's version after the command was published.
    state_version_now: u64,
    tick_start_ns: u64,
    period_ns: u64,
}

/// The RTDE link sends the newest command when a robot state arrives. A command that missed
/// that send would wait a whole cycle: ring the link to send it now when the tick
/// - ran after this cycle's state (the phase slipped: the state is less than half a period old),
/// - or while a state arrived (the link took the previous command with it: the slot's version
///   moved on since the tick read it),
/// - or was woken by skin news, or ends a rest: its command is the reaction.
///
/// A resting tick never rings: its command is zero and the link is on its rest exchanges.
fn link_must_send_now(c: &SendCheck) -> bool {
    if c.resting {
        return false;
    }
    let slipped = c.state_read.is_some_and(|(version, stamp_ns)| {
        c.state_version_now > version || c.tick_start_ns.saturating_sub(stamp_ns) < c.period_ns / 2
    });
    slipped || c.woken || c.was_resting
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config;
    use crate::control_socket::{BaselineSlot, Params, ParamsSlot};
    use crate::pipeline::supervisor::FaultReason;
    use crate::runtime::queue::record_queue;
    use crate::runtime::slot::slot;

    /// A data-mode loop on the example config, with its robot-state writer and status reader.
    fn data_loop() -> (ControlLoop, SlotWriter<RobotState>, SlotReader<PipelineStatus>, Arc<LinkFlags>) {
        let cfg = config::load("config/tomm-right-arm.toml").unwrap();
        let ids: Vec<u16> = cfg.skin().cells.iter().map(|c| c.id).collect();
        let rows: Vec<[f64; 4]> = cfg.skin().cells.iter().map(|c| c.baseline).collect();
        let (_producer, consumer) = record_queue::<SkinInput>(16);
        let (robot_w, robot_r) = slot::<RobotState>();
        let (command_w, _command_r) = slot::<OutputCommand>();
        let (status_w, status_r) = slot::<PipelineStatus>();
        let (_req_tx, req_rx) = crossbeam_channel::bounded(1);
        let link = Arc::new(LinkFlags::default());
        link.connected.store(true, Ordering::Relaxed);
        let lp = ControlLoop::new(
            Pipeline::new(&cfg.pipeline(), SkinMode::Data, false),
            vec![consumer],
            robot_r,
            command_w,
            status_w,
            ParamsReader::new(Arc::new(ParamsSlot::new(Params { thresholds: cfg.thresholds(), gains: cfg.gains() }))),
            BaselineReader::new(Arc::new(BaselineSlot::new(&ids, &rows))),
            req_rx,
            link.clone(),
            Arc::new(LoopStats::new()),
            None,
        );
        (lp, robot_w, status_r, link)
    }

    fn tick_at(lp: &mut ControlLoop, now_ns: u64) {
        lp.step(TickContext { now_ns, deadline_ns: now_ns, tick_index: 0, missed: 0, period_ns: PERIOD, woken: false });
    }

    fn robot_problem(status: &mut SlotReader<PipelineStatus>) -> Option<FaultReason> {
        status.read().unwrap().value.problem.filter(|p| *p == FaultReason::StaleRobotState)
    }

    #[test]
    fn a_contended_state_read_keeps_the_last_state_and_its_age_still_counts() {
        let (mut lp, mut robot, mut status, link) = data_loop();
        let state = RobotState { safety_mode: 1, runtime_state: 2, ..RobotState::default() };
        let t0 = 1_000_000_000;
        robot.write(state, t0);
        tick_at(&mut lp, t0 + 500_000);
        assert_eq!(robot_problem(&mut status), None, "a fresh state");
        // The link stops mid-write: every read of the next ticks is contended.
        robot.freeze_mid_write(true);
        tick_at(&mut lp, t0 + 2_500_000);
        assert_eq!(link.contended_reads.load(Ordering::Relaxed), 1);
        assert_eq!(robot_problem(&mut status), None, "the state read before, 2.5 ms old, still counts");
        // stale_after_ms = 50: the kept state's stamp ages like any other.
        tick_at(&mut lp, t0 + 51_000_000);
        assert_eq!(link.contended_reads.load(Ordering::Relaxed), 2);
        assert_eq!(robot_problem(&mut status), Some(FaultReason::StaleRobotState), "51 ms old");
        robot.freeze_mid_write(false);
        robot.write(state, t0 + 52_000_000);
        tick_at(&mut lp, t0 + 52_500_000);
        assert_eq!(robot_problem(&mut status), None, "a fresh state again");
    }

    const PERIOD: u64 = 2_000_000;

    /// On the phase lock: the state came 1.75 ms before the tick and none since.
    fn on_time() -> SendCheck {
        SendCheck {
            resting: false,
            woken: false,
            was_resting: false,
            state_read: Some((7, 10_000_000)),
            state_version_now: 7,
            tick_start_ns: 11_750_000,
            period_ns: PERIOD,
        }
    }

    #[test]
    fn a_tick_on_the_phase_lock_leaves_the_send_to_the_next_state() {
        assert!(!link_must_send_now(&on_time()));
        assert!(!link_must_send_now(&SendCheck { state_read: None, ..on_time() }), "no state yet");
    }

    #[test]
    fn a_state_that_arrived_during_the_tick_or_just_before_it_rings() {
        assert!(link_must_send_now(&SendCheck { state_version_now: 8, ..on_time() }), "arrived during the tick");
        assert!(link_must_send_now(&SendCheck { tick_start_ns: 10_300_000, ..on_time() }), "0.3 ms old: slipped");
    }

    #[test]
    fn woken_and_rest_ending_ticks_ring_resting_ones_never() {
        assert!(link_must_send_now(&SendCheck { woken: true, ..on_time() }));
        assert!(link_must_send_now(&SendCheck { was_resting: true, ..on_time() }));
        let resting = SendCheck { resting: true, woken: true, state_version_now: 9, ..on_time() };
        assert!(!link_must_send_now(&resting));
    }
}
