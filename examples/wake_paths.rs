//! What the two wake-ups of every control period cost on this machine, arranged two ways, with
//! the daemon's own primitives (`rt::prepare_current_thread`, `rt::sleep_until_ns`, the futex
//! `Doorbell`). Both threads are pinned to one core, as skind's control thread and RTDE link are;
//! a third thread on another core plays the controller and sends a 700-byte "robot state"
//! datagram every period on absolute deadlines.
//!
//! - `timer` (skind's arrangement): the tick sleeps to absolute deadlines `--lead-us` before each
//!   state is due (the phase lock's target); the link thread wakes on the datagram and sends a
//!   64-byte "command". Two wake-ups from idle per period.
//! - `robot-clocked`: the link thread wakes on the datagram and rings the tick's doorbell; the
//!   tick (higher priority, same core) preempts it at once, then the link sends. One wake-up from
//!   idle per period, and a futex hand-over on a busy core (the tick still has a deadline, 1 ms
//!   after the state is due, in case none comes).
//!
//! The tick's step is a few microseconds of arithmetic. Prints one JSON line per run with each
//! thread's CPU (user + kernel, `CLOCK_THREAD_CPUTIME_ID`) as a share of one core.
//!
//!   cargo build --release --examples
//!   target/release/examples/wake_paths [--seconds 5] [--core 1] [--rounds 3]
//!
//! The runs alternate (timer, robot-clocked, timer, ...), so the ratio is measured on the same
//! machine state; docs/bench/daemon.md has the figures.

use std::net::UdpSocket;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use skind::runtime::doorbell::Doorbell;
use skind::runtime::rt::{RtConfig, monotonic_ns, prepare_current_thread, sleep_until_ns, thread_cpu_ns};

const PERIOD_NS: u64 = 2_000_000;

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Arrangement {
    Timer,
    RobotClocked,
}

fn prepare(name: &str, core: usize, priority: Option<i32>) {
    let cfg = RtConfig {
        name: name.into(),
        core: Some(core),
        priority,
        lock_memory: false,
        prefault_stack: 0,
        ..RtConfig::default()
    };
    if let Err(e) = prepare_current_thread(&cfg) {
        eprintln!("{name}: {e}");
    }
}

/// A few microseconds of floating-point work, like a tick's.
fn step(seed: u64) -> f64 {
    (0..2000).fold(seed as f64, |x, i| x + f64::from(i) * 1e-9)
}

struct RunResult {
    tick_pct: f64,
    link_pct: f64,
    ticks: u64,
    rung: u64,
}

fn run(arrangement: Arrangement, seconds: f64, core: usize, other_core: usize, lead_ns: u64) -> RunResult {
    let rx = UdpSocket::bind("127.0.0.1:0").expect("state socket");
    rx.set_read_timeout(Some(Duration::from_millis(100))).unwrap();
    let drain = UdpSocket::bind("127.0.0.1:0").expect("command sink");
    let state_addr = rx.local_addr().unwrap();
    let command_addr = drain.local_addr().unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let bell = Arc::new(Doorbell::new());
    let t0 = monotonic_ns() + 20_000_000;
    let end = t0 + (seconds * 1e9) as u64;

    let controller = {
        let stop = stop.clone();
        std::thread::spawn(move || {
            prepare("wake-robot", other_core, None);
            let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
            let mut due = t0;
            while !stop.load(Ordering::Relaxed) {
                due += PERIOD_NS;
                sleep_until_ns(due);
                let _ = tx.send_to(&[0u8; 700], state_addr);
            }
        })
    };
    let link = {
        let (stop, bell) = (stop.clone(), bell.clone());
        std::thread::spawn(move || {
            prepare("wake-link", core, Some(70));
            let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
            let mut buf = [0u8; 2048];
            let c0 = thread_cpu_ns();
            while !stop.load(Ordering::Relaxed) {
                if rx.recv(&mut buf).is_err() {
                    continue;
                }
                if arrangement == Arrangement::RobotClocked {
                    bell.ring();
                }
                let _ = tx.send_to(&buf[..64], command_addr);
            }
            thread_cpu_ns() - c0
        })
    };
    let tick = {
        let (stop, bell) = (stop.clone(), bell.clone());
        std::thread::spawn(move || {
            prepare("wake-tick", core, Some(80));
            let c0 = thread_cpu_ns();
            let (mut ticks, mut sum) = (0u64, 0.0);
            // State k is due at t0 + k * period (plus the loopback's few microseconds).
            let mut due = t0 + PERIOD_NS;
            while monotonic_ns() < end {
                match arrangement {
                    Arrangement::Timer => sleep_until_ns(due - lead_ns),
                    Arrangement::RobotClocked => {
                        bell.arm();
                        let _ = bell.wait_until(due + 1_000_000);
                        bell.disarm();
                    }
                }
                sum += step(ticks);
                ticks += 1;
                due += PERIOD_NS;
                // A late tick skips ahead, as the daemon's pacer does.
                while due + 1_000_000 < monotonic_ns() {
                    due += PERIOD_NS;
                }
            }
            stop.store(true, Ordering::Relaxed);
            std::hint::black_box(sum);
            (thread_cpu_ns() - c0, ticks)
        })
    };
    let (tick_ns, ticks) = tick.join().unwrap();
    let link_ns = link.join().unwrap();
    controller.join().unwrap();
    let wall = (monotonic_ns() - t0) as f64;
    RunResult {
        tick_pct: 100.0 * tick_ns as f64 / wall,
        link_pct: 100.0 * link_ns as f64 / wall,
        ticks,
        rung: bell.rings(),
    }
}

fn main() {
    let mut args = std::env::args().skip(1);
    let (mut seconds, mut core, mut rounds, mut lead_us) = (5.0, 1usize, 3usize, 250u64);
    while let Some(a) = args.next() {
        let mut value = || args.next().unwrap_or_else(|| panic!("{a} needs a value"));
        match a.as_str() {
            "--seconds" => seconds = value().parse().expect("--seconds S"),
            "--core" => core = value().parse().expect("--core N"),
            "--rounds" => rounds = value().parse().expect("--rounds N"),
            "--lead-us" => lead_us = value().parse().expect("--lead-us US"),
            other => panic!("unknown argument {other}"),
        }
    }
    let other_core = usize::from(core == 0);
    for round in 0..rounds {
        for arrangement in [Arrangement::Timer, Arrangement::RobotClocked] {
            let r = run(arrangement, seconds, core, other_core, lead_us * 1000);
            let per_period = |pct: f64| pct / 100.0 * PERIOD_NS as f64 / 1e3;
            println!(
                "{}",
                serde_json::json!({
                    "round": round,
                    "arrangement": format!("{arrangement:?}"),
                    "ticks_per_s": r.ticks as f64 / seconds,
                    "rings": r.rung,
                    "tick_pct": r.tick_pct,
                    "link_pct": r.link_pct,
                    "sum_pct": r.tick_pct + r.link_pct,
                    "us_per_period": per_period(r.tick_pct + r.link_pct),
                })
            );
        }
    }
}
