//! The builders [`Daemon::start`](super::Daemon::start) is made of: the interface boxes (one
//! socket, command path, queue and ingress task each), the per-tick trace, the control thread and
//! the RTDE link thread. Each opens what it needs and fails with the [`DaemonError`] that names it.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use super::commands::{BoxCommander, BoxSetup};
use super::control::ControlLoop;
use super::ingress::{FrameHandler, Ingress};
use super::robot_link::RobotLink;
use super::{BoxHandle, DaemonError, TraceSample, handler, link_thread, recorder, rest_periods};
use crate::config::Config;
use crate::control_socket::SharedNoise;
use crate::pipeline::SkinInput;
use crate::pipeline::accept::counters::BoxCounters;
use crate::runtime::doorbell::{Doorbell, TaskBell};
use crate::runtime::net::{AsyncIngress, DEFAULT_BATCH, DEFAULT_MAX_DATAGRAM, IngressSocket, SocketConfig};
use crate::runtime::params::RuntimeParams;
use crate::runtime::queue::{RecordConsumer, RecordProducer, record_queue};
use crate::runtime::rt::{self, LoopStats, RtConfig};
use crate::skin::{CellIndex, InterfaceBox, SkinMode};

/// The interface boxes, opened: what the rest of the daemon keeps of each, the ingress tasks to
/// spawn, the control loop's ends of their queues, and the local UDP addresses.
pub(super) struct Boxes {
    pub handles: Vec<BoxHandle>,
    pub ingresses: Vec<Ingress>,
    pub consumers: Vec<RecordConsumer<SkinInput>>,
    pub listen: Vec<Option<std::net::SocketAddr>>,
}

/// Opens every box of the config ([`open_box`]); the first that cannot be opened stops the start.
pub(super) fn open_boxes(
    config: &Config,
    mode: SkinMode,
    index: &Arc<CellIndex>,
    noise: &Arc<SharedNoise>,
    doorbell: &Arc<Doorbell>,
) -> Result<Boxes, DaemonError> {
    let setup = BoxSetup::from_config(config.skin());
    let mut boxes = Boxes { handles: Vec::new(), ingresses: Vec::new(), consumers: Vec::new(), listen: Vec::new() };
    for b in &config.skin().boxes {
        let (producer, consumer) = record_queue::<SkinInput>(config.runtime().queue_capacity);
        let (handle, ingress, listen) = open_box(b, setup, mode, producer, index, noise, doorbell)?;
        boxes.handles.push(handle);
        boxes.ingresses.push(ingress);
        boxes.consumers.push(consumer);
        boxes.listen.push(listen);
    }
    Ok(boxes)
}

/// One box: its socket, its commander (sending from the same socket) and its ingress.
fn open_box(
    b: &InterfaceBox,
    setup: BoxSetup,
    mode: SkinMode,
    producer: RecordProducer<SkinInput>,
    index: &Arc<CellIndex>,
    noise: &Arc<SharedNoise>,
    doorbell: &Arc<Doorbell>,
) -> Result<(BoxHandle, Ingress, Option<std::net::SocketAddr>), DaemonError> {
    let err = |what: String| DaemonError::Socket { box_id: b.id, what };
    let sc = SocketConfig::from_box(b).map_err(|e| err(e.to_string()))?;
    let socket = IngressSocket::open(&sc, DEFAULT_BATCH, DEFAULT_MAX_DATAGRAM)
        .map_err(|e| err(format!("cannot open its socket ({sc:?}): {e}")))?;
    let listen = socket.local_addr();
    // Commands leave from the ingress socket itself, so the box's ACKs (sent back to the
    // command's source) arrive where the ingress reads.
    let command_socket = socket.socket().try_clone().map_err(|e| err(format!("command socket: {e}")))?;
    let commander =
        Arc::new(BoxCommander::new(b, setup, command_socket).map_err(|e| err(format!("command socket: {e}")))?);
    // The mode this box is to stream in, known before its first frame: the ingress re-commands a
    // box seen in the other mode.
    commander.mark_mode(mode);
    let socket = AsyncIngress::new(socket).map_err(|e| err(e.to_string()))?;
    let counters = Arc::new(BoxCounters::new());
    let frames = FrameHandler::new(
        b.id,
        producer,
        counters.clone(),
        index.clone(),
        noise.clone(),
        commander.clone(),
        commander.acked.clone(),
        doorbell.clone(),
    );
    Ok((BoxHandle { id: b.id, counters, commander }, Ingress { socket, frames }, listen))
}

/// Commands a box into `mode`, acknowledged; not fatal when the box does not answer. A box that
/// is not up yet (it boots after the daemon) is asked again every second until it acknowledges,
/// so it does not stream in the wrong mode forever.
pub(super) async fn command_mode(commander: Arc<BoxCommander>, box_id: u16, mode: SkinMode) {
    let mut warned = false;
    loop {
        match commander.set_mode(mode).await {
            Ok(true) => {
                tracing::info!(box_id, ?mode, "interface box acknowledged the mode");
                return;
            }
            Ok(false) if commander.has_link() => {
                if !warned {
                    tracing::warn!(box_id, ?mode, "interface box did not acknowledge the mode; retrying every second");
                    warned = true;
                }
            }
            Ok(false) => return,
            Err(e) if !warned => {
                tracing::warn!(box_id, "cannot command the interface box: {e}; retrying every second");
                warned = true;
            }
            Err(_) => {}
        }
        tokio::time::sleep(Duration::from_secs(1)).await;
    }
}

/// Where the per-tick trace goes: to the recorder's file, or kept for the caller (the demo), or
/// nowhere.
pub(super) struct Trace {
    pub producer: Option<RecordProducer<TraceSample>>,
    pub consumer: Option<RecordConsumer<TraceSample>>,
    pub recorder: Option<recorder::Recorder>,
}

pub(super) fn trace_outputs(
    record_file: Option<recorder::RecordFile>,
    keep: bool,
    ids: &[u16],
    started_ns: u64,
    runtime: &RuntimeParams,
) -> Result<Trace, DaemonError> {
    Ok(match record_file {
        Some(file) => {
            let (p, c) = record_queue::<TraceSample>(recorder::RECORD_QUEUE_CAPACITY);
            let format = recorder::RowFormat::new(ids.to_vec(), started_ns);
            let recorder =
                file.start(c, format, Duration::from_micros(runtime.period_us)).map_err(DaemonError::Record)?;
            Trace { producer: Some(p), consumer: None, recorder: Some(recorder) }
        }
        None if keep => {
            let (p, c) = record_queue::<TraceSample>(1 << 16);
            Trace { producer: Some(p), consumer: Some(c), recorder: None }
        }
        None => Trace { producer: None, consumer: None, recorder: None },
    })
}

/// The running control thread and the bells it rings.
pub(super) struct Control {
    pub thread: rt::ControlThread,
    /// Set by the control loop when it has finished (a requested stop ramped to zero).
    pub finished: Arc<AtomicBool>,
    /// Rung when a tick ends a rest: the RTDE link speeds up again.
    pub link_bell: Arc<TaskBell>,
    /// Rung when the supervisor state changes.
    pub status_bell: Arc<TaskBell>,
}

/// Spawns the real-time control thread running `control` ([`rt::spawn_with_doorbell`]).
pub(super) fn start_control(
    mut control: ControlLoop,
    runtime: &RuntimeParams,
    require_rt: bool,
    doorbell: &Arc<Doorbell>,
    loop_stats: &Arc<LoopStats>,
) -> Result<Control, DaemonError> {
    let bell = || TaskBell::new().map(Arc::new).map_err(|e| DaemonError::Control(rt::RtError::Spawn(e)));
    let (link_bell, status_bell) = (bell()?, bell()?);
    let finished = control.finished.clone();
    control.doorbell = doorbell.clone();
    control.link_bell = Some(link_bell.clone());
    control.status_bell = Some(status_bell.clone());
    control.rest_periods = rest_periods(runtime);
    let rt_cfg = RtConfig::from_runtime(runtime, require_rt);
    let thread =
        rt::spawn_with_doorbell(rt_cfg, loop_stats.clone(), Some(doorbell.clone()), move |ctx| control.step(ctx))
            .map_err(DaemonError::Control)?;
    for w in &thread.applied().warnings {
        tracing::warn!("control thread: {w}");
    }
    tracing::info!("control thread: {}, period {} us", thread.applied(), runtime.period_us);
    Ok(Control { thread, finished, link_bell, status_bell })
}

/// Spawns the RTDE link thread running `robot` until `shutdown`.
pub(super) fn start_link(
    robot: RobotLink,
    shutdown: tokio::sync::watch::Receiver<bool>,
    runtime: &RuntimeParams,
    require_rt: bool,
) -> Result<link_thread::LinkThread, DaemonError> {
    let setup = link_thread::LinkSetup {
        priority: (runtime.link_priority > 0).then_some(runtime.link_priority),
        core: runtime.core,
        require_rt,
    };
    let thread = link_thread::spawn(robot, shutdown, setup).map_err(DaemonError::Link)?;
    tracing::info!("RTDE link thread: {}", thread.applied);
    Ok(thread)
}

/// Serves the operator's control socket until the daemon stops.
pub(super) async fn serve_control_socket(listener: tokio::net::UnixListener, handler: Arc<handler::DaemonHandler>) {
    if let Err(e) = crate::control_socket::serve(listener, handler).await {
        tracing::error!("control socket: {e}");
    }
}
