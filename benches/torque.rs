//! Skin torque benchmarks (first paper): per active cell cell-wise vs component-wise, per-tick
//! cost of the data-mode and event-mode controllers, and the cost of one event.
//! Figures and commands: docs/bench/torque.md.
//!
//! Measured in **thread CPU time** (`CLOCK_THREAD_CPUTIME_ID`), not wall time: the benchmark
//! machine is a shared 2-core VM where other jobs deschedule this thread for long stretches, and
//! the figures are meant as the CPU cost of one call. `SKIND_BENCH_CLOCK=wall` measures wall time.

#[path = "../tests/support/torque.rs"]
mod torque_common;

use std::hint::black_box;

use std::time::Duration;

use criterion::measurement::{Measurement, ValueFormatter, WallTime};
use criterion::{BenchmarkId, Criterion, Throughput, criterion_main};
use skind::control::torque::{Algorithm, CellEvent, DataController, EventController};
use skind::model::{DOF, RobotModel};
use skind::skin::{Cell, Thresholds};
use torque_common::{Rng, gains, random_cells};

/// Thread CPU time as a criterion measurement.
struct ThreadCpu;

fn thread_cpu_now() -> Duration {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime only writes the timespec we pass.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    assert_eq!(rc, 0, "CLOCK_THREAD_CPUTIME_ID unavailable");
    Duration::new(ts.tv_sec as u64, ts.tv_nsec as u32)
}

impl Measurement for ThreadCpu {
    type Intermediate = Duration;
    type Value = Duration;
    fn start(&self) -> Duration {
        thread_cpu_now()
    }
    fn end(&self, start: Duration) -> Duration {
        thread_cpu_now().saturating_sub(start)
    }
    fn add(&self, a: &Duration, b: &Duration) -> Duration {
        *a + *b
    }
    fn zero(&self) -> Duration {
        Duration::ZERO
    }
    fn to_f64(&self, v: &Duration) -> f64 {
        v.as_nanos() as f64
    }
    fn formatter(&self) -> &dyn ValueFormatter {
        &CpuFormatter
    }
}

struct CpuFormatter;

impl CpuFormatter {
    fn unit(ns: f64) -> (f64, &'static str) {
        match ns {
            n if n < 1e3 => (1.0, "ns (cpu)"),
            n if n < 1e6 => (1e-3, "µs (cpu)"),
            _ => (1e-6, "ms (cpu)"),
        }
    }
}

impl ValueFormatter for CpuFormatter {
    fn scale_values(&self, typical: f64, values: &mut [f64]) -> &'static str {
        let (f, unit) = Self::unit(typical);
        values.iter_mut().for_each(|v| *v *= f);
        unit
    }
    fn scale_throughputs(&self, _typical: f64, t: &Throughput, values: &mut [f64]) -> &'static str {
        // Elements: report ns of CPU per element (= per active cell).
        let n = match t {
            Throughput::Elements(n) | Throughput::Bytes(n) | Throughput::BytesDecimal(n) => *n as f64,
            _ => 1.0,
        };
        values.iter_mut().for_each(|v| *v /= n);
        "ns (cpu) per element"
    }
    fn scale_for_machines(&self, _values: &mut [f64]) -> &'static str {
        "ns"
    }
}

const SIZES: [usize; 3] = [253, 1260, 10_000];
const ACTIVE_PCT: [usize; 3] = [0, 10, 100];
const FC: f64 = 0.5; // normalised force of an active cell: F_z = 20 N

fn thresholds() -> Thresholds {
    Thresholds { f_c_th: 0.015, f_p_th: 0.05, f_z_th: 0.2, f_z_e_th: 0.05, q_e_th: 5e-4 }
}

fn table(n: usize) -> Vec<Cell> {
    random_cells(&mut Rng(0xC0FFEE ^ n as u64), n)
}

/// Two joint positions more than q_e,th apart: alternating them makes every tick a joint event.
const Q_A: [f64; DOF] = [0.1, -1.2, 1.3, -0.4, 0.8, 0.2];
const Q_B: [f64; DOF] = [0.101, -1.199, 1.301, -0.399, 0.801, 0.201];

fn data(cells: &[Cell], active: usize, alg: Algorithm) -> DataController {
    let robot = RobotModel::ur5();
    let mut c = DataController::new(&robot, cells, &thresholds(), &gains(), alg);
    for i in 0..active {
        c.on_sample(i * cells.len() / active.max(1), FC, 0.0);
    }
    c
}

fn event(cells: &[Cell], active: usize) -> EventController {
    let robot = RobotModel::ur5();
    let mut c = EventController::new(&robot, cells, &thresholds(), &gains(), Algorithm::ComponentWise);
    c.update(&Q_A);
    for i in 0..active {
        c.on_event(i * cells.len() / active.max(1), CellEvent::Force(FC));
    }
    c
}

/// ns per active cell: a data-mode tick with every cell active, both algorithms, same run.
fn per_cell<M: Measurement>(c: &mut Criterion<M>) {
    let mut g = c.benchmark_group("per_active_cell");
    for n in [1260, 10_000] {
        let cells = table(n);
        g.throughput(Throughput::Elements(n as u64));
        for (name, alg) in [("cellwise", Algorithm::CellWise), ("componentwise", Algorithm::ComponentWise)] {
            let mut ctl = data(&cells, n, alg);
            assert_eq!(ctl.stats().active_cells, n);
            let mut t = 0u64;
            g.bench_function(BenchmarkId::new(name, n), |b| {
                b.iter(|| {
                    t += 1;
                    black_box(ctl.update(if t % 2 == 0 { &Q_A } else { &Q_B }))
                })
            });
        }
    }
    g.finish();
}

/// One controller tick (`update(q)`) at each size, activity and motion.
fn ticks<M: Measurement>(c: &mut Criterion<M>) {
    let mut g = c.benchmark_group("tick");
    for n in SIZES {
        let cells = table(n);
        for pct in ACTIVE_PCT {
            let active = n * pct / 100;
            for moving in [false, true] {
                let motion = if moving { "moving" } else { "still" };
                let id = format!("{n}/{pct}pct/{motion}");
                let mut d = data(&cells, active, Algorithm::ComponentWise);
                let mut t = 0u64;
                g.bench_function(BenchmarkId::new("data", &id), |b| {
                    b.iter(|| {
                        t += 1;
                        black_box(d.update(if moving && t % 2 == 0 { &Q_B } else { &Q_A }))
                    })
                });
                let mut e = event(&cells, active);
                assert_eq!(e.stats().active_cells, active);
                let mut t = 0u64;
                g.bench_function(BenchmarkId::new("event", &id), |b| {
                    b.iter(|| {
                        t += 1;
                        black_box(e.update(if moving && t % 2 == 0 { &Q_B } else { &Q_A }))
                    })
                });
            }
        }
    }
    g.finish();
}

/// One event (Alg. 5) into a 1260-cell controller with 10 % of the cells active.
fn one_event<M: Measurement>(c: &mut Criterion<M>) {
    let mut g = c.benchmark_group("event");
    let n = 1260;
    let cells = table(n);
    // Applied: an active cell's force alternates between two values 1 N apart (stays active).
    let mut e = event(&cells, n / 10);
    let mut t = 0u64;
    g.bench_function("applied", |b| {
        b.iter(|| {
            t += 1;
            black_box(e.on_event(black_box(0), CellEvent::Force(if t % 2 == 0 { FC } else { FC + 0.025 })))
        })
    });
    // Ignored: a change below F_z,e,th (0.05 N).
    let mut t = 0u64;
    g.bench_function("ignored", |b| {
        b.iter(|| {
            t += 1;
            black_box(e.on_event(black_box(0), CellEvent::Force(if t % 2 == 0 { FC } else { FC + 1e-4 })))
        })
    });
    // Touch and release: a cell on an otherwise idle link alternates active / inactive, so its
    // joint enters and leaves K (Alg. 5 l. 17-29) every time.
    let mut e = event(&cells, 0);
    let i = cells.iter().position(|c| c.link == 6).unwrap();
    let mut t = 0u64;
    g.bench_function("touch_release", |b| {
        b.iter(|| {
            t += 1;
            black_box(e.on_event(black_box(i), CellEvent::Force(if t % 2 == 0 { FC } else { 0.0 })))
        })
    });
    g.finish();
}

fn cpu_benches() {
    let mut c = Criterion::default().with_measurement(ThreadCpu).configure_from_args();
    per_cell(&mut c);
    ticks(&mut c);
    one_event(&mut c);
}

fn wall_benches() {
    let mut c = Criterion::default().with_measurement(WallTime).configure_from_args();
    per_cell(&mut c);
    ticks(&mut c);
    one_event(&mut c);
}

fn benches() {
    if std::env::var("SKIND_BENCH_CLOCK").as_deref() == Ok("wall") { wall_benches() } else { cpu_benches() }
}

criterion_main!(benches);
