//! The RTDE task's IO: connects (the whole handshake, with backoff), writes one neutral command
//! (mode Hold, zero velocity), and then, for every robot state package, publishes the state to
//! the control thread and sends the newest command back; it uploads the robot program when the
//! policy says it is due. Loss of the stream (closed socket, or no package for `stale_after_ms`)
//! is reported and the whole handshake is redone; lines that repeat across sessions (a peer that
//! stalls each one) are folded with a count ([`LinkLog`]).
//!
//! What to do when is the sans-IO [`LinkPolicy`] (src/rtde/link_policy.rs: the neutral command,
//! the upload and its retries, whose program plays, restarts, rest, the reconnect waits, stale
//! commands): this task reads the sockets, the timers, the control loop's command slot and the
//! operator's re-arm ([`LinkFlags::rearm`]), feeds them to the policy with their time, and
//! performs the [`Action`]s it returns. [`LinkFlags::playing`] mirrors the policy's "skind's
//! program plays" (it echoed a counter of this session), set before each state is published: the
//! control loop takes the program for playing only then; [`LinkFlags::foreign_program`] says
//! another program plays.
//!
//! While the control loop rests ([`LinkFlags::resting`]), the task sends mode Hold (the robot
//! program holds the arm still, and only its slow hold watchdog, `hold_watchdog_ms`, applies)
//! and wakes only every [`RtdeParams::hold_exchange_period`] (half the rest period, at most a
//! third of the hold watchdog: 100 ms by default): the socket's low-water mark holds the
//! packages back until a period's worth has queued; the task reads them, publishes the newest and
//! sends one Hold command. The control loop rings [`TaskBell`] when the rest ends; the task then
//! sends the new command (mode Run again) at once and goes back to one exchange per package.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use super::link_log::LinkLog;
use crate::rtde::RtdeParams;
use crate::rtde::program::{SCRIPT_FEEDBACK_WINDOW, listen_after_upload, send_script};
use crate::rtde::{
    Action, Backoff, CommandWriter, LinkEvent, LinkPolicy, LinkPolicyConfig, Newest, ProgramParams, RobotState,
    RtdeError, SessionConfig, StateReader, UploadEnd, connect_with_backoff, render_program,
};
use crate::runtime::doorbell::{TaskBell, TaskBellWaiter};
use crate::runtime::rt::monotonic_ns;
use crate::runtime::slot::{ReadError, SlotReader, SlotWriter, Stamped};

pub use crate::rtde::link_policy::{OutputCommand, PROGRAM_RESTART_INTERVAL};

/// A program upload in flight (it ends once the script is written).
type UploadTask = tokio::task::JoinHandle<Result<(), RtdeError>>;

/// Flags the RTDE task shares (read by the control thread and the status report).
#[derive(Debug, Default)]
pub struct LinkFlags {
    pub connected: AtomicBool,
    /// skind's robot program is PLAYING: the runtime state says a program plays and it echoed a
    /// counter of this connection ([`crate::rtde::ProgramOwnership`]).
    pub playing: AtomicBool,
    /// A program that is not skind's plays (it has not echoed skind's counter for two hold
    /// watchdog periods): skind leaves it alone until an operator's `skinctl recover`.
    pub foreign_program: AtomicBool,
    /// The program ended after a Stop command.
    pub program_stopped: AtomicBool,
    /// Output frequency of the current session, in mHz.
    pub frequency_mhz: AtomicU64,
    pub safety_mode: AtomicU64,
    /// RTDE streams lost after they were set up: closed by the controller, stalled, or bytes
    /// that do not decode.
    pub stream_losses: AtomicU64,
    /// Connection attempts that failed (refused, timed out, set-up refused by the controller).
    pub connect_failures: AtomicU64,
    /// The newest RTDE error and when it came; written on errors only (never on the exchange's
    /// path), read by the status report.
    pub last_error: Mutex<Option<(Instant, String)>>,
    pub states: AtomicU64,
    pub commands: AtomicU64,
    /// The control loop rests (event mode, arm at rest): the link exchanges at the rest period.
    pub resting: AtomicBool,
    /// Exchanges made while resting (one batch read and one command each).
    pub rest_exchanges: AtomicU64,
    /// Commands sent at once on the control loop's ring (a phase slip or the end of a rest)
    /// instead of at the next robot state.
    pub prompt_sends: AtomicU64,
    /// Nonzero commands older than `stale_after_ms` that were sent as zero (the control loop
    /// stopped publishing: the robot decelerates at speedj's acceleration).
    pub stale_commands: AtomicU64,
    /// Robot programs uploaded again on a live connection because their run watchdog had ended
    /// them (program status 4: skind's commands stalled); every try counts, retries included.
    pub program_restarts: AtomicU64,
    /// Program uploads that failed (the script interface refused, timed out or broke off, or the
    /// controller answered with a runtime exception);
    /// each is tried again [`PROGRAM_RESTART_INTERVAL`] later.
    pub upload_failures: AtomicU64,
    /// An operator's re-arm (`skinctl recover`): the link takes it (and clears it) at the next
    /// robot state, forgets that the program was ended by an operator and makes an upload due.
    pub rearm: AtomicBool,
    /// Robot-state reads of the control loop that overlapped this link's write on every attempt
    /// (the wait-free read gave up); the loop kept the state it read before.
    pub contended_reads: AtomicU64,
    /// Command reads of this link that overlapped the control loop's write on every attempt; the
    /// link went on with the command it read before (its age still counts: stale is zero).
    pub contended_command_reads: AtomicU64,
}

impl LinkFlags {
    /// Keeps `error` as the newest RTDE error (`skinctl status`).
    fn note_error(&self, error: &RtdeError) {
        let mut last = self.last_error.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        *last = Some((Instant::now(), error.to_string()));
    }

    /// The newest RTDE error, with how long ago it came.
    pub fn last_error(&self) -> Option<(Duration, String)> {
        let last = self.last_error.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        last.as_ref().map(|(at, message)| (at.elapsed(), message.clone()))
    }
}

pub struct RobotLink {
    pub rtde: RtdeParams,
    pub state: SlotWriter<RobotState>,
    pub command: SlotReader<OutputCommand>,
    pub flags: Arc<LinkFlags>,
    /// Rung by the control loop when a rest ends.
    pub bell: Arc<TaskBell>,
    /// Exchange period while resting ([`RtdeParams::hold_exchange_period`]).
    pub rest_period: Duration,
}

impl RobotLink {
    /// The control loop's newest command, with its stamp. A read that overlapped the control
    /// loop's write on every attempt ([`ReadError::Contended`]) gives the command this link read
    /// before (counted), as the control loop does with the robot state; `Contended` only when
    /// there is none.
    fn read_command(&mut self) -> Result<Stamped<OutputCommand>, ReadError> {
        match self.command.read() {
            Err(ReadError::Contended) => {
                self.flags.contended_command_reads.fetch_add(1, Ordering::Relaxed);
                self.command.last_read().ok_or(ReadError::Contended)
            }
            r => r,
        }
    }

    /// The control loop's newest command as the policy takes it ([`Newest`]), aged now.
    fn newest(&mut self) -> Newest {
        match self.read_command() {
            Ok(s) => Newest::Command { value: s.value, age_ns: s.age_ns(monotonic_ns()) },
            Err(ReadError::Empty) => Newest::Nothing,
            Err(ReadError::Contended) => Newest::Unreadable,
        }
    }

    fn resting(&self) -> bool {
        self.flags.resting.load(Ordering::Relaxed)
    }

    /// Runs until `stop` resolves to true and the program has been told to stop.
    pub async fn run(self, shutdown: tokio::sync::watch::Receiver<bool>) {
        let session_cfg = match SessionConfig::from_section(&self.rtde) {
            Ok(c) => c,
            Err(e) => {
                tracing::error!("RTDE configuration: {e}");
                return;
            }
        };
        let program = match ProgramParams::from_section(&self.rtde).and_then(|p| render_program(&p)) {
            Ok(p) => p,
            Err(e) => {
                tracing::error!("robot program: {e}");
                return;
            }
        };
        let bell = match self.bell.waiter() {
            Ok(b) => b,
            Err(e) => {
                tracing::error!("RTDE link: cannot watch the rest bell: {e}");
                return;
            }
        };
        let policy = LinkPolicy::new(LinkPolicyConfig::new(&self.rtde, self.rest_period));
        let mut running = Running {
            link: self,
            policy,
            // Repeated lines folded, across sessions (a stalled peer ends one every 52 ms).
            log: LinkLog::default(),
            program,
            session_cfg,
            backoff: Backoff::default(),
            bell,
            shutdown,
            actions: Vec::with_capacity(8),
            rejection: None,
        };
        running.run().await;
    }
}

/// What the link does after a batch of actions.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Next {
    Go,
    Reconnect(Duration),
    /// The link ends (done, or the daemon is gone).
    Finish,
}

/// What woke a session's loop.
enum Wake {
    State(RobotState),
    /// Handled (a prompt send, a shutdown request): look again.
    Again,
    /// The daemon is gone: the link ends.
    Gone,
}

/// One RTDE session's IO.
struct SessionIo {
    reader: StateReader,
    writer: CommandWriter,
    /// This session's upload in flight.
    upload: Option<UploadTask>,
    /// The socket's low-water mark [bytes].
    low_water: usize,
    /// Packages per rest period at this session's frequency (at least one).
    per_rest: usize,
}

/// The link running: its IO, its policy, its log.
struct Running {
    link: RobotLink,
    policy: LinkPolicy,
    log: LinkLog,
    program: String,
    session_cfg: SessionConfig,
    /// The connect backoff (reset by a handshake that goes through).
    backoff: Backoff,
    bell: TaskBellWaiter,
    shutdown: tokio::sync::watch::Receiver<bool>,
    /// The policy's actions, performed in order (reused).
    actions: Vec<Action>,
    /// The controller's answer to the newest upload (a rejection comes on it), across sessions.
    rejection: Option<tokio::sync::oneshot::Receiver<RtdeError>>,
}

impl Running {
    /// Connects, streams, and connects again, until the link is done or the daemon is gone.
    async fn run(&mut self) {
        loop {
            if *self.shutdown.borrow() {
                return;
            }
            let next = match self.connect().await {
                Ok(Some(mut s)) => match self.session(&mut s).await {
                    Ok(next) => next,
                    Err(e) => self.stream_lost(&e),
                },
                Ok(None) => return,
                Err(next) => next,
            };
            match next {
                Next::Go | Next::Reconnect(Duration::ZERO) => {}
                Next::Reconnect(after) => {
                    tokio::select! {
                        _ = tokio::time::sleep(after) => {}
                        _ = self.shutdown.changed() => return,
                    }
                }
                Next::Finish => return,
            }
        }
    }

    /// The whole handshake with backoff, then the neutral command: the session (`None`: shut
    /// down while connecting), or what to do instead.
    async fn connect(&mut self) -> Result<Option<SessionIo>, Next> {
        let (flags, log, policy, actions) =
            (self.link.flags.clone(), &mut self.log, &mut self.policy, &mut self.actions);
        let connect = connect_with_backoff(&self.session_cfg, &mut self.backoff, None, move |e, d| {
            flags.connect_failures.fetch_add(1, Ordering::Relaxed);
            flags.note_error(e);
            policy.connect_failed(Some(d), actions);
            for a in actions.drain(..) {
                if let Action::Log(event) = a {
                    note(log, event, Some(e), monotonic_ns());
                }
            }
        });
        let session = tokio::select! {
            s = connect => s,
            _ = self.shutdown.changed() => return Ok(None),
        };
        let session = match session {
            Ok(s) => s,
            Err(e) => {
                self.link.flags.connect_failures.fetch_add(1, Ordering::Relaxed);
                self.link.flags.note_error(&e);
                self.policy.connect_failed(None, &mut self.actions);
                return Err(self.perform_offline(Some(&e)));
            }
        };
        let (reader, writer, info) = session.into_split();
        self.link.flags.frequency_mhz.store((info.frequency * 1000.0) as u64, Ordering::Relaxed);
        let per_rest = ((self.link.rest_period.as_secs_f64() * info.frequency).floor() as usize).max(1);
        let mut s = SessionIo { reader, writer, upload: None, low_water: 1, per_rest };
        self.policy.session_started(&info, monotonic_ns(), &mut self.actions);
        // The neutral command overwrites the last session's in the input registers.
        if let Err(e) = self.perform(&mut s).await {
            return Err(self.stream_lost(&e));
        }
        self.policy.neutral_sent();
        Ok(Some(s))
    }

    /// Counts and reports the loss of a session's stream: what the link does next.
    fn stream_lost(&mut self, e: &RtdeError) -> Next {
        self.link.flags.stream_losses.fetch_add(1, Ordering::Relaxed);
        self.link.flags.note_error(e);
        self.policy.stream_lost(&mut self.actions);
        self.perform_offline(Some(e))
    }

    /// One session's exchange, until its stream is lost (the error) or the link ends.
    async fn session(&mut self, s: &mut SessionIo) -> Result<Next, RtdeError> {
        loop {
            let resting = self.rest(s).await?;
            let wake = if resting { self.rest_exchange(s).await? } else { self.package(s).await? };
            let state = match wake {
                Wake::State(state) => state,
                Wake::Again => continue,
                Wake::Gone => return Ok(Next::Finish),
            };
            if self.exchange(s, state).await? == Next::Finish {
                return Ok(Next::Finish);
            }
        }
    }

    /// Whether the control loop rests; at the start of a rest, holds the program at once.
    async fn rest(&mut self, s: &mut SessionIo) -> Result<bool, RtdeError> {
        let mut resting = self.link.resting();
        if self.policy.rest_observed(resting) {
            // A ring left over from an earlier rest's end must not cut this one short.
            self.bell.take();
            // The rest may have begun after the last per-package send, which then went out in
            // mode Run: hold the program now, or its run watchdog ends it before the first batch
            // (the exchange period is longer than stale_after_ms).
            let newest = self.link.newest();
            self.policy.send(newest, self.link.resting(), &mut self.actions);
            self.perform(s).await?;
            // The ring just taken may have been this very rest's end (the control loop can
            // preempt this thread between its first look at the flag and the take): look again,
            // or the link would wait a whole exchange period with the program in mode Run.
            resting = self.link.resting();
            self.policy.rest_observed(resting);
        }
        // Resting: the kernel wakes this task once a rest period's worth of packages has queued
        // (SO_RCVLOWAT), not 500 times a second. (Recomputed until the first package tells the
        // package size.)
        let wanted = if resting { (s.reader.package_len() * s.per_rest).max(1) } else { 1 };
        if wanted != s.low_water {
            s.low_water = wanted;
            if let Err(e) = s.reader.set_low_water(s.low_water) {
                tracing::warn!("RTDE: cannot set the socket's low-water mark: {e}");
            }
        }
        Ok(resting)
    }

    /// Resting: whichever comes first, the batch or the end of the rest. No timer: if the
    /// packages stop, the control loop's stale-state check ends the rest and the per-package read
    /// reports the stall.
    async fn rest_exchange(&mut self, s: &mut SessionIo) -> Result<Wake, RtdeError> {
        let rung = tokio::select! {
            r = s.reader.readable() => { r?; false }
            _ = self.bell.wait() => true,
            changed = self.shutdown.changed(), if !*self.shutdown.borrow() => {
                return Ok(if changed.is_ok() { Wake::Again } else { Wake::Gone });
            }
        };
        if rung {
            self.link.flags.prompt_sends.fetch_add(1, Ordering::Relaxed);
        }
        match s.reader.newest_available()? {
            Some(state) => {
                self.link.flags.rest_exchanges.fetch_add(1, Ordering::Relaxed);
                Ok(Wake::State(state))
            }
            // Woken by the rest's end before a new package: send the reaction now (batches come
            // a rest period apart: only a package missing for longer than that on top of
            // stale_after is a stall).
            None => {
                let newest = self.link.newest();
                self.policy.rung(monotonic_ns(), newest, true, self.link.resting(), &mut self.actions)?;
                self.perform(s).await?;
                Ok(Wake::Again)
            }
        }
    }

    /// Not resting: the next package, or the control loop's ring.
    async fn package(&mut self, s: &mut SessionIo) -> Result<Wake, RtdeError> {
        tokio::select! {
            state = s.reader.next_state() => Ok(Wake::State(state?)),
            // The tick ran after this cycle's state (or ended a rest): send its command now
            // rather than at the next state.
            _ = self.bell.wait() => {
                let newest = self.link.newest();
                self.policy.rung(monotonic_ns(), newest, false, self.link.resting(), &mut self.actions)?;
                self.perform(s).await?;
                self.link.flags.prompt_sends.fetch_add(1, Ordering::Relaxed);
                Ok(Wake::Again)
            }
            // Shutdown keeps the stream running until the program has been stopped; a dropped
            // sender (the daemon is gone) ends the task.
            changed = self.shutdown.changed(), if !*self.shutdown.borrow() => {
                Ok(if changed.is_ok() { Wake::Again } else { Wake::Gone })
            }
        }
    }

    /// One robot state: the upload's outcome, ownership, publishing the state, the upload if it
    /// is due, and the newest command back.
    async fn exchange(&mut self, s: &mut SessionIo, state: RobotState) -> Result<Next, RtdeError> {
        self.upload_outcomes(s).await;
        let now = monotonic_ns();
        self.log.state(now);
        let rearm = self.link.flags.rearm.swap(false, Ordering::Relaxed);
        self.policy.robot_state(&state, now, rearm, &mut self.actions);
        // Before the state is published: the control loop takes the program for playing only
        // with this flag set.
        self.sync_flags();
        self.link.state.write(state, now);
        // Pairs with the control tick's fence between publishing its command and checking for a
        // state that arrived meanwhile: either this send carries the new command or the tick sees
        // this state and rings for a prompt send.
        std::sync::atomic::fence(Ordering::SeqCst);
        self.link.flags.states.fetch_add(1, Ordering::Relaxed);
        self.link.flags.safety_mode.store(state.safety_mode as u64, Ordering::Relaxed);
        if self.perform(s).await? == Next::Finish {
            return Ok(Next::Finish);
        }
        let newest = self.link.newest();
        self.policy.state_published(now, newest, self.link.resting(), &mut self.actions);
        self.perform(s).await
    }

    /// Feeds the policy what became of the uploads: the task's end, and the controller's
    /// answer (a rejection).
    async fn upload_outcomes(&mut self, s: &mut SessionIo) {
        if let Some(u) = s.upload.as_mut().filter(|u| u.is_finished()) {
            let result = u.await;
            s.upload = None;
            match result {
                Ok(Ok(())) => self.policy.upload_ended(UploadEnd::Written, &mut self.actions),
                Ok(Err(e)) => {
                    self.upload_failed(&e);
                    self.policy.upload_ended(UploadEnd::Failed, &mut self.actions);
                    self.perform_offline(Some(&e));
                }
                Err(e) => {
                    self.link.flags.upload_failures.fetch_add(1, Ordering::Relaxed);
                    tracing::error!("robot program upload task: {e}");
                    self.policy.upload_ended(UploadEnd::Lost, &mut self.actions);
                }
            }
            self.perform_offline(None);
        }
        if let Some(answer) = self.rejection.as_mut() {
            match answer.try_recv() {
                Ok(e) => {
                    self.rejection = None;
                    self.upload_failed(&e);
                    self.policy.upload_rejected(&mut self.actions);
                    self.perform_offline(Some(&e));
                }
                Err(tokio::sync::oneshot::error::TryRecvError::Empty) => {}
                Err(tokio::sync::oneshot::error::TryRecvError::Closed) => self.rejection = None,
            }
        }
    }

    /// Counts an upload that did not go through and keeps its error (its line is the policy's).
    fn upload_failed(&self, e: &RtdeError) {
        self.link.flags.upload_failures.fetch_add(1, Ordering::Relaxed);
        self.link.flags.note_error(e);
    }

    /// Mirrors the policy's view into the shared flags.
    fn sync_flags(&self) {
        let f = &self.link.flags;
        f.connected.store(self.policy.connected(), Ordering::Relaxed);
        f.playing.store(self.policy.playing(), Ordering::Relaxed);
        f.foreign_program.store(self.policy.foreign_program(), Ordering::Relaxed);
        if self.policy.program_stopped() {
            f.program_stopped.store(true, Ordering::Relaxed);
        }
    }

    /// Performs the policy's actions on a session, in order.
    async fn perform(&mut self, s: &mut SessionIo) -> Result<Next, RtdeError> {
        self.sync_flags();
        let mut next = Next::Go;
        let mut actions = std::mem::take(&mut self.actions);
        let mut result = Ok(());
        for a in actions.drain(..) {
            match a {
                Action::Send { command, stale } => {
                    if stale {
                        self.link.flags.stale_commands.fetch_add(1, Ordering::Relaxed);
                    }
                    result = s.writer.send(&command).await;
                    if result.is_err() {
                        break;
                    }
                    self.link.flags.commands.fetch_add(1, Ordering::Relaxed);
                }
                Action::Upload { restart } => {
                    if restart {
                        self.link.flags.program_restarts.fetch_add(1, Ordering::Relaxed);
                    }
                    let (task, answer) = self.spawn_upload();
                    s.upload = Some(task);
                    self.rejection = Some(answer);
                }
                Action::Log(event) => note(&mut self.log, event, None, monotonic_ns()),
                Action::Reconnect { after } => next = Next::Reconnect(after),
                Action::Finish => next = Next::Finish,
            }
        }
        self.actions = actions;
        result.map(|()| next)
    }

    /// Performs actions that need no session (logs, the reconnect wait, the end); `error`: the
    /// error the logged lines report.
    fn perform_offline(&mut self, error: Option<&RtdeError>) -> Next {
        self.sync_flags();
        let mut next = Next::Go;
        for a in self.actions.drain(..) {
            match a {
                Action::Log(event) => note(&mut self.log, event, error, monotonic_ns()),
                Action::Reconnect { after } => next = Next::Reconnect(after),
                Action::Finish => next = Next::Finish,
                Action::Send { .. } | Action::Upload { .. } => {
                    unreachable!("the policy sends and uploads only on a session")
                }
            }
        }
        next
    }

    /// Uploads the robot program to `script_port` (the primary interface by default), in a task
    /// of its own. The task ends once the script is written; what the controller answers (a
    /// runtime exception: the script does not compile) is listened for apart, for
    /// [`SCRIPT_FEEDBACK_WINDOW`], and comes back on the receiver: the link then takes the upload
    /// for not gone through.
    fn spawn_upload(&self) -> (UploadTask, tokio::sync::oneshot::Receiver<RtdeError>) {
        let rtde = &self.link.rtde;
        let (host, port, program) = (rtde.host.clone(), rtde.script_port, self.program.clone());
        let timeout = Duration::from_millis(rtde.connect_timeout_ms);
        let (tx, rx) = tokio::sync::oneshot::channel();
        let task = tokio::spawn(async move {
            let s = send_script(&host, port, &program, timeout).await?;
            tokio::spawn(async move {
                if let Err(e) = listen_after_upload(s, SCRIPT_FEEDBACK_WINDOW).await {
                    let _ = tx.send(e);
                }
            });
            Ok(())
        });
        (task, rx)
    }
}

/// Logs one of the policy's lines; `error`: what the connect, loss and upload lines report.
fn note(log: &mut LinkLog, event: LinkEvent, error: Option<&RtdeError>, now_ns: u64) {
    match (event, error) {
        (LinkEvent::ConnectFailed { retry_in }, Some(e)) => log.connect_failed(e, retry_in, now_ns),
        (LinkEvent::StreamLost, Some(e)) => log.stream_lost(e, now_ns),
        (LinkEvent::UploadFailed, Some(e)) => log.upload_failed(e, PROGRAM_RESTART_INTERVAL, now_ns),
        (LinkEvent::ConnectFailed { .. } | LinkEvent::StreamLost | LinkEvent::UploadFailed, None) => {}
        (LinkEvent::SessionStarted(info), _) => log.session_started(&info, now_ns),
        (LinkEvent::UploadingAgain, _) => log.uploading_again(now_ns),
        (LinkEvent::Uploading, _) => tracing::info!("uploading the robot program"),
        (LinkEvent::Uploaded, _) => tracing::info!("robot program uploaded"),
        (LinkEvent::Rearmed, _) => {
            tracing::info!("robot program re-armed by an operator: uploading it when the arm can run it")
        }
        (LinkEvent::ForeignProgram { program_counter, window_ms, replacing: true }, _) => tracing::warn!(
            program_counter,
            "a program that is not skind's plays (no command echoed for {window_ms} ms): replacing it"
        ),
        (LinkEvent::ForeignProgram { program_counter, window_ms, replacing: false }, _) => tracing::warn!(
            program_counter,
            "a program that is not skind's plays (no command echoed for {window_ms} ms): left as it is, `skinctl recover` replaces it"
        ),
        (LinkEvent::Playing, _) => tracing::info!("robot program PLAYING"),
        (LinkEvent::EndedByRunWatchdog, _) => {
            tracing::warn!("robot program ended by its run watchdog (no new command in time): uploading it again")
        }
        (LinkEvent::LeftAsItIs { runtime_state, program_status }, _) => {
            tracing::warn!(runtime_state, program_status, "robot program no longer playing: left as it is")
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runtime::slot::slot;

    /// A link on fresh slots, and the control loop's end of its command slot.
    fn link() -> (RobotLink, crate::runtime::slot::SlotWriter<OutputCommand>) {
        let (state, _) = slot::<RobotState>();
        let (command_w, command) = slot::<OutputCommand>();
        let link = RobotLink {
            rtde: RtdeParams::default(),
            state,
            command,
            flags: Arc::new(LinkFlags::default()),
            bell: Arc::new(TaskBell::new().unwrap()),
            rest_period: Duration::from_millis(100),
        };
        (link, command_w)
    }

    /// What goes out for the link's newest command, counted as the link counts it.
    fn outgoing(link: &mut RobotLink, stale_after: Duration) -> OutputCommand {
        let (command, stale) = link.newest().outgoing(stale_after);
        if stale {
            link.flags.stale_commands.fetch_add(1, Ordering::Relaxed);
        }
        command
    }

    /// The control loop is preempted in the middle of its command write (every read attempt of
    /// the link overlaps it): the link goes on with the command it read before, as the control
    /// loop does with the robot state: no one-cycle dip to zero velocity in mode Run, and no
    /// "the command is still" that would let a program upload through while a ramp moves the arm.
    #[test]
    fn a_contended_command_read_keeps_the_last_command_and_its_age_still_counts() {
        let stale_after = Duration::from_millis(50);
        let (mut link, mut command) = link();
        let moving = OutputCommand { qd: [0.2, -0.1, 0.0, 0.0, 0.0, 0.3], stop: false };
        command.write(moving, monotonic_ns());
        assert_eq!(outgoing(&mut link, stale_after), moving);
        assert!(!link.newest().is_still(stale_after));
        command.freeze_mid_write(true);
        assert_eq!(outgoing(&mut link, stale_after), moving, "the last command, not zero");
        assert!(!link.newest().is_still(stale_after), "a moving command is not still");
        assert_eq!(link.flags.contended_command_reads.load(Ordering::Relaxed), 2);
        assert_eq!(link.flags.stale_commands.load(Ordering::Relaxed), 0);
        // The stale rule still holds for the kept command: once older than stale_after it goes
        // out as zero (counted as stale), and counts as still.
        std::thread::sleep(stale_after + Duration::from_millis(10));
        assert_eq!(outgoing(&mut link, stale_after), OutputCommand::default());
        assert_eq!(link.flags.stale_commands.load(Ordering::Relaxed), 1);
        assert!(link.newest().is_still(stale_after));
        // The write completes: the newest command again.
        command.freeze_mid_write(false);
        let slower = OutputCommand { qd: [0.1; 6], stop: false };
        command.write(slower, monotonic_ns());
        assert_eq!(outgoing(&mut link, stale_after), slower);
        assert_eq!(link.flags.contended_command_reads.load(Ordering::Relaxed), 4);
    }

    /// Contended before this link ever read a command: zero velocity goes out, and no upload
    /// (nothing is known about the command); nothing written yet: zero, and still.
    #[test]
    fn a_contended_first_command_read_sends_zero_and_holds_the_upload() {
        let stale_after = Duration::from_millis(50);
        let (mut link, mut command) = link();
        assert_eq!(outgoing(&mut link, stale_after), OutputCommand::default());
        assert!(link.newest().is_still(stale_after), "nothing published yet");
        command.write(OutputCommand { qd: [0.2; 6], stop: false }, monotonic_ns());
        command.freeze_mid_write(true);
        assert_eq!(outgoing(&mut link, stale_after), OutputCommand::default());
        assert!(!link.newest().is_still(stale_after));
        assert_eq!(link.flags.contended_command_reads.load(Ordering::Relaxed), 2);
    }
}
