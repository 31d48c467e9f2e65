//! The supervisor: a sans-IO state machine over the daemon's health, and the ramp to zero.
//!
//! ```text
//!  Starting --begin_connecting()--> Connecting --all checks pass--> Ready --activate()--> Active
//!                                                                    |                    |
//!                                                any check fails     v                    v
//!                                              +------------------ Faulted(reason) <------+
//!                                              |                    |      ^
//!          auto: checks pass / manual: request_recovery()           v      | any check fails
//!                                                               Recovering +
//!                      checks pass for recovery_settle_ns and the ramp holds zero
//!                                                  -> Active (or Ready if it never was Active)
//! ```
//!
//! Everything is passed in with the time ([`Inputs::now_ns`]): the supervisor reads no clock and
//! owns no socket, so the same inputs give the same transitions (replay harness, tests). It runs
//! on the control thread once per tick and never allocates.
//!
//! Checks, in this order (the first failing one is the fault reason):
//!
//! | reason | fails when |
//! |---|---|
//! | [`FaultReason::NonFinite`] | a NaN/Inf was seen in robot state or command this tick |
//! | [`FaultReason::RtdeLost`] | the RTDE connection is down |
//! | [`FaultReason::StaleRobotState`] | no robot state, or older than `stale_robot_ns` (+ `rest_stale_slack_ns` while resting, and after a rest until a state from after it arrives) |
//! | [`FaultReason::SafetyModeNotNormal`] | the robot's safety mode is not NORMAL |
//! | [`FaultReason::ProgramNotPlaying`] | the robot program is not playing |
//! | [`FaultReason::SkinSilence`] | data mode: no frame from one of the boxes for `skin_silence_ns` (while connecting: a box not heard yet) |
//! | [`FaultReason::MissedHeartbeats`] | event mode: no heartbeat from one of the boxes for `heartbeat_timeout_ns` (while connecting: not yet) |
//! | [`FaultReason::PressedCellSilent`] | a cell that pressed dropped off the cell network (data mode: not heard for `skin_silence_ms` while its box sent; event mode: left out of a complete snapshot); it was zeroed and the cause clears at once |
//! | [`FaultReason::SequenceGapStorm`] | `gap_storm_limit` sequence gaps within one `gap_storm_window_ns` |
//! | [`FaultReason::OverrunBurst`] | `overrun_burst_limit` overruns within one `overrun_burst_window_ns` |
//!
//! A single late wake-up (steal time on a shared VM) is one overrun and never a fault by itself;
//! only a burst is. The skin checks take the stalest box's signal (`pipeline::SkinFreshness`), so
//! a silent box is not hidden by a talking one; `Connecting` only becomes `Ready` once every box
//! has been heard. A signal missing later counts from the moment [`Supervisor::begin_connecting`]
//! was called.
//!
//! On entering `Faulted` the caller starts a [`Ramp`] from the last commanded joint velocities,
//! re-initialises the virtual robot, and commands the ramp's output (zero once it has stopped)
//! until the supervisor is `Active` again. `Recovering` keeps commanding zero.

use serde::{Deserialize, Serialize};

pub use super::fault::{FaultLog, FaultReason};
use crate::model::{DOF, SPEEDJ_MAX_ACCELERATION};
use crate::skin::SkinMode;

/// What happens after a fault once its cause has cleared: the supervisor recovers by itself, or
/// waits for an operator's `recover`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Recovery {
    #[default]
    Auto,
    Manual,
}

impl Recovery {
    /// As the config spells it.
    pub fn name(self) -> &'static str {
        match self {
            Recovery::Auto => "auto",
            Recovery::Manual => "manual",
        }
    }
}

/// The supervisor's state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "state", content = "reason", rename_all = "snake_case")]
pub enum SupervisorState {
    Starting,
    Connecting,
    Ready,
    Active,
    Faulted(FaultReason),
    Recovering,
}

impl SupervisorState {
    /// The name used in STATUS= lines and the control socket.
    pub fn name(&self) -> &'static str {
        match self {
            SupervisorState::Starting => "starting",
            SupervisorState::Connecting => "connecting",
            SupervisorState::Ready => "ready",
            SupervisorState::Active => "active",
            SupervisorState::Faulted(_) => "faulted",
            SupervisorState::Recovering => "recovering",
        }
    }
}

/// One state change.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Transition {
    pub from: SupervisorState,
    pub to: SupervisorState,
    pub at_ns: u64,
}

impl Transition {
    /// The fault entered by this transition, if it entered one.
    pub fn entered_fault(&self) -> Option<FaultReason> {
        match self.to {
            SupervisorState::Faulted(r) => Some(r),
            _ => None,
        }
    }
}

/// Thresholds of the checks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SupervisorConfig {
    pub skin_silence_ns: u64,
    pub heartbeat_timeout_ns: u64,
    pub stale_robot_ns: u64,
    /// Added to `stale_robot_ns` while the pipeline rests: the resting RTDE link publishes a
    /// state only every `RtdeParams::hold_exchange_period` (src/daemon/robot_link.rs).
    pub rest_stale_slack_ns: u64,
    /// Gaps within one window that make a storm.
    pub gap_storm_limit: u64,
    pub gap_storm_window_ns: u64,
    /// Overruns within one window that make a burst.
    pub overrun_burst_limit: u64,
    pub overrun_burst_window_ns: u64,
    pub recovery: Recovery,
    /// How long every check must pass in `Recovering` before commanding again.
    pub recovery_settle_ns: u64,
}

impl SupervisorConfig {
    /// From the silence, heartbeat and staleness times [ms] (`[runtime]`, `[rtde]
    /// stale_after_ms`), the resting link's exchange period and the recovery, with defaults for
    /// the storm/burst rules: 50 gaps per second, 10 overruns per second, 500 ms settle time.
    pub fn new(
        skin_silence_ms: u64,
        heartbeat_timeout_ms: u64,
        stale_after_ms: u64,
        rest_exchange_period: std::time::Duration,
        recovery: Recovery,
    ) -> Self {
        const MS: u64 = 1_000_000;
        Self {
            skin_silence_ns: skin_silence_ms.saturating_mul(MS),
            heartbeat_timeout_ns: heartbeat_timeout_ms.saturating_mul(MS),
            stale_robot_ns: stale_after_ms.saturating_mul(MS),
            rest_stale_slack_ns: rest_exchange_period.as_nanos() as u64,
            gap_storm_limit: 50,
            gap_storm_window_ns: 1_000 * MS,
            overrun_burst_limit: 10,
            overrun_burst_window_ns: 1_000 * MS,
            recovery,
            recovery_settle_ns: 500 * MS,
        }
    }
}

/// The health inputs of one tick, with the time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Inputs {
    pub now_ns: u64,
    pub mode: SkinMode,
    /// Data mode: arrival of the newest frame of the stalest box [ns]; None while a box has not
    /// been heard yet (the supervisor stays Connecting).
    pub last_skin_frame_ns: Option<u64>,
    /// Event mode: arrival of the newest heartbeat of the stalest box [ns]; None as above.
    pub last_heartbeat_ns: Option<u64>,
    /// Sequence gaps counted so far (all boxes, cumulative).
    pub sequence_gaps: u64,
    pub rtde_connected: bool,
    /// Stamp of the newest robot state [ns].
    pub robot_state_ns: Option<u64>,
    pub safety_normal: bool,
    pub program_playing: bool,
    /// A NaN/Inf was seen this tick.
    pub non_finite: bool,
    /// A cell that pressed fell silent since the last tick (its force was zeroed).
    pub pressed_cell_silent: bool,
    /// Overruns counted so far (cumulative, [`super::rt::LoopStats::overruns`]).
    pub overruns: u64,
    /// The command being sent is zero (the fault [`Ramp`] holds). `Recovering` only hands back
    /// to the controller once it is, so a recovery never cuts a ramp short.
    pub command_stopped: bool,
    /// The pipeline rests (zero command, robot states arrive in batches), or its rest ended and
    /// no robot state from after the end has arrived yet: the stale-state limit grows by
    /// `rest_stale_slack_ns`.
    pub resting: bool,
}

impl Inputs {
    /// Everything healthy at `now_ns` (a starting point for tests and callers).
    pub fn healthy(now_ns: u64, mode: SkinMode) -> Self {
        Self {
            now_ns,
            mode,
            last_skin_frame_ns: Some(now_ns),
            last_heartbeat_ns: Some(now_ns),
            sequence_gaps: 0,
            rtde_connected: true,
            robot_state_ns: Some(now_ns),
            safety_normal: true,
            program_playing: true,
            non_finite: false,
            pressed_cell_silent: false,
            overruns: 0,
            command_stopped: true,
            resting: false,
        }
    }
}

/// Why a request was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RequestError {
    /// The request does not apply in this state.
    WrongState(SupervisorState),
    /// Manual recovery asked while the cause is still present.
    CauseStillPresent(FaultReason),
}

impl std::fmt::Display for RequestError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RequestError::WrongState(s) => write!(f, "not possible in state {}", s.name()),
            RequestError::CauseStillPresent(r) => write!(f, "cannot recover: {r} is still present"),
        }
    }
}

impl std::error::Error for RequestError {}

/// Counts events of a cumulative counter in tumbling windows. `tripped` is set as soon as
/// `limit` events fall into the current window and cleared only after a whole window with fewer.
#[derive(Debug, Clone, Copy)]
struct RateWindow {
    start_ns: u64,
    base: u64,
    tripped: bool,
}

impl RateWindow {
    fn new() -> Self {
        Self { start_ns: 0, base: 0, tripped: false }
    }

    fn reset(&mut self, now_ns: u64, total: u64) {
        *self = Self { start_ns: now_ns, base: total, tripped: false };
    }

    fn update(&mut self, now_ns: u64, total: u64, limit: u64, window_ns: u64) -> bool {
        let in_window = total.saturating_sub(self.base);
        if now_ns.saturating_sub(self.start_ns) >= window_ns {
            self.tripped = in_window >= limit;
            self.start_ns = now_ns;
            self.base = total;
        } else if in_window >= limit {
            self.tripped = true;
        }
        self.tripped
    }
}

/// The state machine.
#[derive(Debug, Clone)]
pub struct Supervisor {
    cfg: SupervisorConfig,
    state: SupervisorState,
    since_ns: u64,
    connecting_since_ns: u64,
    was_active: bool,
    /// Result of the newest check (`None`: all healthy).
    last_problem: Option<FaultReason>,
    checked: bool,
    gaps: RateWindow,
    overruns: RateWindow,
    faults: FaultLog,
}

impl Supervisor {
    pub fn new(cfg: SupervisorConfig) -> Self {
        Self {
            cfg,
            state: SupervisorState::Starting,
            since_ns: 0,
            connecting_since_ns: 0,
            was_active: false,
            last_problem: None,
            checked: false,
            gaps: RateWindow::new(),
            overruns: RateWindow::new(),
            faults: FaultLog::default(),
        }
    }

    /// Every fault entered so far.
    pub fn faults(&self) -> &FaultLog {
        &self.faults
    }

    pub fn state(&self) -> SupervisorState {
        self.state
    }

    /// When the current state was entered [ns].
    pub fn since_ns(&self) -> u64 {
        self.since_ns
    }

    pub fn config(&self) -> &SupervisorConfig {
        &self.cfg
    }

    /// The first failing check of the newest [`Self::step`] (what `Connecting` waits for, or
    /// what keeps a fault present); `None` when all passed.
    pub fn last_problem(&self) -> Option<FaultReason> {
        self.last_problem
    }

    /// `true` only in `Active`: the controller's command may go to the robot.
    pub fn may_command(&self) -> bool {
        self.state == SupervisorState::Active
    }

    fn go(&mut self, to: SupervisorState, now_ns: u64) -> Transition {
        let t = Transition { from: self.state, to, at_ns: now_ns };
        self.state = to;
        self.since_ns = now_ns;
        if to == SupervisorState::Active {
            self.was_active = true;
        }
        if let SupervisorState::Faulted(reason) = to {
            self.faults.record(reason, now_ns);
        }
        t
    }

    /// Starting -> Connecting (the sockets are bound; the RTDE handshake begins). The cumulative
    /// counters' current values are the base of the first storm/burst windows.
    pub fn begin_connecting(
        &mut self,
        now_ns: u64,
        sequence_gaps: u64,
        overruns: u64,
    ) -> Result<Transition, RequestError> {
        if self.state != SupervisorState::Starting {
            return Err(RequestError::WrongState(self.state));
        }
        self.connecting_since_ns = now_ns;
        self.gaps.reset(now_ns, sequence_gaps);
        self.overruns.reset(now_ns, overruns);
        Ok(self.go(SupervisorState::Connecting, now_ns))
    }

    /// Ready -> Active (the control loop runs and may command).
    pub fn activate(&mut self, now_ns: u64) -> Result<Transition, RequestError> {
        if self.state != SupervisorState::Ready {
            return Err(RequestError::WrongState(self.state));
        }
        Ok(self.go(SupervisorState::Active, now_ns))
    }

    /// How a fault ends once its cause has cleared.
    pub fn recovery(&self) -> Recovery {
        self.cfg.recovery
    }

    /// Manual recovery: Faulted -> Recovering, accepted only if the newest step found every check
    /// passing. With `Recovery::Auto` it is accepted as well (it just comes earlier than the
    /// automatic one would, at the same condition).
    pub fn request_recovery(&mut self, now_ns: u64) -> Result<Transition, RequestError> {
        match self.state {
            SupervisorState::Faulted(reason) => {
                if !self.checked {
                    return Err(RequestError::CauseStillPresent(reason));
                }
                if let Some(p) = self.last_problem {
                    return Err(RequestError::CauseStillPresent(p));
                }
                Ok(self.go(SupervisorState::Recovering, now_ns))
            }
            s => Err(RequestError::WrongState(s)),
        }
    }

    /// The checks of the table in the module docs; first failing one.
    fn check(&mut self, i: &Inputs) -> Option<FaultReason> {
        let c = &self.cfg;
        let now = i.now_ns;
        let age = |t: Option<u64>, origin: u64| now.saturating_sub(t.unwrap_or(origin));
        // Rate windows are updated every tick, whatever fails first.
        let storm = self.gaps.update(now, i.sequence_gaps, c.gap_storm_limit, c.gap_storm_window_ns);
        let burst = self.overruns.update(now, i.overruns, c.overrun_burst_limit, c.overrun_burst_window_ns);
        if i.non_finite {
            return Some(FaultReason::NonFinite);
        }
        if !i.rtde_connected {
            return Some(FaultReason::RtdeLost);
        }
        let stale_limit = c.stale_robot_ns + if i.resting { c.rest_stale_slack_ns } else { 0 };
        if i.robot_state_ns.is_none() || age(i.robot_state_ns, now) > stale_limit {
            return Some(FaultReason::StaleRobotState);
        }
        if !i.safety_normal {
            return Some(FaultReason::SafetyModeNotNormal);
        }
        if !i.program_playing {
            return Some(FaultReason::ProgramNotPlaying);
        }
        // A box not heard yet keeps the daemon Connecting: it must not command the arm with part
        // of the skin blind. (Later, a missing signal counts from the start of connecting.)
        let connecting = self.state == SupervisorState::Connecting;
        let silent =
            |t: Option<u64>, limit: u64| (connecting && t.is_none()) || age(t, self.connecting_since_ns) > limit;
        match i.mode {
            SkinMode::Data if silent(i.last_skin_frame_ns, c.skin_silence_ns) => {
                return Some(FaultReason::SkinSilence);
            }
            SkinMode::Event if silent(i.last_heartbeat_ns, c.heartbeat_timeout_ns) => {
                return Some(FaultReason::MissedHeartbeats);
            }
            _ => {}
        }
        if i.pressed_cell_silent {
            return Some(FaultReason::PressedCellSilent);
        }
        if storm {
            return Some(FaultReason::SequenceGapStorm);
        }
        if burst {
            return Some(FaultReason::OverrunBurst);
        }
        None
    }

    /// Evaluates one tick's inputs; returns the transition it caused, if any. Never allocates.
    pub fn step(&mut self, i: &Inputs) -> Option<Transition> {
        if self.state == SupervisorState::Starting {
            return None;
        }
        let problem = self.check(i);
        self.last_problem = problem;
        self.checked = true;
        let now = i.now_ns;
        match (self.state, problem) {
            (SupervisorState::Connecting, None) => Some(self.go(SupervisorState::Ready, now)),
            (SupervisorState::Ready | SupervisorState::Active | SupervisorState::Recovering, Some(r)) => {
                Some(self.go(SupervisorState::Faulted(r), now))
            }
            (SupervisorState::Faulted(_), None) if self.cfg.recovery == Recovery::Auto => {
                Some(self.go(SupervisorState::Recovering, now))
            }
            (SupervisorState::Recovering, None)
                if i.command_stopped && now.saturating_sub(self.since_ns) >= self.cfg.recovery_settle_ns =>
            {
                let to = if self.was_active { SupervisorState::Active } else { SupervisorState::Ready };
                Some(self.go(to, now))
            }
            _ => None,
        }
    }
}

/// Takes the last commanded joint velocities to zero at a bounded deceleration, then holds zero.
///
/// All joints stop together: with T = max_i |v0_i| / a_max, joint i follows
/// v_i(t) = v0_i (1 - t/T), so each joint decelerates at |v0_i| / T <= a_max and the direction of
/// motion in joint space is kept while it stops (the arm brakes along its path). A non-finite
/// starting velocity is taken as 0 (it cannot be ramped from); a non-positive or non-finite
/// deceleration stops at once (the config validation forbids it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ramp {
    decel: f64,
    v0: [f64; DOF],
    t_stop_s: f64,
    t_s: f64,
}

impl Ramp {
    /// A ramp that holds zero until [`Self::start`]; `deceleration` [rad/s^2].
    pub fn new(deceleration: f64) -> Self {
        Self { decel: deceleration, v0: [0.0; DOF], t_stop_s: 0.0, t_s: 0.0 }
    }

    /// The fault ramp of `[runtime] fault_deceleration`, held to speedj's limit (validation keeps
    /// it in (0, 40]; parameters built in code are held to it too).
    pub fn fault(fault_deceleration: f64) -> Self {
        Self::new(fault_deceleration.min(SPEEDJ_MAX_ACCELERATION))
    }

    /// Starts ramping from `from` [rad/s].
    pub fn start(&mut self, from: [f64; DOF]) {
        let mut v0 = from;
        for v in &mut v0 {
            if !v.is_finite() {
                *v = 0.0;
            }
        }
        let peak = v0.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        self.v0 = v0;
        self.t_s = 0.0;
        self.t_stop_s = if self.decel.is_finite() && self.decel > 0.0 { peak / self.decel } else { 0.0 };
        if self.t_stop_s == 0.0 {
            self.v0 = [0.0; DOF];
        }
    }

    /// The velocity at the current time, without advancing.
    pub fn current(&self) -> [f64; DOF] {
        if self.t_s >= self.t_stop_s {
            return [0.0; DOF];
        }
        let s = 1.0 - self.t_s / self.t_stop_s;
        self.v0.map(|v| v * s)
    }

    /// Advances by `dt_s` and returns the velocity to command [rad/s]. A non-finite or negative
    /// `dt_s` does not advance.
    pub fn step(&mut self, dt_s: f64) -> [f64; DOF] {
        if dt_s.is_finite() && dt_s > 0.0 {
            self.t_s = (self.t_s + dt_s).min(self.t_stop_s);
        }
        self.current()
    }

    /// Holds the ramp to the arm's measured joint velocities `qd`: a joint the arm moves slower
    /// than the ramp (or the other way, or not at all) goes on from the measured value, at the same
    /// deceleration, so the command never asks the arm to speed up. For a state that follows a
    /// stale stream: the commands reached no robot meanwhile and its program held or stopped the
    /// arm on its own. A non-finite `qd` counts as at rest.
    pub fn hold_to(&mut self, qd: &[f64; DOF]) {
        let now = self.current();
        let mut v = now;
        for (v, m) in v.iter_mut().zip(qd) {
            *v = if m.is_finite() && m * *v > 0.0 { v.signum() * m.abs().min(v.abs()) } else { 0.0 };
        }
        if v != now {
            self.start(v);
        }
    }

    /// `true` once the output is zero.
    pub fn is_holding(&self) -> bool {
        self.t_s >= self.t_stop_s
    }

    pub fn deceleration(&self) -> f64 {
        self.decel
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn cfg(recovery: Recovery) -> SupervisorConfig {
        SupervisorConfig {
            skin_silence_ns: 100 * MS,
            heartbeat_timeout_ns: 500 * MS,
            stale_robot_ns: 50 * MS,
            rest_stale_slack_ns: 25 * MS,
            gap_storm_limit: 5,
            gap_storm_window_ns: 1000 * MS,
            overrun_burst_limit: 3,
            overrun_burst_window_ns: 1000 * MS,
            recovery,
            recovery_settle_ns: 200 * MS,
        }
    }

    fn active(recovery: Recovery, mode: SkinMode) -> Supervisor {
        let mut s = Supervisor::new(cfg(recovery));
        assert_eq!(s.step(&Inputs::healthy(0, mode)), None, "Starting ignores inputs");
        s.begin_connecting(0, 0, 0).unwrap();
        let t = s.step(&Inputs::healthy(MS, mode)).unwrap();
        assert_eq!((t.from, t.to), (SupervisorState::Connecting, SupervisorState::Ready));
        s.activate(2 * MS).unwrap();
        assert!(s.may_command());
        s
    }

    #[test]
    fn lifecycle_and_wrong_state_requests() {
        let mut s = Supervisor::new(cfg(Recovery::Auto));
        assert_eq!(s.state(), SupervisorState::Starting);
        assert_eq!(s.activate(0), Err(RequestError::WrongState(SupervisorState::Starting)));
        assert_eq!(s.request_recovery(0), Err(RequestError::WrongState(SupervisorState::Starting)));
        let t = s.begin_connecting(10, 0, 0).unwrap();
        assert_eq!((t.from, t.to, t.at_ns), (SupervisorState::Starting, SupervisorState::Connecting, 10));
        assert!(s.begin_connecting(11, 0, 0).is_err());
        // Connecting waits (no fault) while the robot program is not playing.
        let mut i = Inputs::healthy(20, SkinMode::Data);
        i.program_playing = false;
        assert_eq!(s.step(&i), None);
        assert_eq!(s.state(), SupervisorState::Connecting);
        assert_eq!(s.last_problem(), Some(FaultReason::ProgramNotPlaying));
        assert_eq!(s.activate(20), Err(RequestError::WrongState(SupervisorState::Connecting)));
        i.program_playing = true;
        assert_eq!(s.step(&i).map(|t| t.to), Some(SupervisorState::Ready));
        assert!(!s.may_command());
        assert_eq!(s.activate(30).map(|t| t.to), Ok(SupervisorState::Active));
        assert_eq!(s.since_ns(), 30);
        assert_eq!(s.step(&Inputs::healthy(40, SkinMode::Data)), None);
    }

    #[test]
    fn connecting_waits_until_every_box_was_heard() {
        for (mode, reason) in
            [(SkinMode::Data, FaultReason::SkinSilence), (SkinMode::Event, FaultReason::MissedHeartbeats)]
        {
            let mut s = Supervisor::new(cfg(Recovery::Auto));
            s.begin_connecting(1000 * MS, 0, 0).unwrap();
            let mut i = Inputs::healthy(1010 * MS, mode);
            // A box not heard yet: no Ready, however young the silence is.
            i.last_skin_frame_ns = None;
            i.last_heartbeat_ns = None;
            assert_eq!(s.step(&i), None, "{mode:?}");
            assert_eq!((s.state(), s.last_problem()), (SupervisorState::Connecting, Some(reason)), "{mode:?}");
            i.now_ns = 5000 * MS;
            i.robot_state_ns = Some(i.now_ns);
            assert_eq!(s.step(&i), None, "{mode:?}: still connecting, not faulted");
            // Every box heard (the stalest one just now): Ready.
            i.last_skin_frame_ns = Some(i.now_ns);
            i.last_heartbeat_ns = Some(i.now_ns);
            assert_eq!(s.step(&i).map(|t| t.to), Some(SupervisorState::Ready), "{mode:?}");
        }
    }

    /// Each fault reason, entered from Active, with the inputs that cause it.
    #[test]
    fn every_fault_reason_from_active() {
        type Poison = fn(&mut Inputs);
        let cases: [(SkinMode, FaultReason, Poison); 9] = [
            (SkinMode::Data, FaultReason::SkinSilence, |i| i.last_skin_frame_ns = Some(i.now_ns - 101 * MS)),
            (SkinMode::Event, FaultReason::MissedHeartbeats, |i| i.last_heartbeat_ns = Some(i.now_ns - 501 * MS)),
            (SkinMode::Data, FaultReason::SequenceGapStorm, |i| i.sequence_gaps = 5),
            (SkinMode::Data, FaultReason::RtdeLost, |i| i.rtde_connected = false),
            (SkinMode::Data, FaultReason::StaleRobotState, |i| i.robot_state_ns = Some(i.now_ns - 51 * MS)),
            (SkinMode::Data, FaultReason::SafetyModeNotNormal, |i| i.safety_normal = false),
            (SkinMode::Data, FaultReason::ProgramNotPlaying, |i| i.program_playing = false),
            (SkinMode::Data, FaultReason::NonFinite, |i| i.non_finite = true),
            (SkinMode::Data, FaultReason::OverrunBurst, |i| i.overruns = 3),
        ];
        for (mode, reason, poison) in cases {
            let mut s = active(Recovery::Manual, mode);
            let mut i = Inputs::healthy(1000 * MS, mode);
            assert_eq!(s.step(&i), None, "{reason}: healthy first");
            poison(&mut i);
            let t = s.step(&i).unwrap_or_else(|| panic!("{reason}: no transition"));
            assert_eq!((t.from, t.entered_fault()), (SupervisorState::Active, Some(reason)));
            assert!(!s.may_command());
            // Manual recovery refused while the cause persists.
            assert_eq!(s.request_recovery(i.now_ns), Err(RequestError::CauseStillPresent(reason)));
        }
    }

    #[test]
    fn silence_thresholds_are_per_mode() {
        // 200 ms without skin frames is a fault in data mode but fine in event mode (heartbeats ok).
        let mut s = active(Recovery::Auto, SkinMode::Event);
        let mut i = Inputs::healthy(1000 * MS, SkinMode::Event);
        i.last_skin_frame_ns = Some(800 * MS);
        i.last_heartbeat_ns = Some(600 * MS);
        assert_eq!(s.step(&i), None, "400 ms < heartbeat timeout");
        let mut s = active(Recovery::Auto, SkinMode::Data);
        i.mode = SkinMode::Data;
        assert_eq!(s.step(&i).and_then(|t| t.entered_fault()), Some(FaultReason::SkinSilence));
    }

    #[test]
    fn first_failing_check_wins() {
        let mut s = active(Recovery::Auto, SkinMode::Data);
        let mut i = Inputs::healthy(1000 * MS, SkinMode::Data);
        i.program_playing = false;
        i.rtde_connected = false;
        i.non_finite = true;
        assert_eq!(s.step(&i).and_then(|t| t.entered_fault()), Some(FaultReason::NonFinite));
    }

    #[test]
    fn auto_recovery_after_cause_clears_and_settles() {
        let mut s = active(Recovery::Auto, SkinMode::Data);
        let mut i = Inputs::healthy(1000 * MS, SkinMode::Data);
        i.safety_normal = false;
        assert_eq!(s.step(&i).unwrap().to, SupervisorState::Faulted(FaultReason::SafetyModeNotNormal));
        i.now_ns += 2 * MS;
        assert_eq!(s.step(&i), None, "still present");
        i.safety_normal = true;
        i.now_ns += 2 * MS;
        i.robot_state_ns = Some(i.now_ns);
        let t = s.step(&i).unwrap();
        assert_eq!(
            (t.from, t.to),
            (SupervisorState::Faulted(FaultReason::SafetyModeNotNormal), SupervisorState::Recovering)
        );
        assert!(!s.may_command());
        // Within the settle time: stays Recovering.
        i.now_ns += 199 * MS;
        i.robot_state_ns = Some(i.now_ns);
        i.last_skin_frame_ns = Some(i.now_ns);
        assert_eq!(s.step(&i), None);
        i.now_ns += MS;
        i.robot_state_ns = Some(i.now_ns);
        i.last_skin_frame_ns = Some(i.now_ns);
        // Settled, but the ramp is still braking: wait for it.
        i.command_stopped = false;
        assert_eq!(s.step(&i), None);
        i.command_stopped = true;
        assert_eq!(s.step(&i).map(|t| t.to), Some(SupervisorState::Active));
        assert!(s.may_command());
    }

    /// Resting, robot states come in batches (every hold exchange period): that period is allowed
    /// on top (25 ms in this test's config).
    #[test]
    fn a_resting_pipeline_allows_the_rest_exchange_period_on_top_of_stale_after() {
        let mut s = active(Recovery::Manual, SkinMode::Event);
        let mut i = Inputs::healthy(1000 * MS, SkinMode::Event);
        i.resting = true;
        i.robot_state_ns = Some(i.now_ns - 70 * MS);
        assert_eq!(s.step(&i), None, "70 ms old while resting: within 50 + 25 ms");
        i.robot_state_ns = Some(i.now_ns - 76 * MS);
        assert_eq!(s.step(&i).map(|t| t.to), Some(SupervisorState::Faulted(FaultReason::StaleRobotState)));
        let mut s = active(Recovery::Manual, SkinMode::Event);
        i.resting = false;
        i.robot_state_ns = Some(i.now_ns - 70 * MS);
        assert_eq!(s.step(&i).map(|t| t.to), Some(SupervisorState::Faulted(FaultReason::StaleRobotState)));
    }

    #[test]
    fn fault_during_recovering_faults_again() {
        let mut s = active(Recovery::Auto, SkinMode::Data);
        let mut i = Inputs::healthy(1000 * MS, SkinMode::Data);
        i.rtde_connected = false;
        s.step(&i);
        i.rtde_connected = true;
        assert_eq!(s.step(&i).map(|t| t.to), Some(SupervisorState::Recovering));
        i.now_ns += 10 * MS;
        i.robot_state_ns = Some(i.now_ns - 60 * MS);
        assert_eq!(s.step(&i).map(|t| t.to), Some(SupervisorState::Faulted(FaultReason::StaleRobotState)));
    }

    /// Every entry into Faulted is counted under its reason; staying faulted is not a new fault.
    #[test]
    fn the_fault_log_counts_each_entry_by_reason() {
        let mut s = active(Recovery::Auto, SkinMode::Data);
        assert_eq!((s.faults().total(), s.faults().newest()), (0, None));
        let mut i = Inputs::healthy(1000 * MS, SkinMode::Data);
        i.rtde_connected = false;
        s.step(&i);
        i.now_ns += 2 * MS;
        s.step(&i);
        assert_eq!(s.faults().count(FaultReason::RtdeLost), 1, "still the same fault");
        i.rtde_connected = true;
        s.step(&i);
        i.now_ns += 10 * MS;
        i.robot_state_ns = Some(i.now_ns - 60 * MS);
        s.step(&i);
        assert_eq!(s.state(), SupervisorState::Faulted(FaultReason::StaleRobotState));
        let log = s.faults();
        assert_eq!(log.total(), 2);
        assert_eq!(log.counts().collect::<Vec<_>>(), [(FaultReason::RtdeLost, 1), (FaultReason::StaleRobotState, 1)]);
        assert_eq!(log.newest(), Some((FaultReason::StaleRobotState, i.now_ns)));
        assert!(FaultReason::ALL.iter().enumerate().all(|(k, &r)| r as usize == k), "ALL is in index order");
    }

    #[test]
    fn manual_recovery_needs_the_request_and_a_clear_cause() {
        let mut s = active(Recovery::Manual, SkinMode::Data);
        let mut i = Inputs::healthy(1000 * MS, SkinMode::Data);
        i.non_finite = true;
        s.step(&i);
        i.non_finite = false;
        for k in 0..10 {
            i.now_ns += 2 * MS;
            i.robot_state_ns = Some(i.now_ns);
            i.last_skin_frame_ns = Some(i.now_ns);
            assert_eq!(s.step(&i), None, "manual: no automatic recovery (tick {k})");
        }
        assert_eq!(s.state(), SupervisorState::Faulted(FaultReason::NonFinite));
        let t = s.request_recovery(i.now_ns).unwrap();
        assert_eq!(t.to, SupervisorState::Recovering);
        i.now_ns += 200 * MS;
        i.robot_state_ns = Some(i.now_ns);
        i.last_skin_frame_ns = Some(i.now_ns);
        assert_eq!(s.step(&i).map(|t| t.to), Some(SupervisorState::Active));
    }

    #[test]
    fn recovery_returns_to_ready_if_never_active() {
        let mut s = Supervisor::new(cfg(Recovery::Auto));
        s.begin_connecting(0, 0, 0).unwrap();
        let mut i = Inputs::healthy(MS, SkinMode::Data);
        s.step(&i);
        assert_eq!(s.state(), SupervisorState::Ready);
        i.program_playing = false;
        assert_eq!(s.step(&i).map(|t| t.to), Some(SupervisorState::Faulted(FaultReason::ProgramNotPlaying)));
        i.program_playing = true;
        s.step(&i);
        i.now_ns += 200 * MS;
        i.robot_state_ns = Some(i.now_ns);
        i.last_skin_frame_ns = Some(i.now_ns);
        assert_eq!(s.step(&i).map(|t| t.to), Some(SupervisorState::Ready));
    }

    /// Moves `i` to time `t` with fresh robot state and skin frames.
    fn at(i: &mut Inputs, t: u64) {
        i.now_ns = t;
        i.robot_state_ns = Some(t);
        i.last_skin_frame_ns = Some(t);
        i.last_heartbeat_ns = Some(t);
    }

    #[test]
    fn storm_and_burst_windows() {
        let mut s = active(Recovery::Auto, SkinMode::Data);
        let mut i = Inputs::healthy(100 * MS, SkinMode::Data);
        // 4 gaps and 2 overruns in the first window [0, 1 s): below both limits.
        i.sequence_gaps = 4;
        i.overruns = 2;
        assert_eq!(s.step(&i), None);
        at(&mut i, 1000 * MS); // windows roll
        assert_eq!(s.step(&i), None);
        at(&mut i, 1500 * MS);
        i.sequence_gaps = 8; // 4 in this window
        assert_eq!(s.step(&i), None);
        i.overruns = 3; // 1 in this window: a single late wake-up is never a fault
        assert_eq!(s.step(&i), None);
        i.sequence_gaps = 9; // 5 in this window
        assert_eq!(s.step(&i).and_then(|t| t.entered_fault()), Some(FaultReason::SequenceGapStorm));
        // The storm clears only after a whole window with fewer gaps.
        at(&mut i, 1900 * MS);
        assert_eq!(s.step(&i), None);
        assert_eq!(s.last_problem(), Some(FaultReason::SequenceGapStorm));
        at(&mut i, 2000 * MS); // window [1 s, 2 s) had 5 gaps: still tripped
        assert_eq!(s.step(&i), None);
        at(&mut i, 3000 * MS); // window [2 s, 3 s) had none
        assert_eq!(s.step(&i).map(|t| t.to), Some(SupervisorState::Recovering));
        // Overrun burst: 3 overruns within one window.
        at(&mut i, 3500 * MS);
        i.overruns = 6;
        assert_eq!(s.step(&i).and_then(|t| t.entered_fault()), Some(FaultReason::OverrunBurst));
    }

    #[test]
    fn ramp_respects_deceleration_and_holds_zero() {
        let a = 3.0;
        let dt = 0.002;
        let mut r = Ramp::new(a);
        assert_eq!(r.step(dt), [0.0; DOF], "holds zero before start");
        let v0 = [1.2, -0.6, 0.3, 0.0, -1.5, 0.05];
        r.start(v0);
        assert_eq!(r.current(), v0);
        let mut prev = v0;
        let mut steps = 0;
        while !r.is_holding() {
            let v = r.step(dt);
            for j in 0..DOF {
                assert!((v[j] - prev[j]).abs() <= a * dt * (1.0 + 1e-9), "joint {j} step {steps}");
                assert!(v[j] * v0[j] >= 0.0, "never reverses");
                assert!(v[j].abs() <= prev[j].abs());
            }
            prev = v;
            steps += 1;
            assert!(steps < 10_000);
        }
        // 1.5 rad/s at 3 rad/s^2 = 0.5 s = 250 steps of 2 ms.
        assert_eq!(steps, 250);
        assert_eq!(prev, [0.0; DOF]);
        for _ in 0..100 {
            assert_eq!(r.step(dt), [0.0; DOF]);
        }
        // Restart from rest: nothing to do.
        r.start([0.0; DOF]);
        assert!(r.is_holding());
    }

    /// The arm slower than the ramp, the other way, at rest or unknown: the ramp goes on from
    /// the measured value at its own deceleration; where the arm is faster, the ramp is kept.
    #[test]
    fn a_ramp_held_to_the_arm_never_rises_above_it() {
        let mut r = Ramp::new(2.0);
        r.start([1.0, -0.8, 0.5, 0.4, 0.3, -0.2]);
        r.step(0.1); // 0.8 of the way: [0.8, -0.64, 0.4, 0.32, 0.24, -0.16]
        r.hold_to(&[0.2, -0.9, -0.1, 0.0, f64::NAN, -0.16]);
        let v = r.current();
        let expected = [0.2, -0.64, 0.0, 0.0, 0.0, -0.16];
        for j in 0..DOF {
            assert!((v[j] - expected[j]).abs() < 1e-12, "joint {j}: {v:?}");
        }
        // 0.64 rad/s at 2 rad/s^2: 0.32 s more.
        r.step(0.319);
        assert!(!r.is_holding());
        r.step(0.002);
        assert!(r.is_holding());
        // An arm at least as fast as the ramp changes nothing.
        let mut k = Ramp::new(2.0);
        k.start([0.5; DOF]);
        k.hold_to(&[0.6; DOF]);
        assert_eq!(k.current(), [0.5; DOF]);
    }

    #[test]
    fn ramp_with_bad_inputs() {
        let mut r = Ramp::new(2.0);
        r.start([f64::NAN, 1.0, f64::INFINITY, 0.0, 0.0, 0.0]);
        let v = r.step(0.002);
        assert_eq!(v[0], 0.0);
        assert_eq!(v[2], 0.0);
        assert!((v[1] - (1.0 - 0.004)).abs() < 1e-12);
        assert_eq!(r.step(f64::NAN), v, "non-finite dt does not advance");
        assert_eq!(r.step(-1.0), v);
        let mut z = Ramp::new(0.0);
        z.start([1.0; DOF]);
        assert!(z.is_holding());
        assert_eq!(z.step(0.002), [0.0; DOF]);
        assert_eq!(Ramp::fault(3.0).deceleration(), 3.0);
    }
}
