//! Measures the control loop's wake-up lateness: runs `skind::runtime::rt` with an empty step for
//! a given time and prints p50/p99/p99.9/max (and the tick compute time) as one JSON line.
//!
//! `cargo run --release --example runtime_latency -- --seconds 60 --period-us 2000 --core 1 --priority 80`
//!
//! See docs/bench/runtime.md for the comparison with cyclictest.
//!
//! It also prints what the bare loop costs: the control thread's own CPU time (all of it, user
//! and kernel, `CLOCK_THREAD_CPUTIME_ID`) from its 250th tick to its last, as a percentage of one
//! core and per tick. With the empty step that is the price of waking 1/period times a second on
//! this machine, the floor under any 500 Hz loop (docs/bench/daemon.md, "The 500 Hz floor").

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use skind::runtime::rt::{self, LoopControl, LoopStats, RtConfig};

fn arg<T: std::str::FromStr>(args: &[String], name: &str, default: T) -> T {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .map(|v| v.parse().unwrap_or_else(|_| panic!("bad value for {name}: {v}")))
        .unwrap_or(default)
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let seconds: f64 = arg(&args, "--seconds", 10.0);
    let period_us: u64 = arg(&args, "--period-us", 2000);
    let core: i64 = arg(&args, "--core", -1);
    let priority: i32 = arg(&args, "--priority", 80);
    let label: String = arg(&args, "--label", "skind".to_string());
    let require_rt = args.iter().any(|a| a == "--require-rt");

    let cfg = RtConfig {
        period_ns: period_us * 1000,
        core: usize::try_from(core).ok(),
        priority: (priority > 0).then_some(priority),
        require_rt,
        ..RtConfig::default()
    };
    // Same PM QoS request as cyclictest makes, so that both see the same idle-state exits.
    let _qos = if args.iter().any(|a| a == "--no-dma-latency") { None } else { rt::CpuDmaLatency::request(0).ok() };
    let ticks = (seconds * 1e6 / period_us as f64).round() as u64;
    let stats = Arc::new(LoopStats::new());
    // The thread's CPU time and CLOCK_MONOTONIC at the window's first and last tick.
    const WINDOW_START: u64 = 250;
    let window = Arc::new([(); 4].map(|_| AtomicU64::new(0)));
    let w = window.clone();
    let t = rt::spawn(cfg, stats.clone(), move |c| {
        let last = c.tick_index + 1 >= ticks;
        if c.tick_index == WINDOW_START || (last && c.tick_index > WINDOW_START) {
            let at = if last { 2 } else { 0 };
            w[at].store(rt::thread_cpu_ns(), Ordering::Relaxed);
            w[at + 1].store(c.now_ns, Ordering::Relaxed);
        }
        if last { LoopControl::Stop } else { LoopControl::Continue }
    })
    .unwrap_or_else(|e| {
        eprintln!("{e}");
        std::process::exit(1)
    });
    let applied = t.applied().clone();
    while !t.is_finished() {
        std::thread::sleep(Duration::from_millis(100));
    }
    t.join().expect("control thread");
    let lat = stats.lateness.snapshot();
    let s = stats.snapshot();
    let period_ns = period_us * 1000;
    let [cpu0, wall0, cpu1, wall1] = window.each_ref().map(|v| v.load(Ordering::Relaxed));
    let window_ticks = ticks.saturating_sub(WINDOW_START + 1);
    let thread_cpu = (wall1 > wall0 && window_ticks > 0).then(|| {
        serde_json::json!({
            "pct_of_core": (cpu1 - cpu0) as f64 / (wall1 - wall0) as f64 * 100.0,
            "per_tick_us": (cpu1 - cpu0) as f64 / window_ticks as f64 / 1e3,
            "ticks": window_ticks,
        })
    });
    let line = serde_json::json!({
        "label": label,
        "seconds": seconds,
        "period_us": period_us,
        "applied": applied,
        "cpu_dma_latency_0": _qos.is_some(),
        "ticks": s.ticks,
        "overruns": s.overruns,
        "missed": s.missed,
        "late_over_period": lat.count_above(period_ns),
        "lateness_us": {
            "p50": s.lateness.p50_ns as f64 / 1e3,
            "p99": s.lateness.p99_ns as f64 / 1e3,
            "p99_9": s.lateness.p999_ns as f64 / 1e3,
            "max": s.lateness.max_ns as f64 / 1e3,
        },
        "thread_cpu": thread_cpu,
        "compute_us": {
            "p50": s.compute.p50_ns as f64 / 1e3,
            "p99": s.compute.p99_ns as f64 / 1e3,
            "max": s.compute.max_ns as f64 / 1e3,
        },
    });
    println!("{line}");
}
