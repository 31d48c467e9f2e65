//! The control thread: pinned, SCHED_FIFO, memory locked, stack pre-faulted, absolute deadlines.
//!
//! [`spawn`] starts an OS thread that prepares itself for real-time work and then runs a periodic
//! loop calling a user step function once per period:
//!
//! ```text
//! setup (on the new thread, before the first tick; may log, may allocate):
//!   1. sched_setaffinity  -> pinned to RtConfig::core
//!   2. mlockall(MCL_CURRENT | MCL_FUTURE)
//!   3. stack pre-fault (touch RtConfig::prefault_stack bytes of stack)
//!   4. pthread_setschedparam(SCHED_FIFO, RtConfig::priority)
//!   any step that fails: a warning and a fall-back (no pinning, no lock, SCHED_OTHER), or, with
//!   RtConfig::require_rt, spawn() returns RtError::Refused and the thread ends.
//! loop (no allocation, no lock, no log):
//!   clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, deadline)
//!     (or, resting, a futex wait to the same absolute deadline that a Doorbell ring cuts short)
//!   record lateness = wake - deadline (timer wake-ups only)
//!   control = step(TickContext { now_ns, deadline_ns, tick_index, missed, period_ns, woken })
//!   record compute = end - wake
//!   deadline = next deadline in the future (Pacer::advance: skip ahead, count, never burst)
//! ```
//!
//! Resting: a step may answer [`LoopControl::Rest`]`(n)`: the next deadline is then n periods
//! away on the same grid, and with a [`Doorbell`] (see [`spawn_with_doorbell`]) a ring wakes
//! the loop at once; the woken tick runs immediately and the loop then continues on the grid
//! (the next deadline is the first grid point after the woken tick). This is how the event-mode
//! control thread sleeps while nothing touches the skin and the arm is at rest.
//!
//! Deadlines are absolute multiples of the period from the loop's start: sleeping to an absolute
//! time does not accumulate the drift that "sleep(period - compute)" does. When a tick ends after
//! the next deadline (an overrun, or a late wake-up from steal time), the deadlines that already
//! passed are skipped, not run back to back: the loop waits for the first deadline still in the
//! future, counts one overrun and the skipped deadlines, and tells the next tick how many were
//! missed ([`TickContext::missed`]). The supervisor decides whether a burst of overruns is a fault.
//!
//! The loop never logs: warnings would allocate and block on the terminal. Counters and the two
//! histograms in [`LoopStats`] are read by other threads (status, watchdog health).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;

use serde::{Deserialize, Serialize};

use super::doorbell::{Doorbell, Wake};
use super::histogram::{LatencyHistogram, LatencySummary};
use crate::runtime::params::RuntimeParams;

/// What the step function sees each tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TickContext {
    /// CLOCK_MONOTONIC when the thread woke [ns].
    pub now_ns: u64,
    /// The absolute deadline this tick was scheduled for [ns]; `now_ns - deadline_ns` is the
    /// wake-up lateness.
    pub deadline_ns: u64,
    /// Ticks run before this one (0, 1, 2, ...; skipped deadlines are not ticks).
    pub tick_index: u64,
    /// Deadlines skipped between the previous tick and this one (0 normally). Not counted: the
    /// grid point a woken previous tick ran in place of ([`Pacer::realign`]).
    pub missed: u64,
    /// The loop period [ns].
    pub period_ns: u64,
    /// The tick was started early by a doorbell ring while resting (then `deadline_ns` is the
    /// grid point just before `now_ns`).
    pub woken: bool,
}

/// The step function's answer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LoopControl {
    Continue,
    /// Continue, and move every following deadline by this many ns (phase adjustment, e.g. to
    /// lock the tick to the robot's packet clock). The loop clamps it to a quarter period.
    Shift(i64),
    /// Nothing to do for a while: the next deadline is this many periods away (at least 1),
    /// unless the loop's doorbell rings first.
    Rest(u32),
    /// Continue with this phase shift (as [`LoopControl::Shift`]), but let a doorbell ring start
    /// the next tick early (the event-mode loop waiting for a first touch while the arm moves).
    Watch(i64),
    Stop,
}

/// How the control thread is set up.
#[derive(Debug, Clone, PartialEq)]
pub struct RtConfig {
    /// OS thread name (at most 15 bytes are visible in `ps`).
    pub name: String,
    pub period_ns: u64,
    /// Core to pin to; `None` leaves the affinity alone.
    pub core: Option<usize>,
    /// SCHED_FIFO priority (1..=99); `None` keeps SCHED_OTHER.
    pub priority: Option<i32>,
    /// Refuse to start (an error from [`spawn`]) when any real-time step fails.
    pub require_rt: bool,
    /// mlockall(MCL_CURRENT | MCL_FUTURE). Process-wide.
    pub lock_memory: bool,
    /// Stack of the thread [bytes]. Under `mlockall` every page of it is resident and locked.
    pub stack_size: usize,
    /// Stack bytes touched before the first tick so that no page fault happens on first use.
    pub prefault_stack: usize,
}

impl Default for RtConfig {
    fn default() -> Self {
        Self {
            name: "skind-control".into(),
            period_ns: 2_000_000,
            core: None,
            priority: Some(80),
            require_rt: false,
            lock_memory: true,
            // 2 MiB, the size of every test thread: the test suite runs each path of the tick
            // (the pipeline's tests on test threads, the end-to-end tests on this thread) in a
            // debug build, whose frames are several times larger than release's. 8 MiB, as
            // before, kept 6 MiB more locked in memory for nothing.
            stack_size: 2 << 20,
            prefault_stack: 512 << 10,
        }
    }
}

impl RtConfig {
    /// From the `[runtime]` section (`period_us`, `core`, `rt_priority`) and `--require-rt`.
    pub fn from_runtime(rt: &RuntimeParams, require_rt: bool) -> Self {
        Self {
            period_ns: rt.period_us.saturating_mul(1000),
            core: rt.core,
            priority: Some(rt.rt_priority),
            require_rt,
            ..Self::default()
        }
    }
}

/// What the setup achieved.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct RtApplied {
    /// The core the thread is pinned to.
    pub core: Option<usize>,
    /// The SCHED_FIFO priority it runs at (`None`: SCHED_OTHER).
    pub fifo_priority: Option<i32>,
    pub memory_locked: bool,
    pub stack_prefaulted: usize,
    /// One line per step that fell back.
    pub warnings: Vec<String>,
}

/// One line for the start-up log: `core 1, SCHED_FIFO 80, memory locked, 512 KiB of stack
/// pre-faulted` (what fell back is in [`RtApplied::warnings`], logged as warnings).
impl std::fmt::Display for RtApplied {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.core {
            Some(c) => write!(f, "core {c}")?,
            None => write!(f, "not pinned")?,
        }
        match self.fifo_priority {
            Some(p) => write!(f, ", SCHED_FIFO {p}")?,
            None => write!(f, ", SCHED_OTHER")?,
        }
        if self.memory_locked {
            write!(f, ", memory locked")?;
        }
        if self.stack_prefaulted > 0 {
            write!(f, ", {} KiB of stack pre-faulted", self.stack_prefaulted >> 10)?;
        }
        Ok(())
    }
}

/// Why the control thread did not start.
#[derive(Debug)]
pub enum RtError {
    /// `period_ns` is 0 or `prefault_stack` does not fit the stack.
    InvalidConfig(String),
    /// `require_rt` and a real-time step failed.
    Refused(String),
    /// The OS refused the thread.
    Spawn(std::io::Error),
}

impl std::fmt::Display for RtError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RtError::InvalidConfig(m) => write!(f, "invalid control thread configuration: {m}"),
            RtError::Refused(m) => write!(f, "real-time setup failed and require_rt is set: {m}"),
            RtError::Spawn(e) => write!(f, "cannot spawn the control thread: {e}"),
        }
    }
}

impl std::error::Error for RtError {}

/// Counters and histograms of the loop, shared with readers on other threads.
#[derive(Debug, Default)]
pub struct LoopStats {
    ticks: AtomicU64,
    overruns: AtomicU64,
    missed: AtomicU64,
    last_tick_end_ns: AtomicU64,
    running: AtomicBool,
    rest_sleeps: AtomicU64,
    woken: AtomicU64,
    compute_total_ns: AtomicU64,
    /// Wake-up lateness: wake - deadline [ns].
    pub lateness: LatencyHistogram,
    /// Step function time: end - wake [ns].
    pub compute: LatencyHistogram,
}

impl LoopStats {
    pub fn new() -> Self {
        Self::default()
    }
    /// Ticks run.
    pub fn ticks(&self) -> u64 {
        self.ticks.load(Ordering::Relaxed)
    }
    /// Ticks that ended after the following deadline (each is one skip-ahead).
    pub fn overruns(&self) -> u64 {
        self.overruns.load(Ordering::Relaxed)
    }
    /// Deadlines skipped in total.
    pub fn missed(&self) -> u64 {
        self.missed.load(Ordering::Relaxed)
    }
    /// Sleeps longer than one period (each [`LoopControl::Rest`]).
    pub fn rest_sleeps(&self) -> u64 {
        self.rest_sleeps.load(Ordering::Relaxed)
    }
    /// Sum of every tick's compute time (end - wake) [ns]: the controller's own work, without
    /// the cost of waking up.
    pub fn compute_total_ns(&self) -> u64 {
        self.compute_total_ns.load(Ordering::Relaxed)
    }
    /// Rests cut short by a doorbell ring.
    pub fn woken(&self) -> u64 {
        self.woken.load(Ordering::Relaxed)
    }
    /// CLOCK_MONOTONIC at the end of the newest tick (0 before the first); the watchdog compares
    /// it with the time to tell a healthy loop.
    pub fn last_tick_end_ns(&self) -> u64 {
        self.last_tick_end_ns.load(Ordering::Acquire)
    }
    /// `true` while the loop runs.
    pub fn running(&self) -> bool {
        self.running.load(Ordering::Acquire)
    }
    /// `true` while the loop runs and its newest tick ended at most `max_age_ns` before `now_ns`
    /// (the condition for pinging the systemd watchdog).
    pub fn is_healthy(&self, now_ns: u64, max_age_ns: u64) -> bool {
        let last = self.last_tick_end_ns();
        self.running() && last != 0 && now_ns.saturating_sub(last) <= max_age_ns
    }

    pub fn snapshot(&self) -> LoopSnapshot {
        LoopSnapshot {
            ticks: self.ticks(),
            overruns: self.overruns(),
            missed: self.missed(),
            last_tick_end_ns: self.last_tick_end_ns(),
            running: self.running(),
            rest_sleeps: self.rest_sleeps(),
            woken: self.woken(),
            compute_total_ns: self.compute_total_ns(),
            lateness: self.lateness.snapshot().summary(),
            compute: self.compute.snapshot().summary(),
        }
    }
}

/// A serialisable copy of [`LoopStats`] for the control socket.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LoopSnapshot {
    pub ticks: u64,
    pub overruns: u64,
    pub missed: u64,
    pub last_tick_end_ns: u64,
    pub running: bool,
    /// Sleeps of more than one period while nothing happened (event mode, arm at rest).
    #[serde(default)]
    pub rest_sleeps: u64,
    /// Rests cut short because skin records or a request arrived.
    #[serde(default)]
    pub woken: u64,
    /// Sum of the ticks' compute times [ns].
    #[serde(default)]
    pub compute_total_ns: u64,
    pub lateness: LatencySummary,
    pub compute: LatencySummary,
}

/// Absolute-deadline pacing with skip-ahead, as plain arithmetic (no clock).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Pacer {
    period_ns: u64,
    deadline_ns: u64,
    /// Set by [`Self::realign`] for a tick woken between two grid points: it runs in place of
    /// the next one, which [`Self::advance`] then does not count as missed.
    early: bool,
}

impl Pacer {
    /// The first deadline is `start_ns + period_ns`. `period_ns` must be > 0 (0 is taken as 1).
    pub fn new(start_ns: u64, period_ns: u64) -> Self {
        let period_ns = period_ns.max(1);
        Self { period_ns, deadline_ns: start_ns.saturating_add(period_ns), early: false }
    }

    /// The deadline the next tick waits for.
    pub fn deadline(&self) -> u64 {
        self.deadline_ns
    }

    pub fn period(&self) -> u64 {
        self.period_ns
    }

    /// Moves the next deadline by `delta_ns`, clamped to +- a quarter period (phase adjustment;
    /// the period itself is unchanged).
    pub fn shift(&mut self, delta_ns: i64) {
        let q = (self.period_ns / 4) as i64;
        let d = delta_ns.clamp(-q, q);
        self.deadline_ns = self.deadline_ns.saturating_add_signed(d);
    }

    /// Moves the next deadline `periods` further along the grid (resting).
    pub fn skip(&mut self, periods: u64) {
        self.deadline_ns = self.deadline_ns.saturating_add(periods.saturating_mul(self.period_ns));
    }

    /// Woken at `now_ns` before the deadline: the deadline becomes the grid point at or just
    /// before `now_ns`, so that [`Self::advance`] after the woken tick goes to the first grid
    /// point after it. Woken between two grid points, the tick runs in place of the next one:
    /// [`Self::advance`] does not count that one as missed when the tick ends after it (a tick
    /// that starts 10 us before a grid point and takes 40 us is not late).
    pub fn realign(&mut self, now_ns: u64) {
        if now_ns < self.deadline_ns {
            let k = (self.deadline_ns - now_ns).div_ceil(self.period_ns);
            self.deadline_ns -= k * self.period_ns;
            self.early = self.deadline_ns < now_ns;
        }
    }

    /// After the tick for [`Self::deadline`] ended at `end_ns`: moves to the next deadline that is
    /// not yet past (`> end_ns`, or exactly the following one when the tick ended in time) and
    /// returns how many deadlines were skipped; after a tick woken between two grid points
    /// ([`Self::realign`]), the grid point it ran in place of is not one of them.
    pub fn advance(&mut self, end_ns: u64) -> u64 {
        let early = std::mem::take(&mut self.early);
        let next = self.deadline_ns.saturating_add(self.period_ns);
        if end_ns <= next {
            self.deadline_ns = next;
            return 0;
        }
        // Periods elapsed since this tick's deadline (>= 1); deadlines d+p .. d+k*p are past.
        let k = (end_ns - self.deadline_ns) / self.period_ns;
        self.deadline_ns = self.deadline_ns.saturating_add((k + 1).saturating_mul(self.period_ns));
        k - u64::from(early)
    }
}

/// CLOCK_MONOTONIC [ns].
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: valid pointer to a timespec; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    (ts.tv_sec as u64).wrapping_mul(1_000_000_000).wrapping_add(ts.tv_nsec as u64)
}

/// CPU time of the calling thread, user and kernel (CLOCK_THREAD_CPUTIME_ID) [ns]; 0 if the clock
/// cannot be read. For measurements (examples/runtime_latency, examples/wake_paths).
pub fn thread_cpu_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes one timespec through a valid pointer.
    if unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) } != 0 {
        return 0;
    }
    (ts.tv_sec as u64).wrapping_mul(1_000_000_000).wrapping_add(ts.tv_nsec as u64)
}

/// Sleeps until CLOCK_MONOTONIC reaches `deadline_ns` (absolute; restarts after signals).
pub fn sleep_until_ns(deadline_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: valid timespec; the remaining-time pointer may be null with TIMER_ABSTIME.
        let r = unsafe { libc::clock_nanosleep(libc::CLOCK_MONOTONIC, libc::TIMER_ABSTIME, &ts, std::ptr::null_mut()) };
        if r != libc::EINTR {
            return;
        }
    }
}

/// A running control thread.
pub struct ControlThread {
    handle: JoinHandle<LoopExit>,
    stop: Arc<AtomicBool>,
    stats: Arc<LoopStats>,
    applied: RtApplied,
    doorbell: Option<Arc<Doorbell>>,
}

/// How the loop ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LoopExit {
    pub ticks: u64,
    /// `true`: the step function returned [`LoopControl::Stop`]; `false`: [`ControlThread::request_stop`].
    pub stopped_by_step: bool,
}

impl ControlThread {
    /// Asks the loop to end after its current tick (at once if it rests on its doorbell).
    pub fn request_stop(&self) {
        self.stop.store(true, Ordering::Release);
        if let Some(bell) = &self.doorbell {
            bell.ring();
        }
    }
    /// A handle the stop can be requested through from elsewhere (a signal task).
    pub fn stop_flag(&self) -> Arc<AtomicBool> {
        self.stop.clone()
    }
    pub fn stats(&self) -> &Arc<LoopStats> {
        &self.stats
    }
    pub fn applied(&self) -> &RtApplied {
        &self.applied
    }
    pub fn is_finished(&self) -> bool {
        self.handle.is_finished()
    }
    /// Waits for the loop to end. `Err` carries the step function's panic.
    pub fn join(self) -> std::thread::Result<LoopExit> {
        self.handle.join()
    }
}

/// Starts the control thread; returns once its real-time setup is done (or refused).
///
/// `step` runs once per period on the new thread. It must not allocate, lock or block (the tests
/// prove it with a counting allocator, tests/support/alloc_guard.rs). A panic in `step` ends the
/// thread; [`ControlThread::join`] returns it.
pub fn spawn<F>(cfg: RtConfig, stats: Arc<LoopStats>, step: F) -> Result<ControlThread, RtError>
where
    F: FnMut(TickContext) -> LoopControl + Send + 'static,
{
    spawn_with_doorbell(cfg, stats, None, step)
}

/// [`spawn`], with a doorbell that cuts a [`LoopControl::Rest`] short when rung. The step arms
/// the doorbell (and checks for pending work after arming) before it answers `Rest`; the loop
/// disarms it on waking.
pub fn spawn_with_doorbell<F>(
    cfg: RtConfig,
    stats: Arc<LoopStats>,
    doorbell: Option<Arc<Doorbell>>,
    step: F,
) -> Result<ControlThread, RtError>
where
    F: FnMut(TickContext) -> LoopControl + Send + 'static,
{
    if cfg.period_ns == 0 {
        return Err(RtError::InvalidConfig("period_ns must be > 0".into()));
    }
    if cfg.prefault_stack + (64 << 10) > cfg.stack_size {
        return Err(RtError::InvalidConfig(format!(
            "prefault_stack {} needs stack_size >= {} (have {})",
            cfg.prefault_stack,
            cfg.prefault_stack + (64 << 10),
            cfg.stack_size
        )));
    }
    let stop = Arc::new(AtomicBool::new(false));
    let (tx, rx) = std::sync::mpsc::sync_channel::<Result<RtApplied, RtError>>(1);
    let thread_stop = stop.clone();
    let thread_stats = stats.clone();
    let thread_bell = doorbell.clone();
    let handle = std::thread::Builder::new()
        .name(cfg.name.clone())
        .stack_size(cfg.stack_size)
        .spawn(move || {
            let applied = match prepare_current_thread(&cfg) {
                Ok(a) => a,
                Err(e) => {
                    let _ = tx.send(Err(e));
                    return LoopExit { ticks: 0, stopped_by_step: false };
                }
            };
            for w in &applied.warnings {
                tracing::warn!(thread = %cfg.name, "{w}");
            }
            let _ = tx.send(Ok(applied));
            drop(tx);
            run_loop(cfg.period_ns, &thread_stop, &thread_stats, thread_bell.as_deref(), step)
        })
        .map_err(RtError::Spawn)?;
    match rx.recv() {
        Ok(Ok(applied)) => Ok(ControlThread { handle, stop, stats, applied, doorbell }),
        Ok(Err(e)) => {
            let _ = handle.join();
            Err(e)
        }
        Err(_) => Err(match handle.join() {
            Ok(_) => RtError::Refused("control thread ended during setup".into()),
            Err(_) => RtError::Refused("control thread panicked during setup".into()),
        }),
    }
}

fn os_error(what: &str, errno: i32) -> String {
    format!("{what}: {}", std::io::Error::from_raw_os_error(errno))
}

/// The real-time steps for the calling thread, in order (pin, mlockall, stack pre-fault,
/// SCHED_FIFO, as `cfg` asks); collects warnings or refuses with `require_rt`. The control
/// thread runs it before its loop, the RTDE link thread before its runtime.
pub fn prepare_current_thread(cfg: &RtConfig) -> Result<RtApplied, RtError> {
    let mut applied = RtApplied::default();
    let fail = |applied: &mut RtApplied, msg: String| -> Result<(), RtError> {
        if cfg.require_rt {
            Err(RtError::Refused(msg))
        } else {
            applied.warnings.push(format!("{msg}; continuing without it"));
            Ok(())
        }
    };
    if let Some(core) = cfg.core {
        // The mask the thread inherited (systemd's CPUAffinity=, taskset) does not bind its own
        // pin: say so when the pin leaves it, or another arm's threads may share the core.
        let given = allowed_cores();
        match pin_to_core(core) {
            Ok(()) => {
                applied.core = Some(core);
                if let Some(given) = given.filter(|g| !g.contains(&core)) {
                    applied.warnings.push(format!(
                        "core {core} lies outside the CPUs this process was given ({}): pinned there anyway; \
                         include it in the unit's CPUAffinity= (AllowedCPUs= would make the pin fail instead)",
                        cpu_list(&given)
                    ));
                }
            }
            Err(m) => fail(&mut applied, m)?,
        }
    }
    if cfg.lock_memory {
        // SAFETY: plain syscall.
        if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } == 0 {
            applied.memory_locked = true;
        } else {
            let errno = std::io::Error::last_os_error().raw_os_error().unwrap_or(0);
            fail(&mut applied, os_error("mlockall(MCL_CURRENT|MCL_FUTURE)", errno))?;
        }
    }
    if cfg.prefault_stack > 0 {
        prefault_stack(cfg.prefault_stack);
        applied.stack_prefaulted = cfg.prefault_stack;
    }
    if let Some(prio) = cfg.priority {
        match set_fifo(prio) {
            Ok(()) => applied.fifo_priority = Some(prio),
            Err(m) => fail(&mut applied, format!("{m} (SCHED_OTHER is used)"))?,
        }
    }
    Ok(applied)
}

/// The CPUs the calling thread may run on now (its affinity mask); None if it cannot be read.
pub fn allowed_cores() -> Option<Vec<usize>> {
    // SAFETY: cpu_set_t is plain data; pid 0 is the calling thread; CPU_ISSET stays in range.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        if libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
            return None;
        }
        Some((0..libc::CPU_SETSIZE as usize).filter(|&c| libc::CPU_ISSET(c, &set)).collect())
    }
}

/// `0-2,5`: a CPU list as the kernel and systemd write it.
fn cpu_list(cores: &[usize]) -> String {
    let mut out = Vec::new();
    let mut i = 0;
    while i < cores.len() {
        let mut j = i;
        while j + 1 < cores.len() && cores[j + 1] == cores[j] + 1 {
            j += 1;
        }
        out.push(if j > i { format!("{}-{}", cores[i], cores[j]) } else { cores[i].to_string() });
        i = j + 1;
    }
    out.join(",")
}

/// Pins the calling thread to `core`.
pub fn pin_to_core(core: usize) -> Result<(), String> {
    if core >= libc::CPU_SETSIZE as usize {
        return Err(format!("pin to core {core}: beyond CPU_SETSIZE"));
    }
    // SAFETY: cpu_set_t is plain data; CPU_SET is in range; pid 0 is the calling thread.
    let r = unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_ZERO(&mut set);
        libc::CPU_SET(core, &mut set);
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
    };
    if r == 0 {
        Ok(())
    } else {
        let errno = std::io::Error::last_os_error().raw_os_error().unwrap_or(0);
        Err(os_error(&format!("sched_setaffinity(core {core})"), errno))
    }
}

/// Puts the calling thread into SCHED_FIFO at `priority`.
pub fn set_fifo(priority: i32) -> Result<(), String> {
    // SAFETY: plain syscalls on the calling thread.
    unsafe {
        let (lo, hi) = (libc::sched_get_priority_min(libc::SCHED_FIFO), libc::sched_get_priority_max(libc::SCHED_FIFO));
        if priority < lo || priority > hi {
            return Err(format!("SCHED_FIFO priority {priority} outside {lo}..={hi}"));
        }
        let param = libc::sched_param { sched_priority: priority };
        let r = libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param);
        if r == 0 { Ok(()) } else { Err(os_error(&format!("SCHED_FIFO priority {priority}"), r)) }
    }
}

/// A held PM QoS request on `/dev/cpu_dma_latency`: while it is open the CPUs stay out of deep
/// idle states whose exit latency exceeds the requested value (cyclictest does the same).
/// Dropping it ends the request.
#[derive(Debug)]
pub struct CpuDmaLatency {
    _file: std::fs::File,
}

impl CpuDmaLatency {
    /// Requests at most `us` microseconds of wake-up latency from idle states (0: stay shallow).
    pub fn request(us: u32) -> std::io::Result<Self> {
        use std::io::Write;
        let mut f = std::fs::OpenOptions::new().write(true).open("/dev/cpu_dma_latency")?;
        f.write_all(&us.to_ne_bytes())?;
        Ok(Self { _file: f })
    }
}

/// Scheduling policy and priority of the calling thread (`libc::SCHED_*`, priority).
pub fn current_policy() -> (i32, i32) {
    let mut policy = 0;
    let mut param = libc::sched_param { sched_priority: 0 };
    // SAFETY: valid out-pointers, calling thread.
    unsafe { libc::pthread_getschedparam(libc::pthread_self(), &mut policy, &mut param) };
    (policy, param.sched_priority)
}

/// The CPU the calling thread runs on right now.
pub fn current_cpu() -> Option<usize> {
    // SAFETY: plain call.
    let c = unsafe { libc::sched_getcpu() };
    usize::try_from(c).ok()
}

const PREFAULT_CHUNK: usize = 4096;

/// Touches `bytes` of stack below the current frame, one page per recursion level.
#[inline(never)]
fn prefault_stack(bytes: usize) {
    let mut page = [0u8; PREFAULT_CHUNK];
    // Volatile writes: the page must really be touched.
    for i in (0..PREFAULT_CHUNK).step_by(64) {
        // SAFETY: in bounds of a local array.
        unsafe { std::ptr::write_volatile(page.as_mut_ptr().add(i), 1) };
    }
    if bytes > PREFAULT_CHUNK {
        prefault_stack(bytes - PREFAULT_CHUNK);
    }
    std::hint::black_box(&page);
}

fn run_loop<F>(
    period_ns: u64,
    stop: &AtomicBool,
    stats: &LoopStats,
    doorbell: Option<&Doorbell>,
    mut step: F,
) -> LoopExit
where
    F: FnMut(TickContext) -> LoopControl,
{
    /// Clears `running` when the loop ends, also when the step panics.
    struct Running<'a>(&'a AtomicBool);
    impl Drop for Running<'_> {
        fn drop(&mut self) {
            self.0.store(false, Ordering::Release);
        }
    }
    stats.running.store(true, Ordering::Release);
    let _running = Running(&stats.running);
    let mut pacer = Pacer::new(monotonic_ns(), period_ns);
    let mut tick_index = 0u64;
    let mut missed = 0u64;
    let mut stopped_by_step = false;
    let mut resting = false;
    while !stop.load(Ordering::Acquire) {
        let woken = match doorbell {
            Some(bell) if resting => {
                let w = bell.wait_until(pacer.deadline()) == Wake::Rung;
                bell.disarm();
                w
            }
            _ => {
                sleep_until_ns(pacer.deadline());
                false
            }
        };
        let now_ns = monotonic_ns();
        if woken {
            pacer.realign(now_ns);
            stats.woken.store(stats.woken.load(Ordering::Relaxed) + 1, Ordering::Relaxed);
        } else {
            stats.lateness.record(now_ns.saturating_sub(pacer.deadline()));
        }
        let deadline_ns = pacer.deadline();
        let control = step(TickContext { now_ns, deadline_ns, tick_index, missed, period_ns: pacer.period(), woken });
        let end_ns = monotonic_ns();
        stats.compute.record(end_ns.saturating_sub(now_ns));
        stats
            .compute_total_ns
            .store(stats.compute_total_ns.load(Ordering::Relaxed) + end_ns.saturating_sub(now_ns), Ordering::Relaxed);
        stats.ticks.store(tick_index + 1, Ordering::Relaxed);
        stats.last_tick_end_ns.store(end_ns, Ordering::Release);
        tick_index += 1;
        missed = pacer.advance(end_ns);
        if missed > 0 {
            stats.overruns.store(stats.overruns.load(Ordering::Relaxed) + 1, Ordering::Relaxed);
            stats.missed.store(stats.missed.load(Ordering::Relaxed) + missed, Ordering::Relaxed);
        }
        resting = false;
        match control {
            LoopControl::Stop => {
                stopped_by_step = true;
                break;
            }
            LoopControl::Shift(d) => pacer.shift(d),
            LoopControl::Rest(n) => {
                if n > 1 && missed == 0 {
                    pacer.skip(u64::from(n) - 1);
                    stats.rest_sleeps.store(stats.rest_sleeps.load(Ordering::Relaxed) + 1, Ordering::Relaxed);
                }
                resting = true;
            }
            LoopControl::Watch(d) => {
                pacer.shift(d);
                resting = true;
            }
            LoopControl::Continue => {}
        }
        if !resting {
            if let Some(bell) = doorbell {
                // The step may have armed the bell and then found work: nothing waits on it.
                bell.disarm();
            }
        }
    }
    LoopExit { ticks: tick_index, stopped_by_step }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpu_lists_read_as_the_kernel_writes_them() {
        assert_eq!(cpu_list(&[0, 1, 2, 5, 7, 8]), "0-2,5,7-8");
        assert_eq!(cpu_list(&[3]), "3");
        assert_eq!(cpu_list(&[]), "");
    }

    #[test]
    fn applied_reads_as_one_log_line() {
        let full = RtApplied {
            core: Some(1),
            fifo_priority: Some(80),
            memory_locked: true,
            stack_prefaulted: 512 << 10,
            warnings: vec![],
        };
        assert_eq!(full.to_string(), "core 1, SCHED_FIFO 80, memory locked, 512 KiB of stack pre-faulted");
        assert_eq!(RtApplied::default().to_string(), "not pinned, SCHED_OTHER");
    }

    #[test]
    fn pacer_shift_moves_the_phase_by_at_most_a_quarter_period() {
        let mut p = Pacer::new(0, 2_000);
        p.shift(300);
        assert_eq!(p.deadline(), 2_300);
        p.shift(-10_000);
        assert_eq!(p.deadline(), 1_800);
        assert_eq!(p.advance(1_900), 0);
        assert_eq!(p.deadline(), 3_800, "the period is unchanged");
    }

    #[test]
    fn pacer_in_time_advances_one_period() {
        let mut p = Pacer::new(1_000, 2_000);
        assert_eq!(p.deadline(), 3_000);
        assert_eq!(p.advance(3_500), 0);
        assert_eq!(p.deadline(), 5_000);
        // Ending exactly on the next deadline is still in time.
        assert_eq!(p.advance(7_000), 0);
        assert_eq!(p.deadline(), 7_000);
    }

    #[test]
    fn pacer_skips_ahead_over_passed_deadlines() {
        let mut p = Pacer::new(0, 2_000);
        // Tick for 2_000 ends at 7_500: 4_000 and 6_000 passed; next is 8_000.
        assert_eq!(p.advance(7_500), 2);
        assert_eq!(p.deadline(), 8_000);
        // Just past the next deadline: one skipped.
        assert_eq!(p.advance(10_001), 1);
        assert_eq!(p.deadline(), 12_000);
        // A long stall (steal time): 1 s late.
        assert_eq!(p.advance(1_012_000), 500);
        assert_eq!(p.deadline(), 1_014_000);
        // Deadlines stay on the grid of the start.
        assert_eq!(p.deadline() % 2_000, 0);
    }

    #[test]
    fn pacer_rest_and_wake_keep_the_grid() {
        let mut p = Pacer::new(0, 2_000);
        assert_eq!(p.advance(2_100), 0);
        p.skip(9); // resting: ten periods from the tick at 2_000
        assert_eq!(p.deadline(), 22_000);
        // Woken at 9_300: the woken tick counts as the grid point 8_000, the next one is 10_000.
        p.realign(9_300);
        assert_eq!(p.deadline(), 8_000);
        assert_eq!(p.advance(9_350), 0);
        assert_eq!(p.deadline(), 10_000);
        // Woken exactly on a grid point.
        p.skip(5);
        p.realign(14_000);
        assert_eq!(p.deadline(), 14_000);
        // Not early: nothing moves.
        p.realign(15_000);
        assert_eq!(p.deadline(), 14_000);
    }

    /// Watching (event mode), a ring 10 us before a grid point wakes a 40 us tick: it ends 30 us
    /// after that grid point, in whose place it ran. Nothing was late: no overrun, no missed
    /// deadline (the supervisor faults on a burst of overruns).
    #[test]
    fn pacer_a_woken_tick_that_ends_after_the_grid_point_it_ran_in_place_of_is_in_time() {
        let mut p = Pacer::new(0, 2_000_000);
        assert_eq!(p.deadline(), 2_000_000);
        p.realign(1_990_000);
        assert_eq!(p.deadline(), 0);
        assert_eq!(p.advance(2_030_000), 0, "a woken tick that ends just after the next grid point");
        assert_eq!(p.deadline(), 4_000_000);
        // The credit is for one tick only: the next one, ending past its following grid point,
        // is an overrun again.
        assert_eq!(p.advance(6_000_001), 1);
        assert_eq!(p.deadline(), 8_000_000);
        // A woken tick longer than a period: the grid point after the one it ran in place of
        // passed while it ran.
        p.skip(3);
        p.realign(9_990_000);
        assert_eq!(p.deadline(), 8_000_000);
        assert_eq!(p.advance(12_100_000), 1);
        assert_eq!(p.deadline(), 14_000_000);
        // Woken exactly on a grid point: that is the tick's own deadline, as for a timer wake.
        p.skip(5);
        p.realign(20_000_000);
        assert_eq!(p.deadline(), 20_000_000);
        assert_eq!(p.advance(22_000_001), 1);
        assert_eq!(p.deadline(), 24_000_000);
    }

    #[test]
    fn invalid_config_is_refused() {
        let stats = Arc::new(LoopStats::new());
        let cfg = RtConfig { period_ns: 0, ..RtConfig::default() };
        assert!(matches!(spawn(cfg, stats.clone(), |_| LoopControl::Stop), Err(RtError::InvalidConfig(_))));
        let cfg = RtConfig { stack_size: 64 << 10, ..RtConfig::default() };
        assert!(matches!(spawn(cfg, stats, |_| LoopControl::Stop), Err(RtError::InvalidConfig(_))));
    }

    #[test]
    fn from_runtime_section() {
        let rt = RuntimeParams { period_us: 1000, core: Some(1), rt_priority: 70, ..RuntimeParams::default() };
        let c = RtConfig::from_runtime(&rt, true);
        assert_eq!((c.period_ns, c.core, c.priority, c.require_rt), (1_000_000, Some(1), Some(70), true));
    }
}
