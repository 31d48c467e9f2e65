//! The robot link's policy, sans-IO: what the RTDE link does, decided from what it observes and
//! when. The link's IO (`daemon::robot_link`) reads the sockets, the timers and the
//! control loop's command slot, feeds what it saw here with its time (`now_ns`, monotonic), and
//! performs the [`Action`]s that come back in their order. Nothing here reads a clock, touches a
//! socket or logs: times are passed in and log lines are [`LinkEvent`]s.
//!
//! The link's states ([`RobotLinkState`], docs/runtime.md "The daemon's wiring", docs/robot-program.md
//! "Startup order"): **Connecting** (the whole handshake, with backoff) -> **SessionStarted** (the
//! session's first write is the neutral command) -> **Streaming** (per robot state: publish it,
//! send the newest command, upload the program when it is due) -> on a loss back to Connecting
//! (after the reconnect wait), or **Done** once the program was told to stop and has ended.
//!
//! The program's policy (docs/robot-program.md, "When the program ends on a live connection",
//! "Whose program plays", "After a reconnect"): the controller's input registers keep their last
//! values across RTDE sessions, so a new session first overwrites the last session's command with
//! the neutral one (mode Hold, zero velocity). The upload waits for the session's first states:
//! the first session replaces whatever runs; a later one uploads only if no program plays, none was
//! ended by an operator, and the command is zero; and only while the arm can run a program (robot
//! mode RUNNING, brakes released; safety mode normal or reduced). An upload stays due until the
//! program is seen PLAYING: a failed or rejected one is tried again every
//! [`PROGRAM_RESTART_INTERVAL`]. A stalled stream (no states) therefore never uploads, and a
//! program ended by an operator (seen ending on a live connection, not by its run watchdog) stays
//! ended across reconnects until it plays again (a paused one resumed by `play`) or an operator
//! re-arms the link (`skinctl recover`).
//!
//! A playing program counts as skind's only once it echoes a counter of this session
//! ([`ProgramOwnership`]); one that plays without echoing for two hold watchdog periods is another
//! one (a pendant `.urp`): skind leaves it alone like an operator's stop, and a re-arm replaces it.

use std::time::Duration;

use super::client::{Backoff, SessionInfo};
use super::error::RtdeError;
use super::ownership::{ProgramOwner, ProgramOwnership};
use super::params::RtdeParams;
use super::state::{CommandMode, RobotState, VelocityCommand, program_status, robot_mode, runtime_state};

/// At most one program upload per this long (across sessions too): the ended program's status
/// stays in its register, and the runtime state says "not playing", until the new one runs.
pub const PROGRAM_RESTART_INTERVAL: Duration = Duration::from_secs(2);

/// The wait after a connection attempt that failed for a reason a retry does not fix (the
/// configuration's).
pub const REFUSED_RETRY: Duration = Duration::from_secs(1);

/// What the control thread publishes for the robot each tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct OutputCommand {
    pub qd: [f64; 6],
    /// End the robot program with stopj (controlled stop finished).
    pub stop: bool,
}

/// The control loop's newest command as the link read it from its slot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Newest {
    /// Nothing published yet.
    Nothing,
    /// Every read attempt overlapped the control loop's write, and there was no earlier read.
    Unreadable,
    /// The command and how old it was when read [ns].
    Command { value: OutputCommand, age_ns: u64 },
}

impl Newest {
    fn stale(value: &OutputCommand, age_ns: u64, stale_after: Duration) -> bool {
        age_ns > stale_after.as_nanos() as u64 && !value.stop
    }

    /// What goes out: the command, or zero velocity if it is older than `stale_after` (the
    /// control thread stalled or ended: the robot must not go on at the last velocity) or none
    /// can be read; and whether a nonzero command was dropped as stale.
    pub fn outgoing(&self, stale_after: Duration) -> (OutputCommand, bool) {
        match *self {
            Newest::Command { value, age_ns } if Self::stale(&value, age_ns, stale_after) => {
                (OutputCommand::default(), value.qd.iter().any(|v| *v != 0.0))
            }
            Newest::Command { value, .. } => (value, false),
            Newest::Nothing | Newest::Unreadable => (OutputCommand::default(), false),
        }
    }

    /// Whether the next send carries a zero-velocity Run or Hold command (nothing published yet,
    /// zero, or stale); not a stop. A program is only uploaded then; not when the command cannot
    /// be read (nothing is known about it).
    pub fn is_still(&self, stale_after: Duration) -> bool {
        match *self {
            Newest::Nothing => true,
            Newest::Unreadable => false,
            Newest::Command { value, age_ns } => {
                !value.stop && (Self::stale(&value, age_ns, stale_after) || value.qd.iter().all(|v| *v == 0.0))
            }
        }
    }
}

/// The RTDE command for the control loop's newest output: Stop ends the program; while the loop
/// rests the program holds (its command is zero then anyway); otherwise Run.
pub fn command_of(out: &OutputCommand, resting: bool, acceleration: f64, counter: i32) -> VelocityCommand {
    let mode = match (out.stop, resting) {
        (true, _) => CommandMode::Stop,
        (false, true) => CommandMode::Hold,
        (false, false) => CommandMode::Run,
    };
    VelocityCommand { qd: if mode == CommandMode::Run { out.qd } else { [0.0; 6] }, acceleration, counter, mode }
}

/// The command a new session writes before anything else: the input registers still hold the last
/// session's (a velocity in mode Run, or Stop). Hold, not 0 ("no command"): a program still
/// running from before the loss reads anything but Run or Hold as stop and would end; in Hold it
/// ignores qd and decelerates the arm to rest at `acceleration`.
pub fn neutral_command(acceleration: f64, counter: i32) -> VelocityCommand {
    VelocityCommand { qd: [0.0; 6], acceleration, counter, mode: CommandMode::Hold }
}

/// Whether the controller would run an uploaded script now: the arm powered on with its brakes
/// released (robot mode RUNNING) and the safety mode normal or reduced. Otherwise it rejects the
/// script (an upload then only waits for the next try).
pub fn arm_can_run(state: &RobotState) -> bool {
    state.robot_mode == robot_mode::RUNNING && state.safety_ok()
}

/// The policy's settings, from the `[rtde]` section and the rest exchange period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkPolicyConfig {
    /// No robot state for this long ends a session (`stale_after_ms`); also the age past which a
    /// command goes out as zero.
    pub stale_after: Duration,
    /// Exchange period while the control loop rests ([`RtdeParams::hold_exchange_period`]).
    pub rest_period: Duration,
    /// speedj / stopj acceleration of every command [rad/s^2].
    pub acceleration: f64,
    /// A playing program that echoes no counter of this session for this long is another one.
    pub ownership_window_ns: u64,
    /// How much longer skind's confirmed program may, while it reports its final stop.
    pub stop_grace_ns: u64,
    /// The longest wait before a reconnect after a session that saw no robot state.
    pub stateless_max: Duration,
}

impl LinkPolicyConfig {
    pub fn new(rtde: &RtdeParams, rest_period: Duration) -> Self {
        // A peer that takes the handshake but sends no robot state (a stalled controller) ends
        // each session after stale_after_ms; the next connect waits a backoff that only a robot
        // state resets (a handshake alone resets the connect backoff): 50 ms doubling up to 200
        // ms, four connections a second instead of twenty, and a stream that comes back is
        // followed within 0.25 s. Never so long that the sessions' neutral commands stop feeding
        // the hold watchdog of a program that holds the arm (a write every hold_watchdog_ms): at
        // most half of it less one session's stale_after_ms.
        let stateless_max =
            Duration::from_millis((rtde.hold_watchdog_ms / 2).saturating_sub(rtde.stale_after_ms).min(200));
        Self {
            stale_after: Duration::from_millis(rtde.stale_after_ms),
            rest_period,
            acceleration: rtde.acceleration,
            // A foreign program counts after two hold watchdog periods without an echo; skind's
            // own, in its final stopj, after the longest stopj as well: full speed, pi rad/s, at
            // the stop deceleration (`acceleration`), ten times over for a speed slider down to
            // 10 %.
            ownership_window_ns: 2 * rtde.hold_watchdog_ms.max(1) * 1_000_000,
            stop_grace_ns: (10.0 * std::f64::consts::PI / rtde.acceleration.max(0.01) * 1e9) as u64,
            stateless_max,
        }
    }
}

/// The link's states (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RobotLinkState {
    /// The whole handshake, with backoff; after a loss, once the reconnect wait has passed.
    Connecting,
    /// The handshake went through: the neutral command is the session's first write.
    SessionStarted,
    /// The neutral command went out: robot states and commands flow.
    Streaming,
    /// The program was told to stop and has ended: the link ends.
    Done,
}

/// Lines the link logs (their text and level: `daemon::robot_link` and `link_log`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LinkEvent {
    /// A connection attempt failed: retried in `retry_in` (with the connect backoff), or, for an
    /// error a retry does not fix, `None` (tried again after [`REFUSED_RETRY`]).
    ConnectFailed { retry_in: Option<Duration> },
    /// "RTDE session started", with what the handshake settled.
    SessionStarted(SessionInfo),
    /// "RTDE stream lost": the session's stream closed, stalled or did not decode.
    StreamLost,
    /// "uploading the robot program" (the first try, or a re-arm's).
    Uploading,
    /// "the robot program is not playing: uploading it again".
    UploadingAgain,
    /// "robot program uploaded": the controller took the script.
    Uploaded,
    /// "robot program upload failed": refused, broken off, or rejected by the controller; tried
    /// again [`PROGRAM_RESTART_INTERVAL`] later.
    UploadFailed,
    /// "robot program re-armed by an operator".
    Rearmed,
    /// "a program that is not skind's plays", with whether the next upload replaces it.
    ForeignProgram { program_counter: i32, window_ms: u64, replacing: bool },
    /// "robot program PLAYING".
    Playing,
    /// "robot program ended by its run watchdog": uploaded again.
    EndedByRunWatchdog,
    /// "robot program no longer playing: left as it is".
    LeftAsItIs { runtime_state: u32, program_status: i32 },
}

/// What the link's IO does, in order.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Action {
    /// Write this command; `stale`: a nonzero command was older than `stale_after` and goes out
    /// as zero (counted).
    Send { command: VelocityCommand, stale: bool },
    /// Upload the robot program (in a task of its own: its end and the controller's answer come
    /// back as [`LinkPolicy::upload_ended`] and [`LinkPolicy::upload_rejected`]); `restart`: after
    /// its run watchdog ended it (counted as a program restart).
    Upload { restart: bool },
    /// Log a line.
    Log(LinkEvent),
    /// Connect again after this wait (zero: at once).
    Reconnect { after: Duration },
    /// The link is done (the program was told to stop and has ended).
    Finish,
}

/// How an upload task ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum UploadEnd {
    /// The script was written.
    Written,
    /// The script interface refused, timed out or broke off.
    Failed,
    /// The task itself was lost (it panicked): nothing is known of the upload.
    Lost,
}

/// What one RTDE session knows.
#[derive(Debug, Clone)]
struct Session {
    /// This session still has to decide on an upload (at its first states); stays set until the
    /// program is seen PLAYING after an upload went through.
    upload_due: bool,
    /// The program's run watchdog ended it on this connection.
    restart_due: bool,
    /// An upload task of this session is in flight.
    uploading: bool,
    got_state: bool,
    /// When the newest robot state (or the session's start) was seen [ns].
    last_state_ns: u64,
    /// The newest robot state, for the upload decision once it is published.
    state: RobotState,
    was_resting: bool,
    ownership: ProgramOwnership,
}

/// What the link remembers of the program across sessions.
#[derive(Debug, Clone, Copy)]
struct Program {
    /// The last upload try (rate limit) [ns].
    last_upload_ns: Option<u64>,
    /// The last upload went to a controller whose program was paused...
    pausing_upload: bool,
    /// ...and it went through: one more upload may follow at once (see [`LinkPolicy::upload_ended`]).
    stopped_a_paused_one: bool,
    /// The next upload replaces whatever plays: until the first upload goes through, and again
    /// after an operator's re-arm; otherwise a playing program is left alone.
    replace_any: bool,
    /// `replace_any` before the newest upload (restored when the controller rejects it).
    replace_any_before_upload: bool,
    /// skind's program was seen ending on a live connection in a way skind leaves alone (an
    /// operator's stop, the hold watchdog, a protective or emergency stop), or another program
    /// plays: so until skind's program plays again or an operator re-arms the link.
    left_ended: bool,
}

/// The robot link's policy (module docs). One per link, across its sessions.
#[derive(Debug, Clone)]
pub struct LinkPolicy {
    cfg: LinkPolicyConfig,
    state: RobotLinkState,
    /// The newest watchdog counter written (every send increments it).
    counter: i32,
    /// The wait before a reconnect after a session without a robot state.
    stateless: Backoff,
    program: Program,
    session: Session,
    /// skind's program plays (it echoed a counter of this session).
    playing: bool,
    /// Another program plays.
    foreign: bool,
    /// A Stop command was sent.
    program_stopped: bool,
}

impl LinkPolicy {
    pub fn new(cfg: LinkPolicyConfig) -> Self {
        let stateless = Backoff::new(cfg.stateless_max.min(Duration::from_millis(50)), cfg.stateless_max);
        Self {
            cfg,
            state: RobotLinkState::Connecting,
            counter: 0,
            stateless,
            program: Program {
                last_upload_ns: None,
                pausing_upload: false,
                stopped_a_paused_one: false,
                replace_any: true,
                replace_any_before_upload: true,
                left_ended: false,
            },
            session: Session::new(&cfg, 0, 0),
            playing: false,
            foreign: false,
            program_stopped: false,
        }
    }

    pub fn config(&self) -> &LinkPolicyConfig {
        &self.cfg
    }

    pub fn state(&self) -> RobotLinkState {
        self.state
    }

    /// A session is up (SessionStarted or Streaming).
    pub fn connected(&self) -> bool {
        matches!(self.state, RobotLinkState::SessionStarted | RobotLinkState::Streaming)
    }

    /// skind's program plays: a program plays and it echoed a counter of this session. The
    /// control loop takes the program for playing only then.
    pub fn playing(&self) -> bool {
        self.playing
    }

    /// A program that is not skind's plays.
    pub fn foreign_program(&self) -> bool {
        self.foreign
    }

    /// A Stop command was sent (the program is told to end).
    pub fn program_stopped(&self) -> bool {
        self.program_stopped
    }

    /// Connecting: a connection attempt failed (`retry_in`: [`LinkEvent::ConnectFailed`]).
    pub fn connect_failed(&mut self, retry_in: Option<Duration>, out: &mut Vec<Action>) {
        out.push(Action::Log(LinkEvent::ConnectFailed { retry_in }));
        if retry_in.is_none() {
            out.push(Action::Reconnect { after: REFUSED_RETRY });
        }
    }

    /// Connecting -> SessionStarted: the handshake went through at `now_ns`. Before anything
    /// else the session overwrites the last session's command in the input registers.
    pub fn session_started(&mut self, info: &SessionInfo, now_ns: u64, out: &mut Vec<Action>) {
        self.state = RobotLinkState::SessionStarted;
        self.playing = false;
        self.foreign = false;
        out.push(Action::Log(LinkEvent::SessionStarted(*info)));
        self.counter = self.counter.wrapping_add(1);
        self.session = Session::new(&self.cfg, now_ns, self.counter);
        out.push(Action::Send { command: neutral_command(self.cfg.acceleration, self.counter), stale: false });
    }

    /// SessionStarted -> Streaming: the neutral command went out.
    pub fn neutral_sent(&mut self) {
        if self.state == RobotLinkState::SessionStarted {
            self.state = RobotLinkState::Streaming;
        }
    }

    /// The session's stream was lost (closed, stalled, bytes that do not decode, or a write that
    /// failed): Done if the program was told to stop, otherwise Connecting again,
    /// after the stateless wait if the session got no robot state.
    pub fn stream_lost(&mut self, out: &mut Vec<Action>) {
        let streamed = self.state == RobotLinkState::Streaming;
        self.playing = false;
        self.foreign = false;
        out.push(Action::Log(LinkEvent::StreamLost));
        if self.program_stopped {
            self.state = RobotLinkState::Done;
            out.push(Action::Finish);
            return;
        }
        self.state = RobotLinkState::Connecting;
        let after = if streamed && !self.session.got_state && !self.cfg.stateless_max.is_zero() {
            self.stateless.next_delay()
        } else {
            Duration::ZERO
        };
        out.push(Action::Reconnect { after });
    }

    /// Sends the control loop's newest command with the next watchdog counter (every send but the
    /// neutral one goes through here). `resting`: the control loop rests (mode Hold).
    pub fn send(&mut self, newest: Newest, resting: bool, out: &mut Vec<Action>) {
        let (command, stale) = newest.outgoing(self.cfg.stale_after);
        self.counter = self.counter.wrapping_add(1);
        if command.stop {
            self.program_stopped = true;
        }
        out.push(Action::Send { command: command_of(&command, resting, self.cfg.acceleration, self.counter), stale });
    }

    /// The control loop says whether it rests; true when a rest begins (the IO then sends the
    /// newest command at once, in mode Hold: the rest may have begun after the last per-package
    /// send, which went out in mode Run, and the program's run watchdog would end it before the
    /// first batch).
    pub fn rest_observed(&mut self, resting: bool) -> bool {
        let begins = resting && !self.session.was_resting;
        self.session.was_resting = resting;
        begins
    }

    /// The control loop rang (a prompt send, or the end of a rest) at `now_ns` with no new robot
    /// state: its command goes out now, unless the stream has stalled (no state for
    /// `stale_after`; in a rest's batched exchange, for a rest period more, as batches come a
    /// rest period apart). `resting`: the control loop rests now (the command's mode).
    pub fn rung(
        &mut self,
        now_ns: u64,
        newest: Newest,
        batched: bool,
        resting: bool,
        out: &mut Vec<Action>,
    ) -> Result<(), RtdeError> {
        let after = if batched { self.cfg.stale_after + self.cfg.rest_period } else { self.cfg.stale_after };
        if now_ns.saturating_sub(self.session.last_state_ns) >= after.as_nanos() as u64 {
            return Err(RtdeError::Stalled { after });
        }
        self.send(newest, resting, out);
        Ok(())
    }

    /// An upload task ended.
    pub fn upload_ended(&mut self, end: UploadEnd, out: &mut Vec<Action>) {
        self.session.uploading = false;
        match end {
            // The controller took the script: that was the one replacement of whatever played.
            // If another program still plays (the controller ignored the script, or an operator
            // started theirs again), it is left alone.
            UploadEnd::Written => {
                out.push(Action::Log(LinkEvent::Uploaded));
                self.program.replace_any = false;
                // A controller with a paused program (a protective stop, or booted and not yet
                // started) only stops it on a script and does not start the script (UR Client
                // Library issue #123): the next upload goes at once once the states show it
                // stopped, not at the rate limit.
                self.program.stopped_a_paused_one = std::mem::take(&mut self.program.pausing_upload);
            }
            UploadEnd::Failed => out.push(Action::Log(LinkEvent::UploadFailed)),
            UploadEnd::Lost => {}
        }
    }

    /// The controller rejected the script it took (a runtime exception): the upload did not go
    /// through after all. Whatever played is still to be replaced (if it was), and no fast retry;
    /// the program not playing keeps the upload due.
    pub fn upload_rejected(&mut self, out: &mut Vec<Action>) {
        out.push(Action::Log(LinkEvent::UploadFailed));
        self.program.replace_any = self.program.replace_any_before_upload;
        self.program.stopped_a_paused_one = false;
    }

    /// A robot state arrived at `now_ns`; `rearm`: an operator re-armed the link since the last
    /// one (`skinctl recover`). Decides whose program plays ([`Self::playing`]: set before the
    /// state is published); [`Self::state_published`] follows once it is.
    pub fn robot_state(&mut self, state: &RobotState, now_ns: u64, rearm: bool, out: &mut Vec<Action>) {
        let s = &mut self.session;
        s.last_state_ns = now_ns;
        s.state = *state;
        if !s.got_state {
            s.got_state = true;
            self.stateless.reset();
        }
        // On the controller's clock: states a stalled link reads late are judged at the time
        // they were made.
        let made_ns =
            if state.timestamp.is_finite() && state.timestamp >= 0.0 { (state.timestamp * 1e9) as u64 } else { now_ns };
        let owner = s.ownership.observe(state, made_ns, self.counter);
        let (ours, foreign) = (owner == ProgramOwner::Skind, owner == ProgramOwner::Foreign);
        let was_ours = std::mem::replace(&mut self.playing, ours);
        let p = &mut self.program;
        // The operator has decided that skind's program may run again; the upload follows the
        // usual rules.
        if rearm {
            if p.left_ended {
                out.push(Action::Log(LinkEvent::Rearmed));
            }
            p.left_ended = false;
            s.upload_due = true;
            p.replace_any = true;
        }
        if foreign != std::mem::replace(&mut self.foreign, foreign) && foreign {
            let window_ms = s.ownership.window_ns() / 1_000_000;
            let program_counter = state.program_counter;
            out.push(Action::Log(LinkEvent::ForeignProgram { program_counter, window_ms, replacing: p.replace_any }));
            if !p.replace_any {
                p.left_ended = true;
            }
        }
        if ours {
            p.left_ended = false;
            p.replace_any = false;
            if !was_ours {
                out.push(Action::Log(LinkEvent::Playing));
            }
        }
        if was_ours && !ours {
            if self.program_stopped {
                self.state = RobotLinkState::Done;
                out.push(Action::Finish);
                return;
            }
            // The program's run watchdog ended it (skind's commands stalled for stale_after_ms):
            // the cause was skind's, so it is uploaded again. A program ended any other way stays
            // ended: skind does not override an operator, on this connection or after a
            // reconnect. A foreign one was replaced without a state that showed it ending: above.
            if foreign {
            } else if state.program_status == program_status::STOPPED_BY_WATCHDOG {
                out.push(Action::Log(LinkEvent::EndedByRunWatchdog));
                s.restart_due = true;
            } else {
                out.push(Action::Log(LinkEvent::LeftAsItIs {
                    runtime_state: state.runtime_state,
                    program_status: state.program_status,
                }));
                p.left_ended = true;
            }
        }
    }

    /// The newest robot state was published at `now_ns`, and `newest` is the command read after
    /// it: the upload, if due, then the command's send.
    pub fn state_published(&mut self, now_ns: u64, newest: Newest, resting: bool, out: &mut Vec<Action>) {
        self.upload_if_due(now_ns, newest, out);
        self.send(newest, resting, out);
    }

    /// The upload: the first session's replaces whatever runs; a later session's only if no
    /// program plays (one that still runs from before the loss goes on with this session's
    /// commands), and a restart after the run watchdog. Never while an operator's stop holds, only
    /// while the arm can run it (powered on, brakes released, no safety stop: the controller
    /// rejects it otherwise), and only once the command is zero (the fault ramp has ended), so
    /// that the new program does not start the arm moving: it waits for a fresh command, and the
    /// supervisor decides when motion resumes. It stays due until the program plays after an
    /// upload went through: a refused or rejected upload is tried again at the rate limit.
    fn upload_if_due(&mut self, now_ns: u64, newest: Newest, out: &mut Vec<Action>) {
        let (s, p) = (&mut self.session, &mut self.program);
        if !(s.upload_due || s.restart_due) || s.uploading || p.left_ended || self.program_stopped {
            return;
        }
        if self.playing {
            s.upload_due = false;
            s.restart_due = false;
            return;
        }
        if s.state.is_playing() && !p.replace_any {
            // Wait for the echo to tell whose program plays (foreign: left alone).
            return;
        }
        let interval_ns = PROGRAM_RESTART_INTERVAL.as_nanos() as u64;
        let rate_allows = p.last_upload_ns.is_none_or(|t| now_ns.saturating_sub(t) >= interval_ns)
            || p.stopped_a_paused_one && s.state.runtime_state == runtime_state::STOPPED;
        if !(arm_can_run(&s.state) && rate_allows && newest.is_still(self.cfg.stale_after)) {
            return;
        }
        if p.last_upload_ns.is_some() && !s.restart_due {
            out.push(Action::Log(LinkEvent::UploadingAgain));
        } else if !s.restart_due {
            out.push(Action::Log(LinkEvent::Uploading));
        }
        out.push(Action::Upload { restart: s.restart_due });
        s.uploading = true;
        p.replace_any_before_upload = p.replace_any;
        p.last_upload_ns = Some(now_ns);
        p.pausing_upload = s.state.runtime_state == runtime_state::PAUSED;
        p.stopped_a_paused_one = false;
    }
}

impl Session {
    fn new(cfg: &LinkPolicyConfig, now_ns: u64, first_counter: i32) -> Self {
        Self {
            upload_due: true,
            restart_due: false,
            uploading: false,
            got_state: false,
            last_state_ns: now_ns,
            state: RobotState::default(),
            was_resting: false,
            ownership: ProgramOwnership::new(cfg.ownership_window_ns, cfg.stop_grace_ns, first_counter),
        }
    }
}

#[cfg(test)]
mod tests {
    //! The policy on a virtual clock: each test drives it with observations at chosen times and
    //! asserts the actions and when they came.

    use super::*;
    use crate::rtde::state::safety_mode;

    const MS: u64 = 1_000_000;
    const S: u64 = 1_000 * MS;

    fn cfg() -> LinkPolicyConfig {
        LinkPolicyConfig {
            stale_after: Duration::from_millis(50),
            rest_period: Duration::from_millis(100),
            acceleration: 1.0,
            ownership_window_ns: 1000 * MS,
            stop_grace_ns: 0,
            stateless_max: Duration::from_millis(200),
        }
    }

    fn info() -> SessionInfo {
        SessionInfo {
            protocol: crate::rtde::ProtocolVersion::V2,
            controller: crate::rtde::ControllerVersion { major: 5, minor: 11, bugfix: 0, build: 0 },
            frequency: 500.0,
            output_recipe_id: Some(1),
            input_recipe_id: 2,
        }
    }

    const STILL: Newest = Newest::Nothing;

    /// The link driven by a test: the policy, the virtual clock, and every action with its time.
    struct Link {
        p: LinkPolicy,
        t: u64,
        actions: Vec<(u64, Action)>,
        /// The program's echo: what the controller's program register says.
        echo: i32,
    }

    impl Link {
        fn new() -> Self {
            Self { p: LinkPolicy::new(cfg()), t: 10 * S, actions: Vec::new(), echo: 0 }
        }

        fn take(&mut self, f: impl FnOnce(&mut LinkPolicy, u64, &mut Vec<Action>)) -> Vec<Action> {
            let mut out = Vec::new();
            f(&mut self.p, self.t, &mut out);
            self.actions.extend(out.iter().map(|a| (self.t, *a)));
            out
        }

        fn connect(&mut self) -> Vec<Action> {
            let out = self.take(|p, t, out| p.session_started(&info(), t, out));
            self.p.neutral_sent();
            out
        }

        /// One robot state at the clock's time and the exchange that follows (no re-arm).
        fn state(&mut self, s: RobotState) -> Vec<Action> {
            self.state_with(s, false, STILL)
        }

        fn state_with(&mut self, mut s: RobotState, rearm: bool, newest: Newest) -> Vec<Action> {
            s.timestamp = self.t as f64 / 1e9;
            let mut out = self.take(|p, t, out| p.robot_state(&s, t, rearm, out));
            if !out.contains(&Action::Finish) {
                out.extend(self.take(|p, t, out| p.state_published(t, newest, false, out)));
            }
            out
        }

        /// skind's program plays and echoes the newest counter.
        fn ours(&mut self) -> RobotState {
            self.echo = self.p.counter;
            playing(self.echo)
        }

        /// States every 2 ms for `ms`, made by `make`; the actions other than sends.
        fn run_for(&mut self, ms: u64, mut make: impl FnMut(&mut Self) -> RobotState) -> Vec<(u64, Action)> {
            let mut seen = Vec::new();
            for _ in 0..ms / 2 {
                self.t += 2 * MS;
                let s = make(self);
                let t = self.t;
                seen.extend(self.state(s).into_iter().filter(|a| !is_send(a)).map(|a| (t, a)));
            }
            seen
        }

        fn uploads(&self) -> Vec<(u64, bool)> {
            self.actions
                .iter()
                .filter_map(|(t, a)| if let Action::Upload { restart } = a { Some((*t, *restart)) } else { None })
                .collect()
        }
    }

    fn is_send(a: &Action) -> bool {
        matches!(a, Action::Send { .. })
    }

    fn logs(actions: &[Action]) -> Vec<LinkEvent> {
        actions.iter().filter_map(|a| if let Action::Log(e) = a { Some(*e) } else { None }).collect()
    }

    /// The arm can run a program; none plays.
    fn idle() -> RobotState {
        RobotState {
            robot_mode: robot_mode::RUNNING,
            safety_mode: safety_mode::NORMAL,
            runtime_state: runtime_state::STOPPED,
            ..RobotState::default()
        }
    }

    fn playing(echo: i32) -> RobotState {
        RobotState {
            runtime_state: runtime_state::PLAYING,
            program_counter: echo,
            program_status: program_status::RUNNING,
            ..idle()
        }
    }

    /// No program plays; the registers hold the last program's status and echo.
    fn ended(status: i32, echo: i32) -> RobotState {
        RobotState { program_status: status, program_counter: echo, ..idle() }
    }

    /// A link whose first upload went through and whose program plays.
    fn playing_link() -> Link {
        let mut l = Link::new();
        l.connect();
        assert_eq!(l.state(idle()).iter().filter(|a| !is_send(a)).count(), 2);
        l.take(|p, _, out| p.upload_ended(UploadEnd::Written, out));
        l.t += 20 * MS;
        let ours = l.ours();
        assert_eq!(logs(&l.state(ours)), [LinkEvent::Playing]);
        assert!(l.p.playing());
        l
    }

    #[test]
    fn a_session_writes_the_neutral_command_first_and_then_one_command_per_state() {
        let mut l = Link::new();
        let out = l.connect();
        assert_eq!(
            out,
            [
                Action::Log(LinkEvent::SessionStarted(info())),
                Action::Send { command: neutral_command(1.0, 1), stale: false },
            ]
        );
        assert_eq!(l.p.state(), RobotLinkState::Streaming);
        assert!(l.p.connected() && !l.p.playing());
        let moving = OutputCommand { qd: [0.1; 6], stop: false };
        l.t += 2 * MS;
        let out = l.state_with(playing(0), false, Newest::Command { value: moving, age_ns: MS });
        let Some(Action::Send { command, stale: false }) = out.last() else { panic!("{out:?}") };
        assert_eq!((command.counter, command.mode, command.qd), (2, CommandMode::Run, [0.1; 6]));
    }

    /// The first session uploads at its first state; the program ended by its run watchdog is
    /// uploaded again on the same connection, as a restart, at most once per 2 s (counting the
    /// first upload), and only once the command is zero.
    #[test]
    fn a_run_watchdog_stop_is_restarted_at_the_rate_limit_once_the_command_is_zero() {
        let mut l = playing_link();
        let echo = l.echo;
        let first_upload = l.uploads()[0].0;
        assert_eq!(first_upload, 10 * S);
        l.t = first_upload + 500 * MS;
        assert_eq!(logs(&l.state(ended(program_status::STOPPED_BY_WATCHDOG, echo))), [LinkEvent::EndedByRunWatchdog]);
        assert!(!l.p.playing());
        // Not before 2 s after the last upload; then not while the command moves.
        assert_eq!(l.run_for(1498, |_| ended(program_status::STOPPED_BY_WATCHDOG, echo)), []);
        l.t = first_upload + 2 * S;
        let moving = Newest::Command { value: OutputCommand { qd: [0.3; 6], stop: false }, age_ns: MS };
        let out = l.state_with(ended(program_status::STOPPED_BY_WATCHDOG, echo), false, moving);
        assert!(out.iter().all(is_send), "{out:?}");
        l.t += 2 * MS;
        // A stale command counts as zero.
        let stale = Newest::Command { value: OutputCommand { qd: [0.3; 6], stop: false }, age_ns: 60 * MS };
        let out = l.state_with(ended(program_status::STOPPED_BY_WATCHDOG, echo), false, stale);
        assert_eq!(out[0], Action::Upload { restart: true }, "a restart logs its own line only: {out:?}");
        let Action::Send { command, stale: true } = out[1] else { panic!("{out:?}") };
        assert_eq!((command.qd, command.mode), ([0.0; 6], CommandMode::Run));
        assert_eq!(l.uploads(), [(first_upload, false), (first_upload + 2 * S + 2 * MS, true)]);
    }

    /// An upload that failed or that the controller rejected stays due and is tried again 2 s
    /// after the last try ("uploading it again").
    #[test]
    fn a_failed_or_rejected_upload_is_tried_again_every_two_seconds() {
        let mut l = Link::new();
        l.connect();
        l.state(idle());
        l.take(|p, _, out| p.upload_ended(UploadEnd::Failed, out));
        assert_eq!(l.run_for(1998, |_| idle()), []);
        l.t += 2 * MS;
        assert_eq!(logs(&l.state(idle())), [LinkEvent::UploadingAgain]);
        // Written, then rejected by the controller: whatever played is still to be replaced.
        l.take(|p, _, out| p.upload_ended(UploadEnd::Written, out));
        assert_eq!(logs(&l.take(|p, _, out| p.upload_rejected(out))), [LinkEvent::UploadFailed]);
        l.run_for(1998, |_| playing(0));
        l.t += 2 * MS;
        assert_eq!(logs(&l.state(playing(0))), [LinkEvent::UploadingAgain], "it replaces the program that plays");
        let t0 = 10 * S;
        assert_eq!(l.uploads(), [(t0, false), (t0 + 2 * S, false), (t0 + 4 * S, false)]);
    }

    /// No upload while the arm cannot run a program (powered off, a protective stop): it goes
    /// once the arm can.
    #[test]
    fn the_upload_waits_until_the_arm_can_run_it() {
        let mut l = Link::new();
        l.connect();
        let off = RobotState { robot_mode: robot_mode::POWER_OFF, ..idle() };
        assert_eq!(l.run_for(5000, |_| off), []);
        let stop = RobotState { safety_mode: safety_mode::PROTECTIVE_STOP, ..idle() };
        assert_eq!(l.run_for(100, |_| stop), []);
        l.t += 2 * MS;
        assert_eq!(logs(&l.state(idle())), [LinkEvent::Uploading]);
        assert_eq!(l.uploads(), [(10 * S + 5102 * MS, false)]);
    }

    /// A program that plays without echoing this session's counter for the window (a pendant
    /// `.urp`) is foreign: after skind's first upload went through it is left alone, with or
    /// without a reconnect, until an operator's re-arm; the upload then replaces it.
    #[test]
    fn a_foreign_program_is_left_alone_until_a_rearm_replaces_it() {
        let mut l = playing_link();
        // An operator stops skind's program and plays a .urp: the echo stays put.
        let echo = l.echo;
        l.t += 2 * MS;
        assert_eq!(
            logs(&l.state(ended(program_status::STOPPED, echo))),
            [LinkEvent::LeftAsItIs { runtime_state: runtime_state::STOPPED, program_status: program_status::STOPPED }]
        );
        let start = l.t;
        let seen = l.run_for(1100, |_| playing(echo));
        assert_eq!(
            seen,
            [(
                start + 1004 * MS,
                Action::Log(LinkEvent::ForeignProgram { program_counter: echo, window_ms: 1000, replacing: false })
            )]
        );
        assert!(l.p.foreign_program() && !l.p.playing());
        // A reconnect changes nothing.
        l.take(|p, _, out| p.stream_lost(out));
        assert!(!l.p.foreign_program());
        l.connect();
        assert_eq!(l.run_for(3000, |_| playing(echo)).len(), 1, "the foreign line again, nothing more");
        assert_eq!(l.uploads().len(), 1);
        // The operator's re-arm: the next upload replaces whatever plays.
        l.t += 2 * MS;
        let out = l.state_with(playing(echo), true, STILL);
        assert_eq!(logs(&out), [LinkEvent::Rearmed, LinkEvent::UploadingAgain]);
        assert_eq!(out[2], Action::Upload { restart: false });
    }

    /// The first upload after skind starts replaces whatever plays: a foreign program found then
    /// is logged as replaced, and the upload stays due (here it failed) until skind's plays.
    #[test]
    fn the_first_upload_replaces_a_foreign_program() {
        let mut l = Link::new();
        l.connect();
        assert_eq!(logs(&l.state(playing(57))), [LinkEvent::Uploading]);
        l.take(|p, _, out| p.upload_ended(UploadEnd::Failed, out));
        let seen = l.run_for(2000, |_| playing(57));
        let foreign = LinkEvent::ForeignProgram { program_counter: 57, window_ms: 1000, replacing: true };
        assert_eq!(
            seen,
            [
                (10 * S + 1002 * MS, Action::Log(foreign)),
                (10 * S + 2 * S, Action::Log(LinkEvent::UploadingAgain)),
                (10 * S + 2 * S, Action::Upload { restart: false })
            ]
        );
        assert!(l.p.foreign_program());
    }

    /// A controller whose program was paused only stops it on a script (UR Client Library issue
    /// #123): the upload that went to it is followed by the next as soon as the states show the
    /// program stopped, not at the rate limit.
    #[test]
    fn an_upload_to_a_paused_program_is_followed_at_once_when_it_has_stopped() {
        let mut l = Link::new();
        l.connect();
        let paused = RobotState { runtime_state: runtime_state::PAUSED, ..playing(0) };
        l.state(paused);
        l.take(|p, _, out| p.upload_ended(UploadEnd::Written, out));
        assert_eq!(l.run_for(300, |_| paused), []);
        l.t += 2 * MS;
        assert_eq!(logs(&l.state(idle())), [LinkEvent::UploadingAgain]);
        assert_eq!(l.uploads(), [(10 * S, false), (10 * S + 302 * MS, false)]);
        // That one went to a stopped program: the next waits for the rate limit again.
        l.take(|p, _, out| p.upload_ended(UploadEnd::Written, out));
        assert_eq!(l.run_for(1000, |_| idle()), []);
    }

    /// A program ended by an operator stays ended across a reconnect; a paused program resumed
    /// (`play`) counts as skind's again once it echoes.
    #[test]
    fn an_operators_stop_survives_a_reconnect_and_a_resumed_program_is_skinds() {
        let mut l = playing_link();
        let echo = l.echo;
        l.t += 2 * MS;
        l.state(ended(program_status::STOPPED, echo));
        l.take(|p, _, out| p.stream_lost(out));
        l.connect();
        assert_eq!(l.run_for(5000, |_| ended(program_status::STOPPED, echo)), []);
        assert_eq!(l.uploads().len(), 1);
        l.run_for(2, |_| playing(0));
        let seen = l.run_for(4, |l| l.ours());
        assert_eq!(seen, [(l.t - 2 * MS, Action::Log(LinkEvent::Playing))]);
    }

    /// Stateless sessions (a peer that takes the handshake and sends no robot state): the
    /// reconnect waits 50 ms doubling up to 200 ms; a robot state resets the wait; a session
    /// whose neutral command did not go out reconnects at once.
    #[test]
    fn stateless_sessions_back_off_from_50_to_200_ms_and_a_state_resets_it() {
        let mut l = Link::new();
        let mut waits = Vec::new();
        for _ in 0..5 {
            l.connect();
            l.t += 50 * MS;
            let out = l.take(|p, _, out| p.stream_lost(out));
            assert_eq!(out[0], Action::Log(LinkEvent::StreamLost));
            let Action::Reconnect { after } = out[1] else { panic!("{out:?}") };
            waits.push(after.as_millis());
            l.t += after.as_nanos() as u64;
        }
        assert_eq!(waits, [50, 100, 200, 200, 200]);
        l.connect();
        l.state(idle());
        let out = l.take(|p, _, out| p.stream_lost(out));
        assert_eq!(out[1], Action::Reconnect { after: Duration::ZERO }, "a session with states reconnects at once");
        l.connect();
        assert_eq!(l.take(|p, _, out| p.stream_lost(out))[1], Action::Reconnect { after: Duration::from_millis(50) });
        // The neutral command did not go out: at once.
        l.take(|p, t, out| p.session_started(&info(), t, out));
        assert_eq!(l.take(|p, _, out| p.stream_lost(out))[1], Action::Reconnect { after: Duration::ZERO });
        assert_eq!(l.p.state(), RobotLinkState::Connecting);
    }

    /// The stateless wait never keeps the sessions' neutral commands from feeding the hold
    /// watchdog: at most half of it less `stale_after_ms`, 200 ms at most.
    #[test]
    fn the_stateless_wait_is_bounded_by_the_hold_watchdog() {
        let section = |hold, stale| RtdeParams { hold_watchdog_ms: hold, stale_after_ms: stale, ..Default::default() };
        let max = |hold, stale| LinkPolicyConfig::new(&section(hold, stale), Duration::from_millis(100)).stateless_max;
        assert_eq!(max(500, 50), Duration::from_millis(200));
        assert_eq!(max(300, 50), Duration::from_millis(100));
        assert_eq!(max(120, 60), Duration::ZERO);
        let mut l = Link {
            p: LinkPolicy::new(LinkPolicyConfig { stateless_max: Duration::from_millis(30), ..cfg() }),
            ..Link::new()
        };
        let waits: Vec<_> = (0..3)
            .map(|_| {
                l.connect();
                match l.take(|p, _, out| p.stream_lost(out))[1] {
                    Action::Reconnect { after } => after.as_millis(),
                    a => panic!("{a:?}"),
                }
            })
            .collect();
        assert_eq!(waits, [30, 30, 30]);
        // None at all: at once.
        let mut l =
            Link { p: LinkPolicy::new(LinkPolicyConfig { stateless_max: Duration::ZERO, ..cfg() }), ..Link::new() };
        l.connect();
        assert_eq!(l.take(|p, _, out| p.stream_lost(out))[1], Action::Reconnect { after: Duration::ZERO });
    }

    /// A failed connection attempt is logged; one a retry does not fix waits 1 s.
    #[test]
    fn a_refused_connection_is_tried_again_after_a_second() {
        let mut l = Link::new();
        let retried = Some(Duration::from_millis(100));
        assert_eq!(
            l.take(|p, _, out| p.connect_failed(retried, out)),
            [Action::Log(LinkEvent::ConnectFailed { retry_in: retried })]
        );
        let out = l.take(|p, _, out| p.connect_failed(None, out));
        assert_eq!(out[1], Action::Reconnect { after: REFUSED_RETRY });
    }

    /// Resting: the command goes out in mode Hold; a ring without a new state sends at once, and
    /// the stream counts as stalled only a rest period after `stale_after` (batched), or after
    /// `stale_after` otherwise.
    #[test]
    fn a_rest_holds_the_program_and_a_ring_sends_unless_the_stream_stalled() {
        let mut l = playing_link();
        assert!(l.p.rest_observed(true), "a rest begins");
        assert!(!l.p.rest_observed(true));
        let out = l.take(|p, _, out| p.send(STILL, true, out));
        let Action::Send { command, .. } = out[0] else { panic!("{out:?}") };
        assert_eq!(command.mode, CommandMode::Hold);
        let last_state = l.t;
        l.t = last_state + 149 * MS;
        assert!(l.take(|p, t, out| p.rung(t, STILL, true, false, out).unwrap()).len() == 1);
        l.t = last_state + 150 * MS;
        let mut out = Vec::new();
        let e = l.p.rung(l.t, STILL, true, false, &mut out).unwrap_err();
        assert!(matches!(e, RtdeError::Stalled { after } if after == Duration::from_millis(150)), "{e}");
        assert!(!l.p.rest_observed(false), "the rest ends");
        let e = l.p.rung(last_state + 50 * MS, STILL, false, false, &mut out).unwrap_err();
        assert!(matches!(e, RtdeError::Stalled { after } if after == Duration::from_millis(50)), "{e}");
        assert!(out.is_empty());
        let ok = l.p.rung(last_state + 49 * MS, STILL, false, false, &mut out);
        assert!(
            ok.is_ok()
                && matches!(out[0], Action::Send { command: VelocityCommand { mode: CommandMode::Run, .. }, .. })
        );
    }

    /// A Stop command marks the program told to stop: its end (or a loss) finishes the link, and
    /// no upload follows.
    #[test]
    fn the_program_told_to_stop_ends_the_link() {
        let mut l = playing_link();
        let echo = l.echo;
        let stop = Newest::Command { value: OutputCommand { qd: [0.0; 6], stop: true }, age_ns: 80 * MS };
        l.t += 2 * MS;
        let ours = l.ours();
        let out = l.state_with(ours, false, stop);
        assert!(matches!(
            out[..],
            [Action::Send { command: VelocityCommand { mode: CommandMode::Stop, .. }, stale: false }]
        ));
        assert!(l.p.program_stopped());
        l.t += 2 * MS;
        assert_eq!(l.state(ended(program_status::STOPPED, echo)), [Action::Finish]);
        assert_eq!(l.p.state(), RobotLinkState::Done);
        let mut l = playing_link();
        l.take(|p, _, out| p.send(stop, false, out));
        assert_eq!(l.take(|p, _, out| p.stream_lost(out)), [Action::Log(LinkEvent::StreamLost), Action::Finish]);
    }
}
