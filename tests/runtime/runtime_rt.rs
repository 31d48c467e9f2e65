//! The control thread: tick counts, monotonic absolute deadlines, skip-ahead on overruns, pinning,
//! SCHED_FIFO and its fall-back. Assertions are on counts and deadlines, never on speed.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use skind::runtime::rt::{self, LoopControl, LoopStats, RtConfig, RtError, TickContext};

const PERIOD: u64 = 2_000_000;

fn cfg() -> RtConfig {
    // No FIFO and no memory lock by default: tests share a small machine.
    RtConfig { period_ns: PERIOD, priority: None, lock_memory: false, ..RtConfig::default() }
}

/// Runs `n` ticks, collecting every context (into a preallocated Vec) and the step's end time.
fn run(
    cfg: RtConfig,
    n: usize,
    mut on_tick: impl FnMut(&TickContext) + Send + 'static,
) -> (Vec<(TickContext, u64)>, Arc<LoopStats>) {
    let stats = Arc::new(LoopStats::new());
    let log = Arc::new(Mutex::new(Vec::with_capacity(n)));
    let thread_log = log.clone();
    let mut local = Vec::with_capacity(n);
    let t = rt::spawn(cfg, stats.clone(), move |ctx| {
        on_tick(&ctx);
        local.push((ctx, rt::monotonic_ns()));
        if local.len() == n {
            *thread_log.lock().unwrap() = std::mem::take(&mut local);
            LoopControl::Stop
        } else {
            LoopControl::Continue
        }
    })
    .unwrap();
    let exit = t.join().unwrap();
    assert!(exit.stopped_by_step);
    assert_eq!(exit.ticks, n as u64);
    let v = std::mem::take(&mut *log.lock().unwrap());
    (v, stats)
}

/// Invariants every run must satisfy, whatever the machine's noise.
fn check_grid(ticks: &[(TickContext, u64)], stats: &LoopStats) {
    let first = ticks[0].0.deadline_ns;
    let mut missed_total = 0;
    for (k, (c, end)) in ticks.iter().enumerate() {
        assert_eq!(c.tick_index, k as u64);
        assert_eq!(c.period_ns, PERIOD);
        assert!(c.now_ns >= c.deadline_ns, "woke before the deadline (absolute sleep)");
        assert!(*end >= c.now_ns);
        missed_total += c.missed;
        // Deadlines sit on the grid of the first one: start + (k + skipped) * period.
        assert_eq!(c.deadline_ns, first + (k as u64 + missed_total) * PERIOD, "tick {k}");
        if k > 0 {
            let (prev, prev_end) = &ticks[k - 1];
            assert!(c.deadline_ns > prev.deadline_ns, "deadlines strictly increase");
            assert_eq!(c.deadline_ns - prev.deadline_ns, (1 + c.missed) * PERIOD);
            if c.missed > 0 {
                // Skip-ahead: the new deadline is the first one after the late tick ended.
                // Skip-ahead, no burst: no deadline at or before the late tick's end is run.
                // (That exactly the first future deadline is chosen is the Pacer unit test's job:
                // `prev_end` is read inside the step, before the loop's own end time.)
                assert!(c.deadline_ns > *prev_end, "tick {k}: a passed deadline was run (burst)");
            } else {
                assert!(*prev_end <= c.deadline_ns);
            }
        }
    }
    // The last tick's skips (if any) are counted but not seen by a following tick.
    assert!(stats.missed() >= missed_total);
    assert_eq!(stats.ticks(), ticks.len() as u64);
    assert_eq!(stats.lateness.count(), ticks.len() as u64);
    assert_eq!(stats.compute.count(), ticks.len() as u64);
    let overrun_ticks = ticks.iter().filter(|(c, _)| c.missed > 0).count() as u64;
    assert!(stats.overruns() >= overrun_ticks && stats.overruns() <= overrun_ticks + 1);
}

#[test]
fn five_hundred_ticks_on_absolute_deadlines() {
    let (ticks, stats) = run(cfg(), 500, |_| {});
    assert_eq!(ticks.len(), 500);
    check_grid(&ticks, &stats);
    let s = stats.snapshot();
    assert_eq!(s.ticks, 500);
    assert!(!s.running);
    assert_eq!(s.lateness.count, 500);
    assert!(s.lateness.max_ns >= s.lateness.p99_ns && s.lateness.p99_ns >= s.lateness.p50_ns);
    eprintln!("lateness {:?}", s.lateness);
}

#[test]
fn forced_overrun_skips_ahead_and_is_counted() {
    // Tick 10 sleeps 5 ms (2.5 periods): the deadlines at +2 ms and +4 ms have passed when it
    // ends, so at least two are skipped and tick 11 waits for a deadline in the future.
    let (ticks, stats) = run(cfg(), 30, |c| {
        if c.tick_index == 10 {
            std::thread::sleep(Duration::from_millis(5));
        }
    });
    check_grid(&ticks, &stats);
    let (after, _) = ticks[11];
    let (_, end10) = ticks[10];
    assert!(after.missed >= 2, "missed {}", after.missed);
    assert!(after.deadline_ns > end10);
    assert!(stats.overruns() >= 1);
    assert!(stats.missed() >= 2);
    assert!(stats.compute.max() >= 5_000_000);
}

#[test]
fn pinned_fifo_locked_thread() {
    let c = RtConfig { core: Some(0), priority: Some(10), lock_memory: true, ..cfg() };
    let seen = Arc::new(Mutex::new(None));
    let s2 = seen.clone();
    let stats = Arc::new(LoopStats::new());
    let t = rt::spawn(c, stats, move |ctx| {
        if ctx.tick_index == 3 {
            *s2.lock().unwrap() = Some((rt::current_cpu(), rt::current_policy()));
            return LoopControl::Stop;
        }
        LoopControl::Continue
    })
    .unwrap();
    let applied = t.applied().clone();
    t.join().unwrap();
    if applied.memory_locked {
        // mlockall is process-wide: undo it, so that the binary's other tests run unlocked.
        // SAFETY: plain syscall.
        unsafe { libc::munlockall() };
    }
    // Root on Linux may do all of it; elsewhere the fall-back must be reported as warnings.
    let (cpu, (policy, prio)) = seen.lock().unwrap().unwrap();
    if applied.core == Some(0) {
        assert_eq!(cpu, Some(0), "pinned thread ran elsewhere");
    }
    if applied.fifo_priority == Some(10) {
        assert_eq!((policy, prio), (libc::SCHED_FIFO, 10));
    } else {
        assert_eq!(policy, libc::SCHED_OTHER);
        assert!(!applied.warnings.is_empty());
    }
    if applied.core.is_none() || applied.fifo_priority.is_none() || !applied.memory_locked {
        assert!(!applied.warnings.is_empty(), "a fall-back without a warning: {applied:?}");
    }
    assert_eq!(applied.stack_prefaulted, RtConfig::default().prefault_stack);
    eprintln!("applied: {applied:?}");
}

/// A thread given only core 0 (as by systemd's CPUAffinity=0) that is configured for core 1:
/// the pin succeeds (the inherited mask does not bind it) and the warning says so.
#[test]
fn a_pin_outside_the_given_cpus_is_warned_about() {
    if !rt::allowed_cores().is_some_and(|c| c.contains(&0) && c.contains(&1)) {
        eprintln!("needs cores 0 and 1: not checked here");
        return;
    }
    let applied = std::thread::spawn(|| {
        rt::pin_to_core(0).unwrap();
        rt::prepare_current_thread(&RtConfig { core: Some(1), priority: None, lock_memory: false, ..cfg() }).unwrap()
    })
    .join()
    .unwrap();
    assert_eq!(applied.core, Some(1));
    assert_eq!(applied.warnings.len(), 1, "{:?}", applied.warnings);
    assert!(
        applied.warnings[0].contains("core 1 lies outside the CPUs this process was given (0)"),
        "{:?}",
        applied.warnings
    );
    // Inside the mask: no warning.
    let inside = std::thread::spawn(|| {
        rt::prepare_current_thread(&RtConfig { core: Some(1), priority: None, lock_memory: false, ..cfg() }).unwrap()
    })
    .join()
    .unwrap();
    assert!(inside.warnings.is_empty(), "{:?}", inside.warnings);
}

#[test]
fn failed_rt_step_falls_back_or_refuses() {
    // Priority 150 is refused by every kernel (SCHED_FIFO is 1..=99) and core 100000 exists
    // nowhere: a deterministic way to make the real-time steps fail, even as root.
    let bad = RtConfig { priority: Some(150), core: Some(100_000), ..cfg() };
    let stats = Arc::new(LoopStats::new());
    let t = rt::spawn(bad.clone(), stats.clone(), |_| LoopControl::Stop).unwrap();
    let a = t.applied().clone();
    assert_eq!((a.core, a.fifo_priority), (None, None));
    assert_eq!(a.warnings.len(), 2, "{:?}", a.warnings);
    assert!(a.warnings[0].contains("core 100000"));
    assert!(a.warnings[1].contains("SCHED_OTHER"));
    assert_eq!(t.join().unwrap().ticks, 1);

    let strict = RtConfig { require_rt: true, core: None, ..bad };
    match rt::spawn(strict, stats, |_| panic!("must not run")) {
        Err(RtError::Refused(m)) => assert!(m.contains("priority 150"), "{m}"),
        Err(e) => panic!("wrong error {e}"),
        Ok(_) => panic!("require_rt accepted a failed SCHED_FIFO"),
    }
}

#[test]
fn stop_request_ends_the_loop() {
    let stats = Arc::new(LoopStats::new());
    let t = rt::spawn(cfg(), stats.clone(), |_| LoopControl::Continue).unwrap();
    while stats.ticks() < 5 {
        std::thread::sleep(Duration::from_millis(1));
    }
    assert!(stats.running());
    // Healthy: running, and the newest tick is not older than the allowed age.
    assert!(stats.is_healthy(stats.last_tick_end_ns(), 0));
    assert!(!stats.is_healthy(stats.last_tick_end_ns() + 2_000_000_000, 1_000_000_000), "stale loop");
    t.request_stop();
    let exit = t.join().unwrap();
    assert!(!exit.stopped_by_step);
    assert!(exit.ticks >= 5);
    assert!(!stats.running());
    assert!(stats.last_tick_end_ns() > 0);
    assert!(!stats.is_healthy(stats.last_tick_end_ns(), 1_000_000_000), "a stopped loop is not healthy");
}

#[test]
fn panic_in_step_ends_the_thread_and_clears_running() {
    let stats = Arc::new(LoopStats::new());
    let t = rt::spawn(cfg(), stats.clone(), |c| {
        if c.tick_index == 3 {
            panic!("step failed on purpose");
        }
        LoopControl::Continue
    })
    .unwrap();
    let r = t.join();
    assert!(r.is_err(), "the panic reaches join()");
    assert_eq!(stats.ticks(), 3);
    assert!(!stats.running());
    assert!(!stats.is_healthy(stats.last_tick_end_ns(), u64::MAX));
}

/// Resting: a step that answers `Rest(10)` sleeps ten periods on the same grid; a doorbell ring
/// cuts the rest short and the woken tick runs at once, after which the loop is back on the grid.
#[test]
fn rest_sleeps_on_the_grid_and_a_ring_wakes_it_early() {
    use skind::runtime::doorbell::Doorbell;
    let stats = Arc::new(LoopStats::new());
    let bell = Arc::new(Doorbell::new());
    let log = Arc::new(Mutex::new(Vec::with_capacity(8)));
    let (thread_log, thread_bell) = (log.clone(), bell.clone());
    let mut local: Vec<TickContext> = Vec::with_capacity(8);
    let t = rt::spawn_with_doorbell(cfg(), stats.clone(), Some(bell.clone()), move |ctx| {
        local.push(ctx);
        match local.len() {
            // Ticks 1 and 2 rest (the second is cut short by the ring below).
            1 | 2 => {
                thread_bell.arm();
                LoopControl::Rest(10)
            }
            3 => LoopControl::Continue,
            _ => {
                *thread_log.lock().unwrap() = std::mem::take(&mut local);
                LoopControl::Stop
            }
        }
    })
    .unwrap();
    // The first rest ends on its deadline (about 20 ms); ring well inside the second one.
    while stats.ticks() < 2 {
        std::thread::sleep(Duration::from_millis(1));
    }
    std::thread::sleep(Duration::from_millis(5));
    bell.ring();
    t.join().unwrap();
    let ticks = std::mem::take(&mut *log.lock().unwrap());
    assert_eq!(ticks.len(), 4);
    let grid = |c: &TickContext| (c.deadline_ns - ticks[0].deadline_ns) % PERIOD;
    assert!(ticks.iter().all(|c| grid(c) == 0), "every deadline on the grid");
    assert_eq!(ticks[1].deadline_ns - ticks[0].deadline_ns, 10 * PERIOD, "a rest of ten periods");
    assert!(!ticks[1].woken);
    assert!(ticks[2].woken, "the ring woke the loop");
    let rest_deadline = ticks[1].deadline_ns + 10 * PERIOD;
    assert!(ticks[2].now_ns < rest_deadline, "woken before the rest deadline");
    assert!(ticks[2].now_ns >= ticks[2].deadline_ns && ticks[2].now_ns - ticks[2].deadline_ns < PERIOD);
    // Back on the grid: the next grid point after the woken tick (one more if the woken tick,
    // started between two grid points, ended after the one it ran in place of).
    let after = (ticks[3].deadline_ns - ticks[2].deadline_ns) / PERIOD - ticks[3].missed;
    assert!(after == 1 || after == 2, "back on the grid: {after} periods after the woken tick");
    assert_eq!(stats.woken(), 1);
    assert_eq!(stats.rest_sleeps(), 2);
}

/// A stop request does not wait for the end of a long rest: it rings the loop's doorbell.
#[test]
fn a_stop_request_ends_a_long_rest_at_once() {
    use skind::runtime::doorbell::Doorbell;
    let stats = Arc::new(LoopStats::new());
    let bell = Arc::new(Doorbell::new());
    let step_bell = bell.clone();
    let t = rt::spawn_with_doorbell(cfg(), stats.clone(), Some(bell), move |_| {
        step_bell.arm();
        LoopControl::Rest(5_000) // 10 s
    })
    .unwrap();
    while stats.ticks() < 1 {
        std::thread::sleep(Duration::from_millis(1));
    }
    std::thread::sleep(Duration::from_millis(20));
    let asked = std::time::Instant::now();
    t.request_stop();
    let exit = t.join().unwrap();
    assert!(!exit.stopped_by_step);
    assert!(asked.elapsed() < Duration::from_secs(2), "the loop slept on for {:?}", asked.elapsed());
}

/// Watching (event mode): a frame that arrives just before a grid point rings the doorbell, and
/// the woken tick ends just after that grid point, in whose place it ran. Nothing was late: no
/// overrun and no missed deadline (overruns feed the supervisor's OverrunBurst fault: a hand
/// hovering over proximity skin must not fault the arm).
#[test]
fn a_woken_tick_that_ends_after_the_grid_point_it_ran_in_place_of_is_not_an_overrun() {
    use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

    use skind::runtime::doorbell::Doorbell;
    const TICKS: usize = 100;
    const WORK: u64 = 500_000;
    const RING_BEFORE: u64 = 300_000;
    let stats = Arc::new(LoopStats::new());
    let bell = Arc::new(Doorbell::new());
    // The grid point the loop waits for next, published by each tick for the ringer.
    let next_grid = Arc::new(AtomicU64::new(0));
    let log = Arc::new(Mutex::new(Vec::with_capacity(TICKS)));
    let (step_bell, step_grid, step_log) = (bell.clone(), next_grid.clone(), log.clone());
    let mut local: Vec<(TickContext, u64)> = Vec::with_capacity(TICKS);
    let t = rt::spawn_with_doorbell(cfg(), stats.clone(), Some(bell.clone()), move |ctx| {
        let end = ctx.now_ns + WORK;
        // The first grid point after this tick's end: the next deadline of a tick in time.
        step_grid
            .store(ctx.deadline_ns + ((end - ctx.deadline_ns) / ctx.period_ns + 1) * ctx.period_ns, Ordering::Release);
        while rt::monotonic_ns() < end {}
        local.push((ctx, rt::monotonic_ns()));
        if local.len() == TICKS {
            *step_log.lock().unwrap() = std::mem::take(&mut local);
            return LoopControl::Stop;
        }
        step_bell.arm();
        LoopControl::Watch(0)
    })
    .unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let ringer = {
        let (stop, bell) = (stop.clone(), bell.clone());
        std::thread::spawn(move || {
            let mut rung = 0;
            while !stop.load(Ordering::Relaxed) {
                let g = next_grid.load(Ordering::Acquire);
                if g == 0 || g == rung {
                    std::thread::sleep(Duration::from_micros(50));
                    continue;
                }
                rung = g;
                rt::sleep_until_ns(g - RING_BEFORE);
                bell.ring();
            }
        })
    };
    t.join().unwrap();
    stop.store(true, Ordering::Relaxed);
    ringer.join().unwrap();
    let ticks = std::mem::take(&mut *log.lock().unwrap());
    assert_eq!(ticks.len(), TICKS);
    // Woken between two grid points and ended after the next one, within a period of it.
    let straddling = ticks
        .iter()
        .filter(|(c, end)| {
            c.woken && c.now_ns > c.deadline_ns && *end > c.deadline_ns + PERIOD && *end <= c.deadline_ns + 2 * PERIOD
        })
        .count() as u64;
    let (overruns, missed) = (stats.overruns(), stats.missed());
    println!(
        "{TICKS} ticks, {} woken, {straddling} ended after the grid point they ran in place of; overruns {overruns}, missed {missed}",
        stats.woken()
    );
    // The ringer may be late on a loaded machine (the loop then wakes on its timer); most rings
    // come in time.
    assert!(straddling >= 10, "only {straddling} woken ticks straddled a grid point");
    // None of those is an overrun; a few real ones (a busy machine preempting the 500 us tick
    // for more than a period) may come on top.
    assert!(overruns * 4 <= straddling, "{overruns} overruns, {missed} missed for {straddling} woken ticks in time");
}
