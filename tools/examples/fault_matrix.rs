//! The fault matrix: one row per fault, measured on the whole daemon over loopback. Release build
//! (docs/BENCHMARKS.md, "Fault matrix"; tools/measure/faults.sh builds and runs it):
//!
//!   cargo build --release -p skind --bin skind
//!   cargo build --release -p skind-tools --example fault_matrix
//!   target/release/examples/fault_matrix [--reps N] [--only 1,4,10b] [--trials FILE]
//!
//! Each trial starts afresh: ur-sim (e-Series, in this process), the daemon (in this process, as
//! touch_latency.rs runs it, or target/release/skind as a child for the faults that end or freeze
//! its process) and a skin box that steps skin-sim's core on a 1 ms real-time grid. The box
//! touches the forearm 1.5 s after it starts and holds the touch (the arm fixed in the skin's
//! scenario, so the skin keeps pressing wherever the arm goes): the daemon commands a velocity,
//! the arm moves. 0.4 s into the touch the fault is injected, at a CLOCK_MONOTONIC instant t0.
//! From the daemon's per-tick trace (TraceSample, or the child's `--record` CSV on the same
//! clock):
//! - detection: the first tick whose supervisor state is Faulted, from the instant the cause
//!   became observable: t0, or for a cause seen only after a limit, the last frame / heartbeat /
//!   robot state plus that limit (`skin_silence_ms`, `heartbeat_timeout_ms`, `stale_after_ms`),
//!   or for the gap storm the frame that brought the lost frames to the storm limit;
//! - command zero: the first tick after t0 whose qd_cmd is all zero, from detection, against the
//!   ramp's own time (|qd_cmd| at detection / `fault_deceleration`, plus one period);
//! - recovery: the first tick Active again, from the cause's removal or, where the operator must
//!   decide (`recover`), from the request; and the first non-zero command after it;
//! - the robot (ur-sim polled every 1 ms): its speed at t0, when it was at rest, its events.
//!
//! For skind SIGKILL / SIGSTOP the robot side is the measure: from the signal to the program's
//! run watchdog and to the arm at rest; aims, in controller time: the run watchdog's stop within
//! `stale_after_ms` + one controller cycle of the last command the program applied, the arm at
//! rest |qd| / `[rtde] acceleration` (the program's stopj deceleration) + one cycle after it.
//!
//! With `FAULT_TRACE=1`, every 25th tick of each trial and the robot's polls and input packages
//! around t0 go to stderr.

#[path = "fault_matrix/child.rs"]
mod child;
#[path = "fault_matrix/report.rs"]
mod report;
#[path = "fault_matrix/robot.rs"]
mod robot;
#[path = "fault_matrix/sender.rs"]
mod sender;
#[path = "fault_matrix/ticks.rs"]
mod ticks;
#[path = "fault_matrix/trial.rs"]
mod trial;

use std::io::Write;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut reps = 3usize;
    let mut only: Option<Vec<String>> = None;
    let mut trials_file: Option<String> = None;
    let mut i = 0;
    while i < args.len() {
        let value = args.get(i + 1).cloned();
        match (args[i].as_str(), value) {
            ("--reps", Some(v)) => reps = v.parse().expect("--reps N"),
            ("--only", Some(v)) => only = Some(v.split(',').map(str::to_string).collect()),
            ("--trials", Some(v)) => trials_file = Some(v),
            (a, _) => {
                eprintln!("usage: fault_matrix [--reps N] [--only 1,4,10b] [--trials FILE]; unknown argument {a}");
                std::process::exit(2);
            }
        }
        i += 2;
    }
    let load_before = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    let mut out = trials_file.map(|p| std::fs::File::create(p).expect("the trials file"));
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build().unwrap();
    let mut rows = Vec::new();
    for spec in trial::SPECS.iter().filter(|s| only.as_ref().is_none_or(|o| o.iter().any(|x| x == s.id))) {
        let mut trials = Vec::new();
        for rep in 0..reps {
            let t = rt.block_on(trial::run(spec, rep));
            eprintln!("{} #{rep}: {}", spec.id, serde_json::to_string(&t).unwrap_or_default());
            if let Some(f) = out.as_mut() {
                let _ = writeln!(f, "{}", serde_json::to_string(&t).unwrap_or_default());
            }
            trials.push(t);
        }
        rows.push(report::Row::new(spec, &trials));
    }
    let load_after = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    println!("load average before: {}", load_before.trim());
    println!("load average after:  {}", load_after.trim());
    println!("{reps} trials per fault; median / max over the trials where the arm moved at t0\n");
    report::print_table(&rows);
}
