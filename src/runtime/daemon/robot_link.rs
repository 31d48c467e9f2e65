//! The RTDE task: connects (the whole handshake, with backoff), writes one neutral command (mode
//! Hold, zero velocity), and then, for every robot state package, publishes the state to the
//! control thread and sends the newest command back; it uploads the robot program when the states
//! say it is due (below). Loss of the stream (closed socket, or no package for `stale_after_ms`)
//! is reported and the whole handshake is redone; lines that repeat across sessions (a peer that
//! stalls each one) are folded with a count ([`LinkLog`]).
//!
//! The controller's input registers keep their last values across RTDE sessions, so a new session
//! first overwrites the last session's command (a velocity, mode Run or Stop) with the neutral
//! one: a program still running from before the loss holds the arm still, and the program
//! uploaded next finds nothing to replay (it also waits for a counter written after its start:
//! docs/robot-program.md). The upload waits for the session's first states: the first session
//! replaces whatever runs; a later one uploads only if no program plays, none was ended by an
//! operator, and the command is zero; and only while the arm can run a program (robot mode
//! RUNNING, brakes released; safety mode normal or reduced). An upload stays due until the
//! program is seen PLAYING: a failed or rejected one is tried again every
//! [`PROGRAM_RESTART_INTERVAL`]. A stalled stream (no states) therefore never uploads, and a
//! program ended by an operator (seen ending on a live connection, not by its run watchdog) stays
//! ended across reconnects until it plays again (a paused one resumed by `play`) or an operator
//! re-arms the link ([`LinkFlags::rearm`], set by `skinctl recover`).
//!
//! A playing program counts as skind's only once it echoes a counter of this session
//! ([`ProgramOwnership`]): [`LinkFlags::playing`] says so, and the control loop takes the program
//! for playing only then. A program that plays without echoing for two hold watchdog periods is
//! another one (a pendant `.urp`): [`LinkFlags::foreign_program`] is set, skind leaves it alone
//! like an operator's stop, and `skinctl recover` replaces it.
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
use crate::rtde::state::{program_status, robot_mode, runtime_state};
use crate::rtde::{
    Backoff, CommandMode, CommandWriter, ProgramOwner, ProgramOwnership, ProgramParams, RobotState, RtdeError,
    SessionConfig, VelocityCommand, connect_with_backoff, render_program,
};
use crate::runtime::doorbell::TaskBell;
use crate::runtime::rt::monotonic_ns;
use crate::runtime::slot::{ReadError, SlotReader, SlotWriter, Stamped};

/// A program upload in flight (it ends once the script is written).
type UploadTask = tokio::task::JoinHandle<Result<(), RtdeError>>;

/// What the control thread publishes for the robot each tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct OutputCommand {
    pub qd: [f64; 6],
    /// End the robot program with stopj (controlled stop finished).
    pub stop: bool,
}

/// Flags the RTDE task shares (read by the control thread and the status report).
#[derive(Debug, Default)]
pub struct LinkFlags {
    pub connected: AtomicBool,
    /// skind's robot program is PLAYING: the runtime state says a program plays and it echoed a
    /// counter of this connection ([`ProgramOwnership`]).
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

/// At most one program upload per this long (across sessions too): the ended program's status
/// stays in its register, and the runtime state says "not playing", until the new one runs.
pub const PROGRAM_RESTART_INTERVAL: Duration = Duration::from_secs(2);

/// Whether the controller would run an uploaded script now: the arm powered on with its brakes
/// released (robot mode RUNNING) and the safety mode normal or reduced. Otherwise it rejects the
/// script (an upload then only waits for the next try).
fn arm_can_run(state: &RobotState) -> bool {
    state.robot_mode == robot_mode::RUNNING && state.safety_ok()
}

/// The command a new session writes before anything else: the input registers still hold the last
/// session's (a velocity in mode Run, or Stop). Hold, not 0 ("no command"): a program still
/// running from before the loss reads anything but Run or Hold as stop and would end; in Hold it
/// ignores qd and decelerates the arm to rest at `acceleration`.
fn neutral_command(acceleration: f64, counter: i32) -> VelocityCommand {
    VelocityCommand { qd: [0.0; 6], acceleration, counter, mode: CommandMode::Hold }
}

/// The RTDE command for the control loop's newest output: Stop ends the program; while the loop
/// rests the program holds (its command is zero then anyway); otherwise Run.
fn command_of(out: &OutputCommand, resting: bool, acceleration: f64, counter: i32) -> VelocityCommand {
    let mode = match (out.stop, resting) {
        (true, _) => CommandMode::Stop,
        (false, true) => CommandMode::Hold,
        (false, false) => CommandMode::Run,
    };
    VelocityCommand { qd: if mode == CommandMode::Run { out.qd } else { [0.0; 6] }, acceleration, counter, mode }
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
    /// Sends the control loop's newest command with the next watchdog counter (every send of
    /// the task goes through here).
    async fn send_newest(
        &mut self,
        writer: &mut CommandWriter,
        counter: &mut i32,
        stale_after: Duration,
    ) -> Result<(), RtdeError> {
        let out = self.newest_command(stale_after);
        *counter = counter.wrapping_add(1);
        if out.stop {
            self.flags.program_stopped.store(true, Ordering::Relaxed);
        }
        let resting = self.flags.resting.load(Ordering::Relaxed);
        writer.send(&command_of(&out, resting, self.rtde.acceleration, *counter)).await?;
        self.flags.commands.fetch_add(1, Ordering::Relaxed);
        Ok(())
    }

    /// Counts and reports an upload that did not go through (it is tried again at the rate limit).
    fn upload_failed(&self, e: &RtdeError, log: &mut LinkLog) {
        self.flags.upload_failures.fetch_add(1, Ordering::Relaxed);
        self.flags.note_error(e);
        log.upload_failed(e, PROGRAM_RESTART_INTERVAL, monotonic_ns());
    }

    /// Uploads the robot program to `script_port` (the primary interface by default), in a task
    /// of its own. The task ends once the script is written; what the controller answers (a
    /// runtime exception: the script does not compile) is listened for apart, for
    /// [`SCRIPT_FEEDBACK_WINDOW`], and comes back on the receiver: the link then takes the upload
    /// for not gone through.
    fn spawn_upload(&self, program: &str) -> (UploadTask, tokio::sync::oneshot::Receiver<RtdeError>) {
        let (host, port, program) = (self.rtde.host.clone(), self.rtde.script_port, program.to_string());
        let timeout = Duration::from_millis(self.rtde.connect_timeout_ms);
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

    /// Whether the next send carries a zero-velocity Run or Hold command (nothing published yet,
    /// zero, or stale: [`Self::newest_command`]); not a stop. A program is only uploaded then.
    /// Not when the command cannot be read (contended before any read): the upload waits.
    fn commands_still(&mut self, stale_after: Duration) -> bool {
        let s = match self.read_command() {
            Ok(s) => s,
            Err(ReadError::Empty) => return true,
            Err(ReadError::Contended) => return false,
        };
        let stale = s.age_ns(monotonic_ns()) > stale_after.as_nanos() as u64;
        !s.value.stop && (stale || s.value.qd.iter().all(|v| *v == 0.0))
    }

    /// The control loop's newest command ([`Self::read_command`]); zero velocity if it is older
    /// than `stale_after` (the control thread stalled or ended: the robot must not go on at the
    /// last velocity), or if none was ever read.
    fn newest_command(&mut self, stale_after: Duration) -> OutputCommand {
        let Ok(s) = self.read_command() else { return OutputCommand::default() };
        if s.age_ns(monotonic_ns()) > stale_after.as_nanos() as u64 && !s.value.stop {
            if s.value.qd.iter().any(|v| *v != 0.0) {
                self.flags.stale_commands.fetch_add(1, Ordering::Relaxed);
            }
            return OutputCommand { qd: [0.0; 6], stop: false };
        }
        s.value
    }

    /// Counts and reports the loss of a session's stream; true when the link is done (the program
    /// was told to stop), false when it reconnects.
    fn stream_lost(&self, err: RtdeError, log: &mut LinkLog) -> bool {
        self.flags.connected.store(false, Ordering::Relaxed);
        self.flags.playing.store(false, Ordering::Relaxed);
        self.flags.foreign_program.store(false, Ordering::Relaxed);
        self.flags.stream_losses.fetch_add(1, Ordering::Relaxed);
        self.flags.note_error(&err);
        log.stream_lost(&err, monotonic_ns());
        self.flags.program_stopped.load(Ordering::Relaxed)
    }

    /// Runs until `stop` resolves to true and the program has been told to stop.
    pub async fn run(mut self, mut shutdown: tokio::sync::watch::Receiver<bool>) {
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
        let mut backoff = Backoff::default();
        // A peer that takes the handshake but sends no robot state (a stalled controller) ends
        // each session after stale_after_ms; the next connect waits this backoff, which only a
        // robot state resets (a handshake alone resets `backoff`): 50 ms doubling up to 200 ms,
        // four connections a second instead of twenty, and a stream that comes back is followed
        // within 0.25 s. Never so long that the sessions' neutral commands stop feeding the hold
        // watchdog of a program that holds the arm (a write every hold_watchdog_ms): at most
        // half of it less one session's stale_after_ms.
        let stateless_max =
            Duration::from_millis((self.rtde.hold_watchdog_ms / 2).saturating_sub(self.rtde.stale_after_ms).min(200));
        let mut stateless = Backoff::new(stateless_max.min(Duration::from_millis(50)), stateless_max);
        let mut counter: i32 = 0;
        // Across sessions: the last upload try (rate limit), whether the next upload replaces
        // whatever plays (until the first upload goes through, and again after an operator's
        // re-arm; otherwise a playing program is left alone), and whether skind's program was
        // seen ending on a live connection in a way skind leaves alone (an operator's stop, the
        // hold watchdog, a protective or emergency stop) or another program plays: it stays so
        // until skind's program plays again or an operator re-arms the link.
        let mut last_upload: Option<tokio::time::Instant> = None;
        // The last upload went to a controller whose program was paused, and it went through:
        // one more upload may follow at once (see where the upload's result is taken).
        let (mut pausing_upload, mut stopped_a_paused_one) = (false, false);
        // The controller's answer to the newest upload (a rejection comes on it), and whether
        // whatever played was to be replaced before that upload.
        let mut rejection: Option<tokio::sync::oneshot::Receiver<RtdeError>> = None;
        let mut replace_any_before_upload = true;
        let mut replace_any = true;
        let mut left_ended = false;
        // A foreign program counts after two hold watchdog periods without an echo; skind's own,
        // in its final stopj, after the longest stopj as well: full speed, pi rad/s, at the stop
        // deceleration (`acceleration`), ten times over for a speed slider down to 10 %.
        let ownership_window_ns = 2 * self.rtde.hold_watchdog_ms.max(1) * 1_000_000;
        let stop_grace_ns = (10.0 * std::f64::consts::PI / self.rtde.acceleration.max(0.01) * 1e9) as u64;
        // Repeated lines folded, across sessions (a stalled peer ends one every 52 ms).
        let mut log = LinkLog::default();
        loop {
            if *shutdown.borrow() {
                return;
            }
            let (flags, retries) = (self.flags.clone(), &mut log);
            let connect = connect_with_backoff(&session_cfg, &mut backoff, None, move |e, d| {
                flags.connect_failures.fetch_add(1, Ordering::Relaxed);
                flags.note_error(e);
                retries.connect_failed(e, Some(d), monotonic_ns());
            });
            let session = tokio::select! {
                s = connect => s,
                _ = shutdown.changed() => return,
            };
            let session = match session {
                Ok(s) => s,
                Err(e) => {
                    self.flags.connect_failures.fetch_add(1, Ordering::Relaxed);
                    self.flags.note_error(&e);
                    log.connect_failed(&e, None, monotonic_ns());
                    tokio::time::sleep(Duration::from_secs(1)).await;
                    continue;
                }
            };
            let (mut reader, mut writer, info) = session.into_split();
            log.session_started(&info, monotonic_ns());
            self.flags.frequency_mhz.store((info.frequency * 1000.0) as u64, Ordering::Relaxed);
            self.flags.connected.store(true, Ordering::Relaxed);
            self.flags.playing.store(false, Ordering::Relaxed);
            self.flags.foreign_program.store(false, Ordering::Relaxed);
            // Whether this session still has to decide on an upload (at its first states), and
            // whether the program's run watchdog ended it on this connection. Both stay set until
            // the program is seen PLAYING after an upload went through.
            let mut upload_due = true;
            let mut restart_due = false;
            let mut upload: Option<UploadTask> = None;
            let mut last_state_at = tokio::time::Instant::now();
            let mut got_state = false;
            let mut was_resting = false;
            let mut low_water = 1usize;
            // Packages per rest period at this session's frequency (at least one).
            let per_rest = ((self.rest_period.as_secs_f64() * info.frequency).floor() as usize).max(1);
            // Before anything else: overwrite the last session's command in the input registers.
            counter = counter.wrapping_add(1);
            let mut ownership = ProgramOwnership::new(ownership_window_ns, stop_grace_ns, counter);
            if let Err(e) = writer.send(&neutral_command(self.rtde.acceleration, counter)).await {
                if self.stream_lost(e, &mut log) {
                    return;
                }
                continue;
            }
            self.flags.commands.fetch_add(1, Ordering::Relaxed);
            let err = loop {
                let mut resting = self.flags.resting.load(Ordering::Relaxed);
                if resting && !was_resting {
                    // A ring left over from an earlier rest's end must not cut this one short.
                    bell.take();
                    // The rest may have begun after the last per-package send, which then went
                    // out in mode Run: hold the program now, or its run watchdog ends it before
                    // the first batch (the exchange period is longer than stale_after_ms).
                    if let Err(e) = self.send_newest(&mut writer, &mut counter, session_cfg.stale_after).await {
                        break e;
                    }
                    // The ring just taken may have been this very rest's end (the control loop
                    // can preempt this thread between its first look at the flag and the take):
                    // look again, or the link would wait a whole exchange period with the
                    // program in mode Run.
                    resting = self.flags.resting.load(Ordering::Relaxed);
                }
                was_resting = resting;
                // Resting: the kernel wakes this task once a rest period's worth of packages has
                // queued (SO_RCVLOWAT), not 500 times a second. (Recomputed until the first
                // package tells the package size.)
                let wanted = if resting { (reader.package_len() * per_rest).max(1) } else { 1 };
                if wanted != low_water {
                    low_water = wanted;
                    if let Err(e) = reader.set_low_water(low_water) {
                        tracing::warn!("RTDE: cannot set the socket's low-water mark: {e}");
                    }
                }
                let state = if resting {
                    // Whichever comes first: the batch or the end of the rest. No timer: if the
                    // packages stop, the control loop's stale-state check ends the rest and the
                    // per-package read below reports the stall.
                    let rung = tokio::select! {
                        r = reader.readable() => if let Err(e) = r { break e } else { false },
                        _ = bell.wait() => true,
                        changed = shutdown.changed(), if !*shutdown.borrow() => match changed {
                            Ok(()) => continue,
                            Err(_) => return,
                        },
                    };
                    if rung {
                        self.flags.prompt_sends.fetch_add(1, Ordering::Relaxed);
                    }
                    match reader.newest_available() {
                        Ok(Some(s)) => {
                            self.flags.rest_exchanges.fetch_add(1, Ordering::Relaxed);
                            s
                        }
                        // Batches come a rest period apart: only a package missing for longer
                        // than that on top of stale_after is a stall.
                        Ok(None) if last_state_at.elapsed() >= session_cfg.stale_after + self.rest_period => {
                            break RtdeError::Stalled { after: session_cfg.stale_after + self.rest_period };
                        }
                        Ok(None) => {
                            // Woken by the rest's end before a new package: send the reaction now.
                            if let Err(e) = self.send_newest(&mut writer, &mut counter, session_cfg.stale_after).await {
                                break e;
                            }
                            continue;
                        }
                        Err(e) => break e,
                    }
                } else {
                    let state = tokio::select! {
                        s = reader.next_state() => s,
                        // The tick ran after this cycle's state (or ended a rest): send its
                        // command now rather than at the next state.
                        _ = bell.wait() => {
                            if last_state_at.elapsed() >= session_cfg.stale_after {
                                break RtdeError::Stalled { after: session_cfg.stale_after };
                            }
                            if let Err(e) = self.send_newest(&mut writer, &mut counter, session_cfg.stale_after).await {
                                break e;
                            }
                            self.flags.prompt_sends.fetch_add(1, Ordering::Relaxed);
                            continue;
                        }
                        // Shutdown keeps the stream running until the program has been stopped; a
                        // dropped sender (the daemon is gone) ends the task.
                        changed = shutdown.changed(), if !*shutdown.borrow() => match changed {
                            Ok(()) => continue,
                            Err(_) => return,
                        },
                    };
                    match state {
                        Ok(s) => s,
                        Err(e) => break e,
                    }
                };
                last_state_at = tokio::time::Instant::now();
                if !got_state {
                    got_state = true;
                    stateless.reset();
                }
                if let Some(u) = upload.as_mut().filter(|u| u.is_finished()) {
                    match u.await {
                        // The controller took the script: that was the one replacement of whatever
                        // played. If another program still plays (the controller ignored the
                        // script, or an operator started theirs again), it is left alone.
                        Ok(Ok(())) => {
                            tracing::info!("robot program uploaded");
                            replace_any = false;
                            // A controller with a paused program (a protective stop, or booted
                            // and not yet started) only stops it on a script and does not start
                            // the script (UR Client Library issue #123): the next upload goes at
                            // once once the states show it stopped, not at the rate limit.
                            stopped_a_paused_one = std::mem::take(&mut pausing_upload);
                        }
                        Ok(Err(e)) => {
                            self.upload_failed(&e, &mut log);
                        }
                        Err(e) => {
                            self.flags.upload_failures.fetch_add(1, Ordering::Relaxed);
                            tracing::error!("robot program upload task: {e}");
                        }
                    }
                    upload = None;
                }
                // The controller rejected the script it took (a runtime exception): the upload did
                // not go through after all. Whatever played is still to be replaced (if it was),
                // and no fast retry; the program not playing keeps the upload due.
                if let Some(answer) = rejection.as_mut() {
                    match answer.try_recv() {
                        Ok(e) => {
                            self.upload_failed(&e, &mut log);
                            replace_any = replace_any_before_upload;
                            stopped_a_paused_one = false;
                            rejection = None;
                        }
                        Err(tokio::sync::oneshot::error::TryRecvError::Empty) => {}
                        Err(tokio::sync::oneshot::error::TryRecvError::Closed) => rejection = None,
                    }
                }
                let now = monotonic_ns();
                log.state(now);
                // On the controller's clock: states a stalled link reads late are judged at the
                // time they were made.
                let made_ns = if state.timestamp.is_finite() && state.timestamp >= 0.0 {
                    (state.timestamp * 1e9) as u64
                } else {
                    now
                };
                let owner = ownership.observe(&state, made_ns, counter);
                let ours = owner == ProgramOwner::Skind;
                let foreign = owner == ProgramOwner::Foreign;
                // Before the state is published: the control loop takes the program for playing
                // only with this flag set.
                let was_ours = self.flags.playing.swap(ours, Ordering::Relaxed);
                self.state.write(state, now);
                // Pairs with the control tick's fence between publishing its command and checking
                // for a state that arrived meanwhile: either this send carries the new command or
                // the tick sees this state and rings for a prompt send.
                std::sync::atomic::fence(Ordering::SeqCst);
                self.flags.states.fetch_add(1, Ordering::Relaxed);
                self.flags.safety_mode.store(state.safety_mode as u64, Ordering::Relaxed);
                // An operator's re-arm (`skinctl recover`): the operator has decided that skind's
                // program may run again; the upload below follows the usual rules.
                if self.flags.rearm.swap(false, Ordering::Relaxed) {
                    if left_ended {
                        tracing::info!("robot program re-armed by an operator: uploading it when the arm can run it");
                    }
                    left_ended = false;
                    upload_due = true;
                    replace_any = true;
                }
                if foreign != self.flags.foreign_program.swap(foreign, Ordering::Relaxed) && foreign {
                    let window_ms = ownership.window_ns() / 1_000_000;
                    if replace_any {
                        tracing::warn!(
                            program_counter = state.program_counter,
                            "a program that is not skind's plays (no command echoed for {window_ms} ms): replacing it"
                        );
                    } else {
                        tracing::warn!(
                            program_counter = state.program_counter,
                            "a program that is not skind's plays (no command echoed for {window_ms} ms): left as it is, `skinctl recover` replaces it"
                        );
                        left_ended = true;
                    }
                }
                if ours {
                    left_ended = false;
                    replace_any = false;
                    if !was_ours {
                        tracing::info!("robot program PLAYING");
                    }
                }
                if was_ours && !ours {
                    if self.flags.program_stopped.load(Ordering::Relaxed) {
                        return;
                    }
                    // The program's run watchdog ended it (skind's commands stalled for
                    // stale_after_ms): the cause was skind's, so it is uploaded again below. A
                    // program ended any other way stays ended: skind does not override an
                    // operator, on this connection or after a reconnect.
                    if foreign {
                        // Replaced without a state that showed it ending: handled above.
                    } else if state.program_status == program_status::STOPPED_BY_WATCHDOG {
                        tracing::warn!(
                            "robot program ended by its run watchdog (no new command in time): uploading it again"
                        );
                        restart_due = true;
                    } else {
                        tracing::warn!(
                            runtime_state = state.runtime_state,
                            program_status = state.program_status,
                            "robot program no longer playing: left as it is"
                        );
                        left_ended = true;
                    }
                }
                // The upload: the first session's replaces whatever runs; a later session's only
                // if no program plays (one that still runs from before the loss goes on with this
                // session's commands), and a restart after the run watchdog. Never while an
                // operator's stop holds, only while the arm can run it (powered on, brakes
                // released, no safety stop: the controller rejects it otherwise), and only once
                // the command is zero (the fault ramp has ended), so that the new program does not
                // start the arm moving: it waits for a fresh command, and the supervisor decides
                // when motion resumes. It stays due until the program plays after an upload went
                // through: a refused or rejected upload is tried again at the rate limit.
                if (upload_due || restart_due)
                    && upload.is_none()
                    && !left_ended
                    && !self.flags.program_stopped.load(Ordering::Relaxed)
                {
                    if ours {
                        upload_due = false;
                        restart_due = false;
                    } else if state.is_playing() && !replace_any {
                        // Wait for the echo to tell whose program plays (foreign: left alone).
                    } else if arm_can_run(&state)
                        && (last_upload.is_none_or(|t| t.elapsed() >= PROGRAM_RESTART_INTERVAL)
                            || stopped_a_paused_one && state.runtime_state == runtime_state::STOPPED)
                        && self.commands_still(session_cfg.stale_after)
                    {
                        if restart_due {
                            self.flags.program_restarts.fetch_add(1, Ordering::Relaxed);
                        }
                        if last_upload.is_some() && !restart_due {
                            log.uploading_again(now);
                        } else if !restart_due {
                            tracing::info!("uploading the robot program");
                        }
                        let (task, answer) = self.spawn_upload(&program);
                        upload = Some(task);
                        rejection = Some(answer);
                        replace_any_before_upload = replace_any;
                        last_upload = Some(tokio::time::Instant::now());
                        pausing_upload = state.runtime_state == runtime_state::PAUSED;
                        stopped_a_paused_one = false;
                    }
                }
                if let Err(e) = self.send_newest(&mut writer, &mut counter, session_cfg.stale_after).await {
                    break e;
                }
            };
            if self.stream_lost(err, &mut log) {
                return;
            }
            if !got_state && !stateless_max.is_zero() {
                tokio::select! {
                    _ = tokio::time::sleep(stateless.next_delay()) => {}
                    _ = shutdown.changed() => return,
                }
            }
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
        assert_eq!(link.newest_command(stale_after), moving);
        assert!(!link.commands_still(stale_after));
        command.freeze_mid_write(true);
        assert_eq!(link.newest_command(stale_after), moving, "the last command, not zero");
        assert!(!link.commands_still(stale_after), "a moving command is not still");
        assert_eq!(link.flags.contended_command_reads.load(Ordering::Relaxed), 2);
        assert_eq!(link.flags.stale_commands.load(Ordering::Relaxed), 0);
        // The stale rule still holds for the kept command: once older than stale_after it goes
        // out as zero (counted as stale), and counts as still.
        std::thread::sleep(stale_after + Duration::from_millis(10));
        assert_eq!(link.newest_command(stale_after), OutputCommand::default());
        assert_eq!(link.flags.stale_commands.load(Ordering::Relaxed), 1);
        assert!(link.commands_still(stale_after));
        // The write completes: the newest command again.
        command.freeze_mid_write(false);
        let slower = OutputCommand { qd: [0.1; 6], stop: false };
        command.write(slower, monotonic_ns());
        assert_eq!(link.newest_command(stale_after), slower);
        assert_eq!(link.flags.contended_command_reads.load(Ordering::Relaxed), 4);
    }

    /// Contended before this link ever read a command: zero velocity goes out, and no upload
    /// (nothing is known about the command); nothing written yet: zero, and still.
    #[test]
    fn a_contended_first_command_read_sends_zero_and_holds_the_upload() {
        let stale_after = Duration::from_millis(50);
        let (mut link, mut command) = link();
        assert_eq!(link.newest_command(stale_after), OutputCommand::default());
        assert!(link.commands_still(stale_after), "nothing published yet");
        command.write(OutputCommand { qd: [0.2; 6], stop: false }, monotonic_ns());
        command.freeze_mid_write(true);
        assert_eq!(link.newest_command(stale_after), OutputCommand::default());
        assert!(!link.commands_still(stale_after));
        assert_eq!(link.flags.contended_command_reads.load(Ordering::Relaxed), 2);
    }
}
