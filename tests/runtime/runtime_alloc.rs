//! Proof that a control tick allocates nothing: the runtime's real-time pieces (slot, queue,
//! histogram, supervisor, ramp, counters, sequence tracker) used from the real control loop, with
//! a counting global allocator watching the control thread.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use skind::pipeline::Recovery;
use skind::pipeline::accept::counters::BoxCounters;
use skind::pipeline::accept::sequence::SeqTracker;
use skind::pipeline::supervisor::{Inputs, Ramp, Supervisor, SupervisorConfig, SupervisorState};
use skind::runtime::histogram::LatencyHistogram;
use skind::runtime::queue::record_queue;
use skind::runtime::rt::{self, LoopControl, LoopStats, RtConfig};
use skind::runtime::slot::slot;
use skind::skin::SkinMode;

use crate::support::alloc_guard::{self, AllocCounts};

#[derive(Clone, Copy)]
struct Record {
    cell: u16,
    value: [f64; 4],
}

#[derive(Clone, Copy)]
struct RobotState {
    q: [f64; 6],
}

#[test]
fn counting_allocator_is_installed_and_catches_allocations() {
    assert!(alloc_guard::is_installed());
    let (v, c) = alloc_guard::count_allocations(|| vec![1u8; 100]);
    assert_eq!(v.len(), 100);
    assert_eq!((c.allocs, c.bytes), (1, 100));
    let (_, c) = alloc_guard::count_allocations(|| drop(v));
    assert_eq!(c.deallocs, 1);
    let caught = std::panic::catch_unwind(|| alloc_guard::assert_no_alloc(|| String::from("x")));
    assert!(caught.is_err(), "assert_no_alloc must catch an allocation");
    let h = LatencyHistogram::new();
    alloc_guard::assert_no_alloc(|| {
        for v in 0..10_000u64 {
            h.record(v * 977);
        }
    });
}

#[test]
fn control_tick_allocates_nothing() {
    const TICKS: u64 = 300;
    const MS: u64 = 1_000_000;
    let (mut producer, mut consumer) = record_queue::<Record>(1024);
    let (mut robot_w, mut robot_r) = slot::<RobotState>();
    let (mut cmd_w, mut cmd_r) = slot::<[f64; 6]>();
    let counters = Arc::new(BoxCounters::new());
    let ingress_counters = counters.clone();
    let sup_cfg = SupervisorConfig {
        skin_silence_ns: 100 * MS,
        heartbeat_timeout_ns: 500 * MS,
        stale_robot_ns: 50 * MS,
        rest_stale_slack_ns: 25 * MS,
        gap_storm_limit: 50,
        gap_storm_window_ns: 1000 * MS,
        overrun_burst_limit: 1_000_000,
        overrun_burst_window_ns: 1000 * MS,
        recovery: Recovery::Auto,
        recovery_settle_ns: 100 * MS,
    };
    let stats = Arc::new(LoopStats::new());
    let tick_stats = stats.clone();
    let baseline = Arc::new(std::sync::Mutex::new(None::<AllocCounts>));
    let result = Arc::new(std::sync::Mutex::new(None::<AllocCounts>));
    let (b2, r2) = (baseline.clone(), result.clone());
    let last_frame = Arc::new(AtomicU64::new(0));
    let lf = last_frame.clone();

    // Ingress and RTDE stand-ins feed the queue and the robot-state slot from other threads.
    let feeder = std::thread::spawn(move || {
        let mut seq = SeqTracker::new();
        for k in 0..20_000u32 {
            ingress_counters.count_seq(seq.observe(k));
            if !producer.push(Record { cell: (k % 253) as u16, value: [f64::from(k); 4] }) {
                BoxCounters::add(&ingress_counters.queue_drops, 1);
            }
            lf.store(rt::monotonic_ns(), Ordering::Relaxed);
            robot_w.write(RobotState { q: [f64::from(k) * 1e-4; 6] }, rt::monotonic_ns());
            if k % 64 == 0 {
                std::thread::sleep(std::time::Duration::from_micros(200));
            }
        }
    });

    let mut sup = Supervisor::new(sup_cfg);
    let mut ramp = Ramp::new(3.0);
    let queue_counters = consumer.counters();
    let cfg = RtConfig { period_ns: 2 * MS, priority: None, lock_memory: false, ..RtConfig::default() };
    let t = rt::spawn(cfg, stats.clone(), move |ctx| {
        // Everything set up before the first tick is "construction"; the baseline is taken at
        // tick 5 (after every lazy first-use path ran) and compared at the last tick.
        if ctx.tick_index == 5 {
            *b2.lock().unwrap() = Some(alloc_guard::thread_counts());
        }
        let mut sum = [0.0f64; 4];
        consumer.drain(512, |r| {
            for (s, v) in sum.iter_mut().zip(r.value) {
                *s += v * f64::from(r.cell);
            }
        });
        let robot = robot_r.read();
        let mut i = Inputs::healthy(ctx.now_ns, SkinMode::Data);
        i.robot_state_ns = robot.ok().map(|s| s.stamp_ns);
        i.last_skin_frame_ns = Some(last_frame.load(Ordering::Relaxed));
        i.overruns = tick_stats.overruns();
        i.non_finite = sum.iter().any(|v| !v.is_finite());
        if sup.state() == SupervisorState::Starting {
            let _ = sup.begin_connecting(ctx.now_ns, 0, 0);
        }
        if let Some(t) = sup.step(&i) {
            if t.entered_fault().is_some() {
                ramp.start(robot.map(|s| s.value.q).unwrap_or([0.0; 6]));
            }
        }
        let _ = sup.activate(ctx.now_ns);
        let cmd = if sup.may_command() { robot.map(|s| s.value.q).unwrap_or([0.0; 6]) } else { ramp.step(0.002) };
        cmd_w.write(cmd, ctx.now_ns);
        if ctx.tick_index + 1 == TICKS {
            let now = alloc_guard::thread_counts();
            *r2.lock().unwrap() = Some(now);
            return LoopControl::Stop;
        }
        LoopControl::Continue
    })
    .unwrap();
    t.join().unwrap();
    feeder.join().unwrap();
    let before = baseline.lock().unwrap().expect("baseline taken");
    let after = result.lock().unwrap().expect("result taken");
    let diff = after.since(&before);
    // The two Mutex locks that carry the readings out are uncontended futex operations and do
    // not allocate; anything counted here came from the tick.
    assert!(diff.is_zero(), "ticks 5..{TICKS} allocated: {diff:?}");
    assert_eq!(stats.ticks(), TICKS);
    assert!(queue_counters.popped() > 0, "the ticks drained records");
    let k = counters.snapshot(1);
    assert_eq!(k.queue_drops, queue_counters.dropped());
    assert_eq!(k.sequence_gaps, 0);
    assert_eq!(cmd_r.read().unwrap().version, TICKS, "one command per tick");
}
