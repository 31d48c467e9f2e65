//! The RTDE link's own OS thread ("skind-rtde"): a current-thread tokio runtime that runs
//! [`RobotLink::run`] and nothing else, at SCHED_FIFO `runtime.link_priority` (below the control
//! thread's), pinned to the control thread's core (`runtime.core`).
//!
//! Why that core: the tick's prompt send rings the link right after the tick, on the control
//! core. Sharing it, the link wakes there as soon as the tick sleeps, with no cross-core wake-up;
//! unpinned, the kernel woke the real-time link on the other core (the control core was busy with
//! the higher-priority tick), and event mode's touch-to-command p50 went from 150 to 240 us
//! (docs/bench/daemon.md). The tick always preempts the link there (higher priority).
//!
//! Why not the shared I/O thread: the link is part of the real-time chain (robot state in, the
//! tick's command out, every 2 ms, and the robot program's run watchdog ends the program after
//! `stale_after_ms` without a new command), while the skin ingress on the I/O thread reads
//! untrusted input. A flood of datagrams at the skin port, or any busy process on the robot PC,
//! must not delay the exchange with the robot. Measured: two processes flooding the skin port
//! starved the shared thread's RTDE task into repeated stale-state faults and run-watchdog stops
//! (docs/bench/daemon.md, "A flood at the skin port"). The ingress stays SCHED_OTHER on purpose: at
//! a real-time priority a flood would take a whole core from everything else.

use std::sync::atomic::Ordering;
use std::sync::{Arc, mpsc};
use std::thread::JoinHandle;

use super::robot_link::{LinkFlags, RobotLink};
use crate::runtime::rt::{RtApplied, RtConfig, prepare_current_thread};

/// OS thread name of the link (at most 15 bytes are visible in `ps`).
pub const LINK_THREAD_NAME: &str = "skind-rtde";

/// The running link thread. Dropping it ends the link at its next await (as [`Self::abort`]).
pub struct LinkThread {
    handle: Option<JoinHandle<()>>,
    abort: Option<tokio::sync::oneshot::Sender<()>>,
    /// What the set-up achieved: core, SCHED_FIFO priority, the steps that fell back (logged by
    /// [`spawn`] too).
    pub applied: RtApplied,
}

impl LinkThread {
    /// Ends the link now, wherever it is (even while it still streams for a controlled stop).
    pub fn abort(&mut self) {
        if let Some(a) = self.abort.take() {
            let _ = a.send(());
        }
    }

    /// The thread has ended: after [`Self::abort`], or on its own (a panic, or a link that gave
    /// up: [`RobotLink::run`] ends by itself only after the controlled stop). `run` ends the
    /// daemon with a failure then.
    pub fn is_finished(&self) -> bool {
        self.handle.as_ref().is_none_or(|h| h.is_finished())
    }

    /// Waits for the thread to end (call [`Self::abort`] first, or let the link end by itself).
    pub fn join(mut self) {
        if let Some(h) = self.handle.take() {
            if h.join().is_err() {
                tracing::error!("RTDE link thread panicked");
            }
        }
    }
}

/// How the link thread is set up.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LinkSetup {
    /// SCHED_FIFO priority, `None` for SCHED_OTHER.
    pub priority: Option<i32>,
    /// Core to pin to (the control thread's), `None` leaves the affinity alone.
    pub core: Option<usize>,
    /// Refuse to start when a step fails (`--require-rt`); otherwise a warning and on without it.
    pub require_rt: bool,
}

/// Clears the link's `connected` and `playing` flags when the link thread ends, also when it
/// unwinds from a panic: a dead link must not go on counting as connected with skind's program
/// playing (the control loop, the status report and readiness read these flags).
struct LinkDown(Arc<LinkFlags>);

impl Drop for LinkDown {
    fn drop(&mut self) {
        self.0.connected.store(false, Ordering::Relaxed);
        self.0.playing.store(false, Ordering::Relaxed);
        self.0.foreign_program.store(false, Ordering::Relaxed);
    }
}

/// Fault injection for the end-to-end tests (`test-support`): the next link thread whose robot
/// is at this RTDE port panics once its link is connected (0: none). Keyed by the port, so that a
/// daemon of another test in the same process (its own ur-sim, its own port) runs untouched.
#[cfg(any(test, feature = "test-support"))]
pub static PANIC_WHEN_CONNECTED_TO_PORT: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);

/// Starts the link thread.
pub fn spawn(
    link: RobotLink,
    shutdown: tokio::sync::watch::Receiver<bool>,
    setup: LinkSetup,
) -> Result<LinkThread, String> {
    let (abort_tx, abort_rx) = tokio::sync::oneshot::channel::<()>();
    let (setup_tx, setup_rx) = mpsc::sync_channel::<Result<RtApplied, String>>(1);
    // The control thread's steps, less the process-wide ones it has done already (mlockall) and
    // the stack pre-fault (the link's futures live on the heap).
    let cfg = RtConfig {
        name: LINK_THREAD_NAME.into(),
        core: setup.core,
        priority: setup.priority,
        require_rt: setup.require_rt,
        lock_memory: false,
        prefault_stack: 0,
        ..RtConfig::default()
    };
    let handle = std::thread::Builder::new()
        .name(LINK_THREAD_NAME.into())
        .spawn(move || {
            let _down = LinkDown(link.flags.clone());
            let applied = match prepare_current_thread(&cfg) {
                Ok(a) => a,
                Err(e) => {
                    let _ = setup_tx.send(Err(format!("RTDE link thread: {e}")));
                    return;
                }
            };
            let rt = match tokio::runtime::Builder::new_current_thread().enable_all().build() {
                Ok(rt) => rt,
                Err(e) => {
                    let _ = setup_tx.send(Err(format!("RTDE link thread: cannot build its runtime: {e}")));
                    return;
                }
            };
            for w in &applied.warnings {
                tracing::warn!(thread = LINK_THREAD_NAME, "{w}");
            }
            let _ = setup_tx.send(Ok(applied));
            drop(setup_tx);
            #[cfg(any(test, feature = "test-support"))]
            let (flags, port) = (link.flags.clone(), u32::from(link.rtde.port));
            let run = link.run(shutdown);
            #[cfg(any(test, feature = "test-support"))]
            let run = async move {
                if port != 0 && PANIC_WHEN_CONNECTED_TO_PORT.load(Ordering::Relaxed) == port {
                    tokio::select! {
                        _ = run => {}
                        _ = async {
                            while !flags.connected.load(Ordering::Relaxed) {
                                tokio::time::sleep(std::time::Duration::from_millis(1)).await;
                            }
                        } => {
                            PANIC_WHEN_CONNECTED_TO_PORT.store(0, Ordering::Relaxed);
                            panic!("test: the RTDE link thread panics");
                        }
                    }
                } else {
                    run.await
                }
            };
            rt.block_on(async move {
                tokio::select! {
                    _ = run => {}
                    // Sent or dropped: either way the daemon is done with the link.
                    _ = abort_rx => {}
                }
            });
        })
        .map_err(|e| format!("cannot spawn the RTDE link thread: {e}"))?;
    match setup_rx.recv() {
        Ok(Ok(applied)) => Ok(LinkThread { handle: Some(handle), abort: Some(abort_tx), applied }),
        Ok(Err(e)) => {
            let _ = handle.join();
            Err(e)
        }
        Err(_) => {
            let _ = handle.join();
            Err("RTDE link thread ended during its set-up".into())
        }
    }
}
