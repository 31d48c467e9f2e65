//! Costs of the runtime's real-time hand-overs and of recording a histogram value, each as seen
//! by the control thread. `cargo bench --bench runtime -- --warm-up-time 1 --measurement-time 3`

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use skind::pipeline::accept::sequence::SeqTracker;
use skind::pipeline::supervisor::{Inputs, Supervisor};
use skind::runtime::histogram::LatencyHistogram;
use skind::runtime::queue::record_queue;
use skind::runtime::slot::slot;

/// Roughly the size of an RTDE robot state: q, qd, tau, tcp pose, a few flags.
#[derive(Clone, Copy)]
struct RobotState {
    _v: [f64; 32],
}

#[derive(Clone, Copy)]
struct Record {
    _cell: u16,
    _v: [u16; 4],
    _t: u64,
}

fn bench(c: &mut Criterion) {
    let (mut w, mut r) = slot::<RobotState>();
    let state = RobotState { _v: [1.0; 32] };
    c.bench_function("slot write (256 B)", |b| b.iter(|| w.write(black_box(state), 1)));
    w.write(state, 1);
    c.bench_function("slot read (256 B, uncontended)", |b| b.iter(|| black_box(r.read().is_ok())));

    let (mut p, mut q) = record_queue::<Record>(65536);
    let rec = Record { _cell: 1, _v: [1; 4], _t: 2 };
    c.bench_function("queue push+pop (one record)", |b| {
        b.iter(|| {
            p.push(black_box(rec));
            black_box(q.pop().is_some())
        })
    });
    c.bench_function("queue push 253 + drain 253", |b| {
        b.iter(|| {
            for _ in 0..253 {
                p.push(black_box(rec));
            }
            black_box(q.drain(usize::MAX, |r| {
                black_box(r);
            }))
        })
    });

    let h = LatencyHistogram::new();
    let mut v = 12_345u64;
    c.bench_function("histogram record", |b| {
        b.iter(|| {
            v = v.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            h.record(black_box(v >> 44));
        })
    });
    c.bench_function("histogram snapshot + summary", |b| b.iter(|| black_box(h.snapshot().summary())));

    let mut t = SeqTracker::new();
    let mut s = 0u32;
    c.bench_function("sequence tracker observe", |b| {
        b.iter(|| {
            s = s.wrapping_add(1);
            black_box(t.observe(black_box(s)))
        })
    });

    let cfg = skind::config::supervisor_config(&Default::default(), &Default::default());
    let mut sup = Supervisor::new(cfg);
    sup.begin_connecting(0, 0, 0).unwrap();
    let mut now = 1_000_000u64;
    c.bench_function("supervisor step (healthy)", |b| {
        b.iter(|| {
            now += 2_000_000;
            black_box(sup.step(&Inputs::healthy(black_box(now), Default::default())))
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
