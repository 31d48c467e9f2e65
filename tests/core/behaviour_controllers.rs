//! The individual controllers and the resolver's integration scheme.
#![allow(clippy::needless_range_loop)] // joint-indexed math

use nalgebra::{Matrix6, Vector6};
use skind::control::behaviour::params::Preset;
use skind::control::behaviour::resolver::Resolver;
use skind::control::behaviour::{Contributions, JointControl, JointReference, Weights, fuse, spline, tbg};
use skind::model::RobotModel;
use skind::model::dynamics::Dynamics;

fn fd<F: Fn(f64) -> f64>(f: F, t: f64) -> f64 {
    let h = 1e-6;
    (f(t + h) - f(t - h)) / (2.0 * h)
}

#[test]
fn xi_is_a_c2_spline_from_0_to_1_and_kp_follows_eq_12() {
    let t_b = 2.0;
    assert_eq!(tbg::xi(0.0, t_b), (0.0, 0.0, 0.0));
    assert_eq!(tbg::xi(t_b, t_b), (1.0, 0.0, 0.0));
    for k in 1..40 {
        let t = k as f64 * t_b / 40.0;
        let (x, xd, xdd) = tbg::xi(t, t_b);
        assert!((0.0..=1.0).contains(&x));
        assert!((fd(|s| tbg::xi(s, t_b).0, t) - xd).abs() < 1e-6);
        assert!((fd(|s| tbg::xi(s, t_b).1, t) - xdd).abs() < 1e-5);
        let (eps, delta) = (0.05, 0.05);
        let (kp, kpd) = tbg::kp(t, t_b, eps, delta);
        assert!((kp - (1.0 + eps) * xd / (1.0 - x + delta)).abs() < 1e-12); // eq. 12
        assert!((fd(|s| tbg::kp(s, t_b, eps, delta).0, t) - kpd).abs() < 1e-4 * (1.0 + kpd.abs()));
    }
    // Second derivative continuous at both ends (C2).
    assert!(tbg::xi(1e-9, t_b).2.abs() < 1e-6 && tbg::xi(t_b - 1e-9, t_b).2.abs() < 1e-6);
}

#[test]
fn quintic_spline_meets_the_constraints_of_eq_15() {
    let q_i = [0.1, -0.2, 0.3, 0.0, 1.0, -1.0];
    let q_g = [0.5, 0.2, -0.3, 1.0, 0.0, 2.0];
    let t_f = 3.0;
    let (q0, qd0, qdd0) = spline::quintic(&q_i, &q_g, t_f, 0.0);
    let (q1, qd1, qdd1) = spline::quintic(&q_i, &q_g, t_f, t_f);
    assert_eq!((q0, qd0, qdd0), (q_i, [0.0; 6], [0.0; 6]));
    for j in 0..6 {
        assert!((q1[j] - q_g[j]).abs() < 1e-15 && qd1[j] == 0.0 && qdd1[j] == 0.0);
    }
    for k in 1..30 {
        let t = k as f64 * 0.1;
        let (_, qd, qdd) = spline::quintic(&q_i, &q_g, t_f, t);
        for j in 0..6 {
            assert!((fd(|s| spline::quintic(&q_i, &q_g, t_f, s).0[j], t) - qd[j]).abs() < 1e-7);
            assert!((fd(|s| spline::quintic(&q_i, &q_g, t_f, s).1[j], t) - qdd[j]).abs() < 1e-6);
        }
    }
    // Half way: exactly the middle.
    let (qm, _, _) = spline::quintic(&q_i, &q_g, t_f, 1.5);
    assert!((qm[0] - 0.3).abs() < 1e-12);
}

#[test]
fn fusion_is_the_weighted_sum_of_eq_16() {
    let c = Contributions {
        skin: [1.0; 6],
        joint: [2.0; 6],
        gravity: [3.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        damping: [0.0, -4.0, 0.0, 0.0, 0.0, 0.0],
    };
    let w = Weights { skin: 0.5, joint: 2.0, gravity: 1.0, damping: 0.25 };
    assert_eq!(fuse(&w, &c), [7.5, 3.5, 4.5, 4.5, 4.5, 4.5]);
    // The presets: kinesthetic and reactive have no joint control.
    assert_eq!(Preset::Kinesthetic.weights().joint, 0.0);
    assert_eq!(Preset::Reactive.weights().joint, 0.0);
    assert_eq!(Preset::JointCompliant.weights().joint, 1.0);
}

fn gains() -> skind::control::behaviour::JointGains {
    (&skind::config::ControlGains::default()).into()
}

#[test]
fn joint_control_is_zero_at_rest_on_q_d() {
    let d = Dynamics::new(&RobotModel::ur5());
    let q = [0.3, -1.2, 1.0, -0.5, 0.4, 0.1];
    let s = d.link_state(&q);
    let m = d.mass_matrix(&q);
    let mut jc = JointControl::new(gains());
    let r = JointReference { q_d: q, ..Default::default() };
    for k in 0..1000 {
        let (tau, _) = jc.torque(k as f64 * 0.002, 0.002, &d, &s, &m, &q, &[0.0; 6], &r, false, &[0.0; 6]);
        assert!(tau.iter().all(|v| v.abs() < 1e-12), "{tau:?}");
    }
}

#[test]
fn regressor_term_equals_m_qdd_r_plus_christoffel_c_qd_r() {
    // Y_r Theta - G = M qdd_r + C(q, qd) qd_r with C built here from finite differences of M
    // (Christoffel symbols), independently of the RNEA-based evaluation inside the controller.
    let d = Dynamics::new(&RobotModel::ur5());
    let q = [0.3, -1.2, 1.0, -0.5, 0.4, 0.1];
    let qd = [0.4, -0.3, 0.5, 0.8, -0.6, 1.0];
    let r = JointReference { q_d: [0.1, -1.0, 0.8, -0.3, 0.2, 0.0], qd_d: [0.1; 6], qdd_d: [0.2; 6] };
    let s = d.link_state(&q);
    let m = d.mass_matrix(&q);
    let mut jc = JointControl::new(gains());
    let (tau, terms) = jc.torque(0.7, 0.002, &d, &s, &m, &q, &qd, &r, false, &[0.0; 6]);
    let h = 1e-6;
    let dm: [Matrix6<f64>; 6] = core::array::from_fn(|k| {
        let (mut qp, mut qm) = (q, q);
        qp[k] += h;
        qm[k] -= h;
        (d.mass_matrix(&qp) - d.mass_matrix(&qm)) / (2.0 * h)
    });
    let mut c_qd_r = [0.0; 6];
    for (i, ci) in c_qd_r.iter_mut().enumerate() {
        for j in 0..6 {
            for k in 0..6 {
                let c_ijk = 0.5 * (dm[k][(i, j)] + dm[j][(i, k)] - dm[i][(j, k)]);
                *ci += c_ijk * qd[k] * terms.qd_r[j];
            }
        }
    }
    let m_qdd_r = m * Vector6::from(terms.qdd_r);
    let g = gains();
    for i in 0..6 {
        let want = -g.k_d[i] * terms.s_q[i] + m_qdd_r[i] + c_qd_r[i];
        assert!((tau[i] - want).abs() < 1e-5, "joint {i}: {} vs {want}", tau[i]);
    }
}

/// One mode of the virtual robot: inertia m, implicit damping d, explicit stiffness k. The
/// resolver's scheme is stable iff dt^2 k < 4 m + 2 dt d (docs/behaviours.md).
fn mode_grows(m: f64, d: f64, k: f64, dt: f64) -> bool {
    let params = skind::control::behaviour::ResolverParams {
        friction: [0.0; 6],
        armature: [0.0; 6],
        kp_v: 0.0,
        ki_v: 0.0,
        estimator_hz: 50.0,
        i_limit: 0.0,
        tracking_error_max: 1.0,
    };
    let limits = skind::control::behaviour::Limits {
        filter_hz: 25.0,
        accel_max: [1e9; 6],
        qd_max: [1e9; 6],
        q_min: [-1e9; 6],
        q_max: [1e9; 6],
        tau_max: [1e9; 6],
        lag_periods: 0,
    };
    let mut r = Resolver::new(params);
    r.reset(&[1e-3; 6], &[0.0; 6]);
    let mass = Matrix6::identity() * m;
    for _ in 0..4000 {
        let tau: [f64; 6] = core::array::from_fn(|j| -k * r.q_v[j] - d * r.qd_v[j]);
        let report = r.step(&mass, &[0.0; 6], &tau, &[d; 6], &limits, dt);
        assert!(!report.failed);
    }
    r.q_v[0].abs() > 1e-2
}

#[test]
fn resolver_stability_bound_at_500_hz() {
    let dt = 0.002;
    // A wrist-like mode: m = 1e-3 kg m^2, d = 0.5 N m s/rad. Bound: k < (4 m + 2 dt d) / dt^2 = 1500.
    let (m, d): (f64, f64) = (1e-3, 0.5);
    let bound = (4.0 * m + 2.0 * dt * d) / (dt * dt);
    assert!((bound - 1500.0).abs() < 1e-9);
    assert!(!mode_grows(m, d, 0.9 * bound, dt));
    assert!(mode_grows(m, d, 1.1 * bound, dt));
    // Damping alone is unconditionally stable (implicit): d/m = 5000 1/s would need dt < 0.4 ms
    // with explicit Euler.
    assert!(!mode_grows(m, 5.0, 0.0, dt));
}
