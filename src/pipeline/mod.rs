//! The sans-IO control pipeline: everything between "a decoded record arrived" and "this is the
//! command", run by the control thread once per tick and by the replay harness on a virtual
//! clock. It reads no clock (time is passed in), opens no socket and allocates nothing after
//! [`Pipeline::new`].
//!
//! One tick (`tick`), in the order of docs/runtime.md:
//! 1. the caller has drained the ingress queue through [`Pipeline::on_skin`] (Alg. 3 / Alg. 5);
//! 2. the [`supervisor`] (a sans-IO state machine, with the fault ramp) checks the inputs (skin silence or missed heartbeats, sequence-gap storm,
//!    RTDE loss or stale state, safety mode, program state, non-finite values, overrun burst);
//! 3. tau_skin = Alg. 4 / Alg. 6 at the robot's q (the joint-event check is inside Alg. 6);
//! 4. Active: the behaviour (eq. 16 fusion, torque resolver, conditioning) gives qd_cmd;
//!    otherwise the fault ramp takes the last command to zero and holds it, through the
//!    conditioning's soft position-limit stage (`limit_positions`) at the measured q;
//! 5. a requested stop ramps to zero too, then asks the robot program to end.
//!
//! Rest (event mode only; `[runtime] rest_*`): when no cell is active, the behaviour's reference
//! has settled and both the command and the virtual robot have stayed below `rest_velocity` for
//! `rest_after_ms`, the pipeline rests: the command is exactly zero, the behaviour is not ticked
//! (its state is frozen where it settled) and [`TickOutput::resting`] tells the caller that the
//! next tick may come `rest_period_ms` later. Supervision and the skin state (Alg. 5 / Alg. 6)
//! still run on every tick. An active cell, a preset or mode change, or the real arm leaving the
//! rest pose ends the rest; that tick runs the behaviour with the nominal period, as if the rest
//! had been ordinary ticks of a still arm. Data mode never rests: every frame carries samples
//! that Alg. 3 must process, there is no idle to skip.

pub mod accept;
pub mod fault;
mod freshness;
mod input;
mod skin_state;
pub mod supervisor;

pub use freshness::{SkinFreshness, Stalest};
pub use input::{RobotInput, SkinInput, TickInput, TickOutput};
pub use skin_state::{EVENT_MODALITIES, FrameStamp, SkinCounters, SkinState};

pub use self::supervisor::Recovery;
use self::supervisor::{
    FaultLog, FaultReason, Inputs, Ramp, RequestError, Supervisor, SupervisorConfig, SupervisorState,
};
use crate::control::behaviour::{Behaviour, BehaviourFlags, BehaviourParams, InFlight, Preset, limit_positions};
use crate::control::torque::TorqueStats;
use crate::model::{DOF, RobotModel};
use crate::skin::{Gains, SkinMode, SkinParams, Thresholds};

/// A controlled stop reaches zero within this time (ramp duration; the robot program's stopj
/// follows at once) [s].
pub const STOP_TIME_S: f64 = 0.09;

/// While resting, the real arm moving further than this from where the rest began ends the
/// rest (the behaviour would start correcting it) [rad].
pub const REST_DRIFT: f64 = 1e-3;

/// speedj's acceleration limit, the fastest a controlled stop may decelerate [rad/s^2].
pub const MAX_STOP_DECELERATION: f64 = crate::model::SPEEDJ_MAX_ACCELERATION;

/// Data mode looks for silent cells ([`SkinState::expire_silent_cells`]) every this many ticks.
const SILENCE_SCAN_TICKS: u64 = 4;

/// Behaviour flags that mean the command cannot be trusted: the supervisor faults on them.
const UNTRUSTED: BehaviourFlags = BehaviourFlags(BehaviourFlags::NON_FINITE.0 | BehaviourFlags::BAD_STATE.0);

/// Everything a [`Pipeline`] is built from (`config::Config::pipeline` builds it from a
/// validated configuration).
#[derive(Debug, Clone, PartialEq)]
pub struct PipelineParams {
    pub robot: RobotModel,
    pub skin: SkinParams,
    pub thresholds: Thresholds,
    pub gains: Gains,
    pub behaviour: BehaviourParams,
    pub supervisor: SupervisorConfig,
    /// Control period [us].
    pub period_us: u64,
    /// Deceleration of the ramp to zero on a fault [rad/s^2] (`[runtime] fault_deceleration`).
    pub fault_deceleration: f64,
    /// Data mode: no frame from a box for this long is a fault [ms] (`[runtime] skin_silence_ms`).
    pub skin_silence_ms: u64,
    /// A robot state older than this is stale [ms] (`[rtde] stale_after_ms`).
    pub stale_after_ms: u64,
    /// Event mode: the resting loop's period, 0 never rests [ms] (`[runtime] rest_period_ms`).
    pub rest_period_ms: u64,
    /// Quiet time before resting [ms] (`[runtime] rest_after_ms`).
    pub rest_after_ms: u64,
    /// Largest joint velocity counted as "at rest" [rad/s] (`[runtime] rest_velocity`).
    pub rest_velocity: f64,
}

/// A snapshot of the pipeline for status reports (Copy, published by the control thread).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PipelineStatus {
    pub state: SupervisorState,
    /// The check failing now, if any (also while Faulted).
    pub problem: Option<FaultReason>,
    pub mode: SkinMode,
    pub preset: Preset,
    pub torque: TorqueStats,
    pub skin: SkinCounters,
    pub frames: u64,
    pub sequence_gaps: u64,
    pub ticks: u64,
    pub qd_cmd: [f64; DOF],
    pub tau_skin: [f64; DOF],
    pub stopping: bool,
    pub stopped: bool,
    /// Resting (see the module documentation).
    pub resting: bool,
    /// Rests entered so far.
    pub rests: u64,
    /// The box heard from least recently in this mode's freshness signal (a frame in data mode,
    /// a heartbeat in event mode): the one a skin-silence or missed-heartbeat problem is about.
    pub stalest_box: Option<Stalest>,
    /// Faults since the start, per reason, and the newest.
    pub faults: FaultLog,
    /// Cells taken for silent (data mode: not heard for `skin_silence_ms` while their box sends;
    /// event mode: left out of a complete snapshot); their force is zeroed.
    pub silent_cells: usize,
    /// The newest cell that fell silent while it pressed (its id).
    pub silent_pressed: Option<u16>,
    /// How a fault ends once its cause has cleared (`[runtime] recovery`).
    pub recovery: Recovery,
}

impl PipelineStatus {
    /// The failing check in words, naming the box for the skin checks ("skin silence (box 2, not
    /// heard yet)"). For logs and `skinctl status`, not for the control thread (it allocates).
    pub fn problem_text(&self) -> Option<String> {
        let problem = self.problem?;
        let skin = matches!(problem, FaultReason::SkinSilence | FaultReason::MissedHeartbeats);
        if problem == FaultReason::PressedCellSilent {
            return Some(self.reason_named(problem));
        }
        Some(match self.stalest_box {
            Some(b) if skin && b.last_ns.is_none() => format!("{problem} (box {}, not heard yet)", b.box_id),
            Some(b) if skin => format!("{problem} (box {})", b.box_id),
            _ => problem.to_string(),
        })
    }

    /// `reason` in words, naming the cell for a pressed cell that fell silent.
    fn reason_named(&self, reason: FaultReason) -> String {
        match (reason, self.silent_pressed) {
            (FaultReason::PressedCellSilent, Some(cell)) => format!("{reason} (cell {cell})"),
            _ => reason.to_string(),
        }
    }

    /// Why the supervisor is where it is, for the status and the logs: the failing check, or,
    /// Faulted with every check passing, the fault's reason and what ends the fault ("skin silence;
    /// cleared, waiting for `skinctl recover`"). None when nothing is wrong.
    pub fn reason_text(&self) -> Option<String> {
        if let Some(text) = self.problem_text() {
            return Some(text);
        }
        match self.state {
            SupervisorState::Faulted(r) => {
                let what = self.reason_named(r);
                Some(match self.recovery {
                    Recovery::Manual => format!("{what}; cleared, waiting for `skinctl recover`"),
                    Recovery::Auto => format!("{what}; cleared, recovering once the command has ramped to zero"),
                })
            }
            _ => None,
        }
    }
}

/// When the pipeline may rest (from `[runtime]`).
#[derive(Debug, Clone, Copy, PartialEq)]
struct RestPolicy {
    enabled: bool,
    /// Quiet ticks before resting.
    after_ticks: u32,
    velocity: f64,
}

pub struct Pipeline {
    skin: SkinState,
    behaviour: Behaviour,
    supervisor: Supervisor,
    ramp: Ramp,
    fault_deceleration: f64,
    /// `[rtde] stale_after_ms` [ns]: a robot state after a longer gap follows a stale stream.
    stale_robot_ns: u64,
    /// Arrival of the newest robot state, usable or not [ns].
    last_state_ns: Option<u64>,
    period_s: f64,
    dry_run: bool,
    /// Time of the first tick and of the previous tick [ns].
    start_ns: Option<u64>,
    last_tick_ns: u64,
    /// When each box was last heard (the supervisor checks the stalest).
    freshness: SkinFreshness,
    frames: u64,
    /// Per ingress queue: the box and arrival [ns] of the frame whose records are being applied
    /// (a drain may end inside a frame; its records continue at the next tick).
    frame_ctx: Vec<FrameStamp>,
    /// Data mode: a cell not heard for this long is taken for silent (`skin_silence_ms`, at least
    /// 4 sample periods).
    cell_silence_ns: u64,
    sequence_gaps: u64,
    ticks: u64,
    /// The commands of the last periods, newest first (the previous command, and those the
    /// measured q may not show yet: the ramp's position-limit stage counts them).
    sent: InFlight,
    /// Where the arm is, for the ramp's position-limit stage (see `track_pose`).
    pose: Option<[f64; DOF]>,
    pose_stamp_ns: u64,
    last_tau_skin: [f64; DOF],
    untrusted_command: bool,
    stopping: bool,
    stopped: bool,
    rest: RestPolicy,
    quiet_ticks: u32,
    resting: bool,
    rest_q: [f64; DOF],
    /// End the rest at the next tick (a request changed the behaviour).
    leave_rest: bool,
    /// When the last rest ended, until a robot state from after that arrives: the newest state
    /// may still be a rest batch's, so the supervisor keeps the rest's slack meanwhile.
    rest_ended_ns: Option<u64>,
    rests: u64,
}

impl Pipeline {
    /// Builds everything (the only allocation). `mode` is the skin mode to run in (the config's,
    /// or the command line's override); `dry_run` computes everything but commands zero.
    pub fn new(params: &PipelineParams, mode: SkinMode, dry_run: bool) -> Self {
        let p = params;
        Self {
            skin: SkinState::new(&p.robot, &p.skin, &p.thresholds, &p.gains, mode),
            behaviour: Behaviour::new(&p.robot, p.behaviour),
            supervisor: Supervisor::new(p.supervisor),
            ramp: Ramp::fault(p.fault_deceleration),
            fault_deceleration: Ramp::fault(p.fault_deceleration).deceleration(),
            stale_robot_ns: p.stale_after_ms.saturating_mul(1_000_000),
            last_state_ns: None,
            period_s: p.period_us as f64 * 1e-6,
            dry_run,
            start_ns: None,
            last_tick_ns: 0,
            freshness: SkinFreshness::new(p.skin.boxes.iter().map(|b| b.id)),
            frames: 0,
            frame_ctx: vec![FrameStamp::default(); p.skin.boxes.len().max(1)],
            // A cell is in one frame per sample period: at least 4 of them (two lost frames in a
            // row are no silence at the shortest skin_silence_ms the config allows).
            cell_silence_ns: p
                .skin_silence_ms
                .saturating_mul(1_000_000)
                .max((4e9 / p.skin.sample_rate_hz.max(1.0)) as u64),
            sequence_gaps: 0,
            ticks: 0,
            sent: InFlight::new(p.behaviour.limits.lag_periods),
            pose: None,
            pose_stamp_ns: 0,
            last_tau_skin: [0.0; DOF],
            untrusted_command: false,
            stopping: false,
            stopped: false,
            rest: RestPolicy {
                enabled: p.rest_period_ms > 0,
                after_ticks: (p.rest_after_ms.saturating_mul(1000) / p.period_us.max(1)).min(u64::from(u32::MAX))
                    as u32,
                velocity: p.rest_velocity,
            },
            quiet_ticks: 0,
            resting: false,
            rest_q: [0.0; DOF],
            leave_rest: false,
            rest_ended_ns: None,
            rests: 0,
        }
    }

    /// One item from the (first) ingress queue.
    pub fn on_skin(&mut self, item: &SkinInput) {
        self.on_skin_from(0, item);
    }

    /// One item from ingress queue `queue` (the daemon's queues are the boxes', in config order).
    pub fn on_skin_from(&mut self, queue: usize, item: &SkinInput) {
        let q = queue.min(self.frame_ctx.len() - 1);
        match item {
            SkinInput::Frame { box_id, arrival_ns, gaps, order } => {
                self.frames += 1;
                self.frame_ctx[q] = FrameStamp { box_id: *box_id, arrival_ns: *arrival_ns, order: *order };
                self.sequence_gaps += u64::from(*gaps);
                self.freshness.on_frame(*box_id, *arrival_ns);
            }
            SkinInput::Record(r) => {
                let frame = self.frame_ctx[q];
                if self.skin.on_record(r, &frame) {
                    self.freshness.on_heartbeat_of(frame.box_id, frame.arrival_ns);
                }
            }
        }
    }

    /// One control period. See the module documentation for the order of the steps.
    pub fn tick(&mut self, input: &TickInput) -> TickOutput {
        let now = input.now_ns;
        let start = *self.start_ns.get_or_insert(now);
        if self.ticks == 0 {
            // Silence is measured from here until the first frame / state arrives.
            let _ = self.supervisor.begin_connecting(now, self.sequence_gaps, input.overruns);
        }
        let dt = if self.ticks == 0 { self.period_s } else { now.saturating_sub(self.last_tick_ns) as f64 * 1e-9 };
        self.last_tick_ns = now;
        self.ticks += 1;

        let robot = input.robot.filter(RobotInput::is_finite);
        // A state that arrived after none for `stale_after_ms` (the link sends one command per
        // state, rejected ones included: no command reached the robot meanwhile).
        let arrived = input.robot.map(|r| r.stamp_ns);
        let after_stale_stream =
            robot.filter(|r| self.last_state_ns.is_some_and(|t| r.stamp_ns.saturating_sub(t) > self.stale_robot_ns));
        if arrived.is_some() {
            self.last_state_ns = arrived;
        }
        self.track_pose(robot, dt);
        if self.rest_ended_ns.is_some_and(|t| input.robot.is_some_and(|r| r.stamp_ns >= t)) {
            self.rest_ended_ns = None;
        }
        let non_finite = input.robot.is_some_and(|r| !r.is_finite()) || self.untrusted_command;
        self.untrusted_command = false;
        // Cells that fell silent: in data mode by a scan every 4th tick; otherwise found while
        // the records were applied (a snapshot that left them out, a box with no cell online).
        let scanned = self.ticks % SILENCE_SCAN_TICKS == 1 && self.skin.expire_silent_cells(now, self.cell_silence_ns);
        let pressed_cell_silent = self.skin.take_pressed_silent() | scanned;
        let inputs = Inputs {
            now_ns: now,
            mode: self.skin.mode(),
            last_skin_frame_ns: self.freshness.stalest(SkinMode::Data).and_then(|b| b.last_ns),
            last_heartbeat_ns: self.freshness.stalest(SkinMode::Event).and_then(|b| b.last_ns),
            sequence_gaps: self.sequence_gaps,
            rtde_connected: input.rtde_connected,
            robot_state_ns: input.robot.map(|r| r.stamp_ns),
            safety_normal: input.robot.is_some_and(|r| r.safety_normal),
            program_playing: input.robot.is_some_and(|r| r.program_playing),
            non_finite,
            pressed_cell_silent,
            overruns: input.overruns,
            command_stopped: self.sent.last().iter().all(|v| *v == 0.0),
            resting: self.resting || self.rest_ended_ns.is_some(),
        };
        let mut entered_active = false;
        // Once a controlled stop has ended in a hold, the robot program is told to stop: it not
        // playing, and the link going down after it, are the stop's doing, not faults.
        let step = if self.stopped { None } else { self.supervisor.step(&inputs) };
        if let Some(t) = step {
            if t.entered_fault().is_some() {
                self.ramp.start(self.sent.last());
            }
            entered_active = t.to == SupervisorState::Active;
        }
        if self.supervisor.state() == SupervisorState::Ready && !self.stopping {
            entered_active |= self.supervisor.activate(now).is_ok();
        }

        // tau_skin at the real robot's pose (Alg. 4 / Alg. 6).
        let tau_skin = match robot {
            Some(r) => self.skin.update(&r.q),
            None => self.last_tau_skin,
        };
        self.last_tau_skin = tau_skin;

        let mut tau_sum = [0.0; DOF];
        let qd_cmd = match robot {
            Some(r) if self.supervisor.may_command() && !self.stopping => {
                if entered_active {
                    // The virtual robot starts from the real one (on start and after every fault).
                    self.behaviour.reset(&r.q, &r.qd);
                    self.end_rest(now);
                }
                let t = now.saturating_sub(start) as f64 * 1e-9;
                let touched = self.skin.torque_stats().active_cells > 0;
                let mut dt = dt;
                if self.resting {
                    let drift = r.q.iter().zip(&self.rest_q).fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
                    if touched
                        || self.leave_rest
                        || drift > REST_DRIFT
                        || !self.may_rest()
                        || !self.behaviour.reference_settled(t)
                    {
                        // The rest ends: the behaviour goes on as if it had ticked a still arm.
                        self.end_rest(now);
                        dt = self.period_s;
                    }
                }
                if self.resting {
                    [0.0; DOF]
                } else {
                    let cmd = self.behaviour.tick(t, dt, &r.q, &r.qd, &tau_skin);
                    tau_sum = cmd.tau_sum;
                    if cmd.flags.0 & UNTRUSTED.0 != 0 {
                        self.untrusted_command = true;
                    }
                    let v = self.rest.velocity;
                    let still = cmd.qd_cmd.iter().chain(&cmd.qd_v).all(|x| x.abs() <= v);
                    let quiet = still && !touched && self.may_rest() && self.behaviour.reference_settled(t);
                    self.quiet_ticks = if quiet { self.quiet_ticks.saturating_add(1) } else { 0 };
                    if quiet && self.quiet_ticks > self.rest.after_ticks {
                        self.resting = true;
                        self.rests += 1;
                        self.rest_q = r.q;
                        [0.0; DOF]
                    } else {
                        cmd.qd_cmd
                    }
                }
            }
            _ => {
                self.end_rest(now);
                if self.sent.last().iter().any(|v| *v != 0.0) && self.ramp.is_holding() {
                    // Leaving Active without a fault transition (a stop request): ramp from here.
                    self.ramp.start(self.sent.last());
                }
                // The robot program held or stopped the arm while the states were stale: the
                // ramp goes on from where the arm is slower, never speeding it up again.
                if let Some(r) = after_stale_stream {
                    self.ramp.hold_to(&r.qd);
                }
                // The ramp brakes at its own deceleration, harder only where a soft position
                // limit needs it: the conditioning let the joint approach it on the braking
                // curve of accel_max, which the stage keeps following (within accel_max).
                let ramped = self.ramp.step(dt);
                let mut v = ramped;
                if let Some(q) = &self.pose {
                    limit_positions(&self.behaviour.params().limits, &mut v, q, &self.sent, dt);
                }
                // Slowed by a limit: the ramp goes on from there, so the command never rises
                // again when a later state loosens the cap (dead-reckoned q can run ahead).
                if v != ramped {
                    self.ramp.start(v);
                }
                v
            }
        };
        let qd_cmd = if qd_cmd.iter().all(|v| v.is_finite()) { qd_cmd } else { [0.0; DOF] };
        self.sent.push(&qd_cmd);
        if self.stopping && self.ramp.is_holding() {
            self.stopped = true;
        }
        TickOutput {
            qd_cmd: if self.dry_run { [0.0; DOF] } else { qd_cmd },
            stop_program: self.stopped,
            tau_skin,
            tau_sum,
            resting: self.resting,
        }
    }

    /// Keeps `pose`: the measured q of each new robot state; while no new one arrives (stale or
    /// rejected states) the last one advanced by the command sent since, so the ramp still brakes
    /// before a soft limit (as far as its commands reach the robot: docs/runtime.md).
    fn track_pose(&mut self, robot: Option<RobotInput>, dt: f64) {
        match (robot, self.pose.as_mut()) {
            (Some(r), None) => {
                self.pose = Some(r.q);
                self.pose_stamp_ns = r.stamp_ns;
            }
            (Some(r), Some(q)) if r.stamp_ns != self.pose_stamp_ns => {
                *q = r.q;
                self.pose_stamp_ns = r.stamp_ns;
            }
            (_, Some(q)) => {
                for (qj, v) in q.iter_mut().zip(&self.sent.last()) {
                    *qj += v * dt;
                }
            }
            (None, None) => {}
        }
    }

    /// Rest is allowed at all (the behaviour decides the rest of it).
    fn may_rest(&self) -> bool {
        self.rest.enabled && self.skin.mode() == SkinMode::Event
    }

    fn end_rest(&mut self, now_ns: u64) {
        if self.resting {
            self.rest_ended_ns = Some(now_ns);
        }
        self.resting = false;
        self.leave_rest = false;
        self.quiet_ticks = 0;
    }

    /// Controlled stop (SIGTERM, shutdown): ramp the command to zero within [`STOP_TIME_S`],
    /// then report `stop_program`. The ramp decelerates at the configured fault deceleration, or
    /// faster when that would take longer than [`STOP_TIME_S`], never beyond speedj's
    /// [`MAX_STOP_DECELERATION`] (also when an unvalidated config asks for more).
    pub fn request_stop(&mut self) {
        if !self.stopping {
            self.stopping = true;
            let v_max = self.sent.last().iter().fold(0.0f64, |m, v| m.max(v.abs()));
            // max, then min: the upper bound wins, whatever the configured value (no clamp, whose
            // bounds could cross).
            let decel = (v_max / STOP_TIME_S).max(self.fault_deceleration).min(MAX_STOP_DECELERATION);
            self.ramp = Ramp::new(decel);
            self.ramp.start(self.sent.last());
        }
    }

    /// Manual recovery from a fault (`skinctl recover`). The refusal is the supervisor's typed
    /// (Copy) error: this runs on the control thread, which must not format it (that allocates);
    /// whoever reports it formats it elsewhere.
    pub fn request_recovery(&mut self, now_ns: u64) -> Result<(), RequestError> {
        self.supervisor.request_recovery(now_ns).map(|_| ())
    }

    pub fn set_mode(&mut self, mode: SkinMode) {
        // Event mode's freshness signal (heartbeats) counts from each box's newest frame, so a
        // switch does not fault on a heartbeat that data mode never needed.
        if mode == SkinMode::Event && mode != self.skin.mode() {
            self.freshness.entering_event_mode();
        }
        self.skin.set_mode(mode);
        self.quiet_ticks = 0;
    }

    pub fn set_params(&mut self, thresholds: &Thresholds, gains: &Gains) {
        self.skin.set_params(thresholds, gains);
    }

    pub fn set_baselines(&mut self, baselines: &[[f64; 4]]) {
        self.skin.set_baselines(baselines);
    }

    pub fn set_preset(&mut self, preset: Preset) {
        self.behaviour.set_preset(preset);
        // A new preset may move the arm by itself (a spline): end a rest at the next tick.
        self.leave_rest = self.resting;
        self.quiet_ticks = 0;
    }

    pub fn skin(&self) -> &SkinState {
        &self.skin
    }

    pub fn is_stopped(&self) -> bool {
        self.stopped
    }

    pub fn status(&self) -> PipelineStatus {
        PipelineStatus {
            state: self.supervisor.state(),
            problem: self.supervisor.last_problem(),
            mode: self.skin.mode(),
            preset: self.behaviour.preset(),
            torque: self.skin.torque_stats(),
            skin: self.skin.counters(),
            frames: self.frames,
            sequence_gaps: self.sequence_gaps,
            ticks: self.ticks,
            qd_cmd: self.sent.last(),
            tau_skin: self.last_tau_skin,
            stopping: self.stopping,
            stopped: self.stopped,
            resting: self.resting,
            rests: self.rests,
            stalest_box: self.freshness.stalest(self.skin.mode()),
            silent_cells: self.skin.silent_cells(),
            silent_pressed: self.skin.silent_pressed(),
            faults: *self.supervisor.faults(),
            recovery: self.supervisor.recovery(),
        }
    }
}
