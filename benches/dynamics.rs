//! Cost of the dynamics (M, C qd, G, inverse/forward dynamics) and of one full behaviour tick
//! (controllers + fusion + resolver + conditioning).
//!
//! cargo bench --bench dynamics -- --warm-up-time 1 --measurement-time 3

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use skind::config::ControlSection;
use skind::control::behaviour::Behaviour;
use skind::model::RobotModel;
use skind::model::dynamics::Dynamics;

fn dynamics(c: &mut Criterion) {
    let d = Dynamics::new(&RobotModel::ur5());
    let q = [0.3, -1.2, 1.0, -0.5, 0.4, 0.1];
    let qd = [0.4, -0.3, 0.5, 0.8, -0.6, 1.0];
    let qdd = [1.0, -2.0, 0.5, 0.3, -0.1, 2.0];
    let mut g = c.benchmark_group("dynamics");
    g.bench_function("link_state (FK + world inertias)", |b| b.iter(|| d.link_state(black_box(&q))));
    g.bench_function("M (CRBA, incl. link_state)", |b| b.iter(|| d.mass_matrix(black_box(&q))));
    g.bench_function("C qd (RNEA, incl. link_state)", |b| b.iter(|| d.coriolis(black_box(&q), black_box(&qd))));
    g.bench_function("G (RNEA, incl. link_state)", |b| b.iter(|| d.gravity_torque(black_box(&q))));
    g.bench_function("inverse dynamics (RNEA)", |b| {
        b.iter(|| d.inverse_dynamics(black_box(&q), black_box(&qd), black_box(&qdd)))
    });
    g.bench_function("forward dynamics (RNEA + CRBA + Cholesky)", |b| {
        b.iter(|| d.forward_dynamics(black_box(&q), black_box(&qd), black_box(&qdd)))
    });
    g.finish();
}

fn tick(c: &mut Criterion) {
    let robot = RobotModel::ur5();
    let q = [0.3, -1.2, 1.0, -0.5, 0.4, 0.1];
    let tau_skin = [1.0, -2.0, 0.5, 0.0, 0.0, 0.0];
    let mut g = c.benchmark_group("behaviour tick");
    for name in ["reactive", "kinesthetic", "joint-compliant", "joint-spline"] {
        let mut section = ControlSection { behaviour: name.into(), ..Default::default() };
        section.q_g = Some([0.5, -1.0, 1.2, -0.3, 0.6, 0.3]);
        let mut b = Behaviour::new(&robot, skind::config::behaviour_params(&section, &robot, 0.002));
        b.reset(&q, &[0.0; 6]);
        let mut t = 0.0;
        g.bench_function(name, |bench| {
            bench.iter(|| {
                t += 0.002;
                b.tick(black_box(t), 0.002, black_box(&q), black_box(&[0.0; 6]), black_box(&tau_skin))
            })
        });
    }
    g.finish();
}

criterion_group!(benches, dynamics, tick);
criterion_main!(benches);
