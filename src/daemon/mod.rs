//! The daemon: the design card's shape made real (docs/runtime.md).
//!
//! ```text
//! boxes --UDP/Ethernet--> [ingress task per box] --SPSC queue--> [control thread, 500 Hz]
//!                                                                   |  ^ latest-value slots
//!                  [RTDE link thread] <--command slot---------+  |
//!                                    +-------robot-state slot----------+
//! ```
//!
//! [`run`] builds everything from the configuration, commands the boxes into the skin mode,
//! starts the control thread (pinned, SCHED_FIFO, absolute deadlines), the RTDE link on its own
//! thread (SCHED_FIFO below the control thread: [`link_thread`]) and the control socket, and
//! reports readiness. On shutdown it asks the control thread for a
//! controlled stop (ramp to zero, then `stopj` in the robot program) and waits for it.

mod build;
pub mod command_log;
pub mod commands;
pub mod control;
pub mod cpu;
pub mod handler;
pub mod ingress;
pub mod link_log;
pub mod link_thread;
pub mod phase;
pub mod recorder;
pub mod robot_link;
pub mod supervisor_log;

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use crate::config::Config;
use crate::control::behaviour::Preset;
use crate::control_socket::{BaselineReader, BaselineSlot, Params, ParamsReader, ParamsSlot, SharedNoise};
use crate::pipeline::accept::counters::{BoxCounters, BoxCountersSnapshot};
use crate::pipeline::supervisor::SupervisorState;
use crate::pipeline::{Pipeline, PipelineStatus};
use crate::rtde::RobotState;
use crate::runtime::doorbell::{Doorbell, TaskBell};
use crate::runtime::notify::Notifier;
use crate::runtime::params::RuntimeParams;
use crate::runtime::queue::RecordConsumer;
use crate::runtime::rt::{self, LoopSnapshot, LoopStats, monotonic_ns};
use crate::runtime::slot::{SlotReader, slot};
use crate::skin::CellIndex;
use crate::skin::SkinMode;

pub use commands::{BoxCommander, BoxSetup};
pub use control::{ControlLoop, ControlRequest, TraceSample};
pub use ingress::{FrameHandler, Ingress};
pub use recorder::{RecordOptions, RecorderStats};
pub use robot_link::{LinkFlags, OutputCommand, RobotLink};

/// How to run.
#[derive(Debug, Clone, Default)]
pub struct Options {
    /// Overrides the config's skin mode.
    pub mode: Option<SkinMode>,
    /// Run everything, command zero velocity.
    pub dry_run: bool,
    /// Refuse to start without real-time scheduling.
    pub require_rt: bool,
    /// Serve the control socket (path from the config or $RUNTIME_DIRECTORY).
    pub control_socket: bool,
    /// Keep a per-tick trace for plots (bounded; drops counted), drained by the caller.
    pub trace: bool,
    /// Write the per-tick trace to a CSV file ([`recorder`]); the caller then drains nothing.
    pub record: Option<RecordOptions>,
}

/// One box as the rest of the daemon sees it.
pub struct BoxHandle {
    pub id: u16,
    pub counters: Arc<BoxCounters>,
    pub commander: Arc<BoxCommander>,
}

/// What the tasks share (all lock-free or off the real-time path).
pub struct Shared {
    pub boxes: Vec<BoxHandle>,
    pub link: Arc<LinkFlags>,
    pub loop_stats: Arc<LoopStats>,
    pub params: Arc<ParamsSlot>,
    pub baselines: Arc<BaselineSlot>,
    pub noise: Arc<SharedNoise>,
    pub robot_state: std::sync::Mutex<SlotReader<RobotState>>,
    pub started_ns: u64,
    pub cells: usize,
    pub initial_mode: SkinMode,
    pub initial_preset: Preset,
    /// `[runtime] rest_period_ms`.
    pub rest_period_ms: u64,
    /// The recorder's counters, when recording.
    pub recorder: Option<Arc<RecorderStats>>,
}

impl Shared {
    /// Age of the newest robot state [ms]; `None` before the first one.
    pub fn robot_age_ms(&self, now_ns: u64) -> Option<f64> {
        let state = self.robot_state.lock().ok().and_then(|mut r| r.read().ok())?;
        Some((state.age_ns(now_ns) / 1000) as f64 / 1000.0)
    }
}

/// A running daemon.
pub struct Daemon {
    pub shared: Arc<Shared>,
    pub handler: Arc<handler::DaemonHandler>,
    pub requests: crossbeam_channel::Sender<ControlRequest>,
    /// Rung by the control loop when the supervisor state changes.
    pub status_bell: Arc<TaskBell>,
    /// Rung after every request so that a resting control loop takes it at once.
    pub doorbell: Arc<Doorbell>,
    control: Option<rt::ControlThread>,
    link: Option<link_thread::LinkThread>,
    finished: Arc<AtomicBool>,
    shutdown: tokio::sync::watch::Sender<bool>,
    tasks: Vec<tokio::task::JoinHandle<()>>,
    trace: Option<RecordConsumer<TraceSample>>,
    recorder: Option<recorder::Recorder>,
    pub rt_applied: rt::RtApplied,
    /// What the RTDE link thread's real-time set-up achieved (core, priority, fall-backs).
    pub link_applied: rt::RtApplied,
    /// Local addresses the UDP boxes are received on.
    pub listen: Vec<Option<std::net::SocketAddr>>,
    /// The control socket's file and its inode, removed at the stop if it is still this one.
    control_socket_file: Option<(std::path::PathBuf, u64)>,
}

/// What a finished run leaves behind.
#[derive(Debug, Clone)]
pub struct RunSummary {
    pub loop_stats: LoopSnapshot,
    pub boxes: Vec<BoxCountersSnapshot>,
    pub pipeline: Option<PipelineStatus>,
    pub trace: Vec<TraceSample>,
    /// The controlled stop finished (ramp to zero, stop command sent).
    pub stopped_cleanly: bool,
    /// The control thread ended on its own before the stop (it can only panic: `panic =
    /// "unwind"`), so the arm was no longer controlled.
    pub control_thread_ended: bool,
    /// What ended on its own and ended the run ([`run`]): the control thread, the RTDE link
    /// thread or a box's ingress task. `None` for a run ended by its shutdown.
    pub ended: Option<Ended>,
}

/// A part of the daemon that ended on its own while it ran (before any shutdown).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ended {
    /// The control thread: it can only panic (`panic = "unwind"`).
    ControlThread,
    /// The RTDE link thread: it panicked, or its link gave up (an unusable `[rtde]` section;
    /// the log says why). The arm was no longer commanded or watched.
    LinkThread,
    /// The ingress task of this interface box (it panicked): its skin was no longer read.
    Ingress(u16),
}

impl std::fmt::Display for Ended {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Ended::ControlThread => write!(f, "the control thread ended on its own (it panicked)"),
            Ended::LinkThread => write!(f, "the RTDE link thread ended on its own"),
            Ended::Ingress(id) => write!(f, "the skin ingress task for box {id} ended on its own"),
        }
    }
}

impl RunSummary {
    /// Why this run must end with a failure exit status (systemd's `Restart=on-failure` then
    /// starts the daemon again), or `None` for a clean stop.
    pub fn failure(&self) -> Option<String> {
        let ended = self.ended.or(self.control_thread_ended.then_some(Ended::ControlThread));
        exit_failure(ended, self.stopped_cleanly)
    }
}

/// [`RunSummary::failure`] as a pure function: what ended on its own, and whether the controlled
/// stop finished.
pub fn exit_failure(ended: Option<Ended>, stopped_cleanly: bool) -> Option<String> {
    match ended {
        Some(e) => Some(e.to_string()),
        None if !stopped_cleanly => {
            Some("the controlled stop did not finish in time (no ramp to zero confirmed)".to_string())
        }
        None => None,
    }
}

/// When `run`'s loop wakes next: `idle` after `now`, but never after the systemd watchdog ping
/// that falls due at `last_ping + ping_every`, so that a wake-up for a state change does not push
/// the ping back (the sleep is not restarted from every wake). A ping held back because the
/// control loop was unhealthy is retried every tenth of the interval.
pub fn next_wake(
    now: tokio::time::Instant,
    last_ping: tokio::time::Instant,
    ping_every: Option<Duration>,
    idle: Duration,
) -> tokio::time::Instant {
    let wake = now + idle;
    match ping_every {
        Some(w) if last_ping + w > now => wake.min(last_ping + w),
        Some(w) => wake.min(now + w / 10),
        None => wake,
    }
}

#[derive(Debug)]
pub enum DaemonError {
    /// The cell table cannot be indexed (ids out of range or repeated; the config check refuses
    /// both, so only a table built another way gets here).
    CellTable(String),
    Socket {
        box_id: u16,
        what: String,
    },
    Control(rt::RtError),
    Link(String),
    ControlSocket(String),
    Record(String),
}

impl std::fmt::Display for DaemonError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            DaemonError::CellTable(e) => write!(f, "cell table: {e}"),
            DaemonError::Socket { box_id, what } => write!(f, "interface box {box_id}: {what}"),
            DaemonError::Control(e) => write!(f, "control thread: {e}"),
            DaemonError::Link(e) => write!(f, "{e}"),
            DaemonError::ControlSocket(e) => write!(f, "control socket: {e}"),
            DaemonError::Record(e) => write!(f, "recording: {e}"),
        }
    }
}

impl std::error::Error for DaemonError {}

/// Where the control socket goes: `[runtime] control_socket`, else `$RUNTIME_DIRECTORY/skind.sock`
/// (systemd), else `/run/skind-<config stem>/skind.sock`, where skinctl looks too. The second
/// value is the runtime directory skind creates itself, in the last case only: systemd creates
/// `$RUNTIME_DIRECTORY`, and a configured path's directory must exist.
fn control_socket_place(
    runtime: &RuntimeParams,
    config_path: &Path,
    runtime_dir: Option<&str>,
) -> (std::path::PathBuf, Option<std::path::PathBuf>) {
    match crate::control_socket::socket_path(runtime, runtime_dir) {
        Ok(path) => (path, None),
        Err(_) => {
            let stem = config_path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
            let dir = std::path::PathBuf::from(format!("/run/skind-{stem}"));
            (dir.join("skind.sock"), Some(dir))
        }
    }
}

/// Binds the control socket at [`control_socket_place`]. The only directory it creates is its
/// own runtime directory under `/run` (one level, mode 0755); any other missing directory is an
/// error.
fn bind_control_socket(runtime: &RuntimeParams, config_path: &Path) -> Result<tokio::net::UnixListener, DaemonError> {
    use crate::control_socket::bind;
    use std::os::unix::fs::DirBuilderExt;
    let runtime_dir = std::env::var("RUNTIME_DIRECTORY").ok();
    let (path, own_dir) = control_socket_place(runtime, config_path, runtime_dir.as_deref());
    let hint = |e: &std::io::Error| {
        if e.kind() == std::io::ErrorKind::PermissionDenied {
            "; run skind as root (as its systemd unit does), or set [runtime] control_socket to a path you may \
             write (skinctl --config finds it there)"
        } else {
            ""
        }
    };
    if let Some(dir) = &own_dir {
        match std::fs::DirBuilder::new().mode(0o755).create(dir) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists && dir.is_dir() => {}
            Err(e) => {
                return Err(DaemonError::ControlSocket(format!("cannot create {}: {e}{}", dir.display(), hint(&e))));
            }
        }
    } else if let Some(dir) = path.parent().filter(|d| !d.is_dir()) {
        return Err(DaemonError::ControlSocket(format!(
            "{}: the directory {} does not exist (skind creates no directories but its runtime directory)",
            path.display(),
            dir.display()
        )));
    }
    let listener =
        bind(&path).map_err(|e| DaemonError::ControlSocket(format!("{}: {e}{}", path.display(), hint(&e))))?;
    tracing::info!(path = %path.display(), "control socket listening");
    Ok(listener)
}

/// The control socket's path and inode, to remove the file at the stop only if it is still ours.
fn socket_file_of(listener: &tokio::net::UnixListener) -> Option<(std::path::PathBuf, u64)> {
    use std::os::unix::fs::MetadataExt;
    let path = listener.local_addr().ok()?.as_pathname()?.to_path_buf();
    let ino = std::fs::symlink_metadata(&path).ok()?.ino();
    Some((path, ino))
}

impl Daemon {
    /// Binds the sockets, starts every task and the control thread. Must be called inside a
    /// tokio runtime.
    pub async fn start(config: &Config, opts: &Options) -> Result<Daemon, DaemonError> {
        let mode = opts.mode.unwrap_or(config.skin().mode);
        let started_ns = monotonic_ns();
        let cells = &config.skin().cells;
        let ids: Vec<u16> = cells.iter().map(|c| c.id).collect();
        let index = Arc::new(CellIndex::new(cells).map_err(|e| DaemonError::CellTable(format!("{e:?}")))?);
        let noise = Arc::new(SharedNoise::new(&ids));
        let params = Arc::new(ParamsSlot::new(Params { thresholds: config.thresholds(), gains: config.gains() }));
        let baseline_rows: Vec<[f64; 4]> = cells.iter().map(|c| c.baseline).collect();
        let baselines = Arc::new(BaselineSlot::new(&ids, &baseline_rows));
        // The recording's file first: a path that cannot be written stops the start here.
        let record_file =
            opts.record.as_ref().map(recorder::RecordFile::create).transpose().map_err(DaemonError::Record)?;

        // Then the control socket: a path that cannot be bound stops the start before any thread
        // runs or any connection to the robot is made.
        let control_listener =
            if opts.control_socket { Some(bind_control_socket(config.runtime(), config.path())?) } else { None };
        let control_socket_file = control_listener.as_ref().and_then(socket_file_of);

        // Rung by the ingress when records arrive, to end a rest of the control loop early.
        let doorbell = Arc::new(Doorbell::new());
        let boxes = build::open_boxes(config, mode, &index, &noise, &doorbell)?;

        let (state_writer, state_reader) = slot::<RobotState>();
        let (command_writer, command_reader) = slot::<OutputCommand>();
        let (status_writer, status_reader) = slot::<PipelineStatus>();
        let link = Arc::new(LinkFlags::default());
        let loop_stats = Arc::new(LoopStats::new());
        let (req_tx, req_rx) = crossbeam_channel::bounded(64);
        let trace = build::trace_outputs(record_file, opts.trace, &ids, started_ns, config.runtime())?;
        let shared = Arc::new(Shared {
            boxes: boxes.handles,
            link: link.clone(),
            loop_stats: loop_stats.clone(),
            params: params.clone(),
            baselines: baselines.clone(),
            noise,
            robot_state: std::sync::Mutex::new(state_reader.clone()),
            started_ns,
            cells: cells.len(),
            initial_mode: mode,
            initial_preset: config.behaviour().preset,
            rest_period_ms: config.runtime().rest_period_ms,
            recorder: trace.recorder.as_ref().map(|r| r.stats.clone()),
        });

        let mut tasks: Vec<_> = boxes.ingresses.into_iter().map(|ing| tokio::spawn(ing.run())).collect();
        // Command the boxes into the mode (acknowledged; not fatal when a box does not answer).
        for b in &shared.boxes {
            tasks.push(tokio::spawn(build::command_mode(b.commander.clone(), b.id, mode)));
        }

        let control_loop = ControlLoop::new(
            Pipeline::new(&config.pipeline(), mode, opts.dry_run),
            boxes.consumers,
            state_reader,
            command_writer,
            status_writer,
            ParamsReader::new(params),
            BaselineReader::new(baselines),
            req_rx,
            link.clone(),
            loop_stats.clone(),
            trace.producer,
        );
        let control = build::start_control(control_loop, config.runtime(), opts.require_rt, &doorbell, &loop_stats)?;

        let (shutdown_tx, shutdown_rx) = tokio::sync::watch::channel(false);
        let robot = RobotLink {
            rtde: config.rtde().clone(),
            state: state_writer,
            command: command_reader,
            flags: link,
            bell: control.link_bell,
            rest_period: config.rtde().hold_exchange_period(config.runtime().rest_period_ms),
        };
        let link_thread = build::start_link(robot, shutdown_rx, config.runtime(), opts.require_rt)?;

        let handler = Arc::new(handler::DaemonHandler {
            shared: shared.clone(),
            status: std::sync::Mutex::new(status_reader),
            requests: req_tx.clone(),
            doorbell: doorbell.clone(),
            cpu: std::sync::Mutex::new(cpu::CpuSampler::new(started_ns)),
            reach: crate::config::FusionReach::of_scales(config.skin().cells.iter().map(|c| c.scale)),
        });
        if let Some(listener) = control_listener {
            tasks.push(tokio::spawn(build::serve_control_socket(listener, handler.clone())));
        }
        Ok(Daemon {
            shared,
            handler,
            requests: req_tx,
            status_bell: control.status_bell,
            doorbell,
            rt_applied: control.thread.applied().clone(),
            control: Some(control.thread),
            link_applied: link_thread.applied.clone(),
            link: Some(link_thread),
            finished: control.finished,
            shutdown: shutdown_tx,
            tasks,
            trace: trace.consumer,
            recorder: trace.recorder,
            listen: boxes.listen,
            control_socket_file,
        })
    }

    /// The newest pipeline snapshot.
    pub fn status(&self) -> Option<PipelineStatus> {
        self.handler.pipeline_status()
    }

    /// Ready for systemd: the robot program plays and the control loop runs and is Active.
    pub fn is_ready(&self) -> bool {
        self.shared.link.playing.load(Ordering::Relaxed)
            && self.shared.loop_stats.running()
            && self.status().is_some_and(|p| p.state == SupervisorState::Active)
    }

    /// The control loop ticked recently (for the systemd watchdog): within 100 ms, or two rest
    /// periods while it rests.
    pub fn is_healthy(&self) -> bool {
        let max_age_ms = 100u64.max(2 * self.shared.rest_period_ms);
        self.shared.loop_stats.is_healthy(monotonic_ns(), max_age_ms * 1_000_000)
    }

    /// Fault injection for the end-to-end tests (`test-support`): ends box `index`'s ingress
    /// task as a panic in it would.
    #[cfg(any(test, feature = "test-support"))]
    pub fn abort_ingress(&self, index: usize) {
        self.tasks[index].abort();
    }

    /// Takes the trace so far (the demo drains it while running).
    pub fn drain_trace(&mut self, out: &mut Vec<TraceSample>) {
        if let Some(t) = self.trace.as_mut() {
            t.drain(usize::MAX, |s| out.push(s));
        }
    }

    /// Controlled stop: ramp to zero, robot program stopped, then everything ends. Waits at most
    /// `timeout` for the ramp and the robot program.
    pub async fn stop(mut self, timeout: Duration) -> RunSummary {
        let _ = self.requests.send(ControlRequest::Stop);
        self.doorbell.ring();
        let deadline = tokio::time::Instant::now() + timeout;
        let mut trace = Vec::new();
        // A control thread that has ended (it panicked) finishes no ramp: no wait for it.
        while !self.finished.load(Ordering::Relaxed)
            && !self.control.as_ref().is_some_and(|c| c.is_finished())
            && tokio::time::Instant::now() < deadline
        {
            self.drain_trace(&mut trace);
            tokio::time::sleep(Duration::from_millis(2)).await;
        }
        let stopped_cleanly = self.finished.load(Ordering::Relaxed);
        let _ = self.shutdown.send(true);
        // Give the RTDE task a moment to see the program end, then stop everything.
        let link_deadline = tokio::time::Instant::now() + Duration::from_millis(200);
        while self.shared.link.playing.load(Ordering::Relaxed) && tokio::time::Instant::now() < link_deadline {
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
        if let Some(c) = self.control.take() {
            c.request_stop();
            let _ = tokio::task::spawn_blocking(move || c.join()).await;
        }
        self.drain_trace(&mut trace);
        if let Some(r) = self.recorder.take() {
            let stats = tokio::task::spawn_blocking(move || r.finish()).await;
            if let Ok(s) = stats {
                tracing::info!(path = %s.path.display(), rows = s.rows(), dropped = s.dropped(), "recording ended");
            }
        }
        if let Some(mut l) = self.link.take() {
            l.abort();
            let _ = tokio::task::spawn_blocking(move || l.join()).await;
        }
        for t in &self.tasks {
            t.abort();
        }
        // The socket's file goes with the daemon (a later skinctl then says "no daemon" rather
        // than "connection refused"), unless another daemon has bound a new one there since.
        if let Some((path, ino)) = self.control_socket_file.take() {
            use std::os::unix::fs::MetadataExt;
            if std::fs::symlink_metadata(&path).is_ok_and(|m| m.ino() == ino) {
                let _ = std::fs::remove_file(&path);
            }
        }
        let pipeline = self.status();
        RunSummary {
            loop_stats: self.shared.loop_stats.snapshot(),
            boxes: self.shared.boxes.iter().map(|b| b.counters.snapshot(b.id)).collect(),
            pipeline,
            trace,
            stopped_cleanly,
            control_thread_ended: false,
            ended: None,
        }
    }

    /// What has ended on its own ([`Ended`]): the control thread, the RTDE link thread (it ends
    /// by itself only after the controlled stop) or an ingress task (it runs until the stop
    /// aborts it). `Daemon::start` spawns the ingress tasks first, one per box in the order of
    /// `shared.boxes`.
    fn ended_on_its_own(&self) -> Option<Ended> {
        if self.control.as_ref().is_some_and(|c| c.is_finished()) {
            return Some(Ended::ControlThread);
        }
        if self.link.as_ref().is_some_and(|l| l.is_finished()) {
            return Some(Ended::LinkThread);
        }
        self.shared.boxes.iter().zip(&self.tasks).find(|(_, t)| t.is_finished()).map(|(b, _)| Ended::Ingress(b.id))
    }
}

/// Control periods per resting tick: `rest_period_ms` in periods (1: never rests).
fn rest_periods(rt: &crate::runtime::params::RuntimeParams) -> u32 {
    if rt.rest_period_ms == 0 {
        return 1;
    }
    (rt.rest_period_ms.saturating_mul(1000) / rt.period_us.max(1)).clamp(1, u64::from(u32::MAX)) as u32
}

/// Runs the daemon until `shutdown` resolves, with systemd notification when `$NOTIFY_SOCKET`
/// is set: READY=1 once ready, STATUS= on every supervisor state change, WATCHDOG=1 at half of
/// WATCHDOG_USEC while the control loop is healthy (on time: see [`next_wake`]), STOPPING=1 on
/// shutdown. Ends early, with [`RunSummary::ended`] set, when the control thread, the RTDE link
/// thread or a box's ingress task ended on its own; the caller exits with a failure status then
/// ([`RunSummary::failure`]), and the watchdog is no longer pinged.
pub async fn run(
    config: &Config,
    opts: &Options,
    shutdown: impl std::future::Future<Output = ()>,
) -> Result<RunSummary, DaemonError> {
    serve(Daemon::start(config, opts).await?, shutdown).await
}

/// [`run`] on a started daemon.
pub async fn serve(daemon: Daemon, shutdown: impl std::future::Future<Output = ()>) -> Result<RunSummary, DaemonError> {
    let notifier = match Notifier::from_env() {
        Some(Ok(n)) => Some(n),
        Some(Err(e)) => {
            tracing::warn!("NOTIFY_SOCKET is set but unusable: {e}");
            None
        }
        None => None,
    };
    let watchdog = crate::runtime::notify::watchdog_interval();
    let mut ready_sent = false;
    let mut supervisor_log = supervisor_log::SupervisorLog::default();
    let mut last_ping = tokio::time::Instant::now();
    tokio::pin!(shutdown);
    // Woken by every supervisor state change; otherwise once a second (or twice per systemd
    // watchdog interval), so that a resting daemon is not woken for nothing.
    let status_changes = daemon.status_bell.waiter().map_err(|e| DaemonError::Control(rt::RtError::Spawn(e)))?;
    let idle = watchdog.map_or(Duration::from_secs(1), |w| w.min(Duration::from_secs(1)));
    let mut ended = None;
    loop {
        let wake = next_wake(tokio::time::Instant::now(), last_ping, watchdog, idle);
        tokio::select! {
            _ = &mut shutdown => break,
            _ = status_changes.wait() => {}
            _ = tokio::time::sleep_until(wake) => {}
        }
        if let Some(e) = daemon.ended_on_its_own() {
            tracing::error!("{e}: stopping with a failure status");
            ended = Some(e);
            break;
        }
        if !ready_sent && daemon.is_ready() {
            ready_sent = true;
            tracing::info!(
                "ready: sockets bound, robot program playing, every interface box heard, control loop active"
            );
            if let Some(n) = notifier.as_ref() {
                let _ = n.ready();
            }
        }
        let now = monotonic_ns();
        if let Some(p) = daemon.status() {
            let problem = p.problem_text().unwrap_or_default();
            let line = match p.state {
                SupervisorState::Faulted(_) => format!("faulted: {}", p.reason_text().unwrap_or_default()),
                SupervisorState::Connecting if !problem.is_empty() => format!("connecting, waiting: {problem}"),
                s => s.name().to_string(),
            };
            let mode = match p.mode {
                SkinMode::Data => "data",
                SkinMode::Event => "event",
            };
            let faulted = matches!(p.state, SupervisorState::Faulted(_));
            let status =
                supervisor_log.observe(&line, faulted, now, || format!("{line}, {mode} mode, {}", p.preset.name()));
            if let (Some(status), Some(n)) = (status, notifier.as_ref()) {
                let _ = n.status(status);
            }
        }
        // Folded log lines whose window has passed (docs/runtime.md, "Logging").
        supervisor_log.flush(now);
        for b in &daemon.shared.boxes {
            b.commander.flush_log(now);
        }
        let Some(n) = notifier.as_ref() else { continue };
        if let Some(w) = watchdog {
            if tokio::time::Instant::now() >= last_ping + w && daemon.is_healthy() {
                let _ = n.watchdog();
                last_ping = tokio::time::Instant::now();
            }
        }
    }
    if let Some(n) = notifier.as_ref() {
        let _ = n.stopping();
    }
    let mut summary = daemon.stop(Duration::from_millis(2000)).await;
    summary.control_thread_ended = ended == Some(Ended::ControlThread);
    summary.ended = ended;
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A configured socket in a directory that does not exist is refused and nothing is created;
    /// the only directory skind makes itself is `/run/skind-<stem>`, without systemd.
    #[test]
    fn the_control_socket_directory_is_never_created_but_the_runtime_directory() {
        let config = crate::config::load(concat!(env!("CARGO_MANIFEST_DIR"), "/config/minimal.toml")).unwrap();
        let mut runtime = config.runtime().clone();
        let top = std::env::temp_dir().join(format!("skind-no-such-dir-{}", std::process::id()));
        let path = top.join("a/skind.sock");
        runtime.control_socket = Some(path.to_string_lossy().into_owned());
        let e = bind_control_socket(&runtime, config.path()).unwrap_err().to_string();
        assert!(e.contains(&format!("the directory {} does not exist", top.join("a").display())), "{e}");
        assert!(!top.exists(), "no directory was created");
        assert_eq!(control_socket_place(&runtime, config.path(), Some("/run/skind-x")), (path, None));
        runtime.control_socket = None;
        assert_eq!(
            control_socket_place(&runtime, config.path(), Some("/run/skind-x")),
            ("/run/skind-x/skind.sock".into(), None),
            "systemd made $RUNTIME_DIRECTORY"
        );
        assert_eq!(
            control_socket_place(&runtime, config.path(), None),
            ("/run/skind-minimal/skind.sock".into(), Some("/run/skind-minimal".into()))
        );
    }

    /// WatchdogSec=2s: a ping is due every second. A state change wakes the loop 0.95 s after a
    /// ping; the next wake must still come at the ping due 1 s after it, not 1 s after the state
    /// change (1.95 s, 50 ms before systemd aborts the daemon).
    #[test]
    fn a_wake_for_a_state_change_does_not_push_the_watchdog_ping_back() {
        let t0 = tokio::time::Instant::now();
        let (w, idle) = (Some(Duration::from_secs(1)), Duration::from_secs(1));
        let ms = Duration::from_millis;
        assert_eq!(next_wake(t0 + ms(950), t0, w, idle), t0 + ms(1000));
        assert_eq!(next_wake(t0, t0, w, idle), t0 + ms(1000));
        // Idle shorter than the time to the ping: the idle wake comes first.
        assert_eq!(next_wake(t0 + ms(100), t0, w, ms(300)), t0 + ms(400));
        // A ping held back (unhealthy loop) is retried every 100 ms, not at once in a spin.
        assert_eq!(next_wake(t0 + ms(1500), t0, w, idle), t0 + ms(1600));
        // Without a watchdog only the idle period counts.
        assert_eq!(next_wake(t0 + ms(950), t0, None, idle), t0 + ms(1950));
    }

    /// A control thread that ended on its own, or a stop that did not finish, exits with a
    /// failure status (systemd restarts the daemon); only a clean stop is a success.
    #[test]
    fn a_dead_control_thread_or_an_unfinished_stop_is_a_failure() {
        assert_eq!(exit_failure(None, true), None);
        assert!(exit_failure(Some(Ended::ControlThread), false).unwrap().contains("control thread ended"));
        assert!(exit_failure(Some(Ended::ControlThread), true).unwrap().contains("control thread ended"));
        assert!(exit_failure(None, false).unwrap().contains("did not finish"));
        assert!(exit_failure(Some(Ended::LinkThread), true).unwrap().contains("RTDE link thread ended"));
        assert!(exit_failure(Some(Ended::Ingress(2)), true).unwrap().contains("skin ingress task for box 2 ended"));
    }
}
