//! Properties of the rigid-body dynamics that hold for any correct implementation.
#![allow(clippy::needless_range_loop)] // joint-indexed math

use nalgebra::{Matrix6, Vector6};
use skind::model::RobotModel;
use skind::model::dynamics::{Dynamics, JointVec, coriolis_bilinear_at};

/// Deterministic pseudo-random joint vectors (xorshift), no test-time randomness.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }
    fn vec(&mut self, scale: f64) -> JointVec {
        core::array::from_fn(|_| scale * self.next())
    }
}

fn models() -> [Dynamics; 2] {
    [Dynamics::new(&RobotModel::ur5()), Dynamics::new(&RobotModel::ur5e())]
}

#[test]
fn mass_matrix_is_symmetric_positive_definite_and_matches_rnea_columns() {
    let mut rng = Rng(0x5eed);
    for d in models() {
        for _ in 0..50 {
            let q = rng.vec(3.0);
            let m = d.mass_matrix(&q);
            assert!((m - m.transpose()).amax() < 1e-12);
            let eig = m.symmetric_eigenvalues();
            assert!(eig.min() > 1e-6, "M not positive definite: {eig}");
            // Column j of M is RNEA with qd = 0, qdd = e_j, no gravity.
            for j in 0..6 {
                let mut e = [0.0; 6];
                e[j] = 1.0;
                let s = d.link_state(&q);
                let col = skind::model::dynamics::rnea_at(&d, &s, &[0.0; 6], &e, false);
                for i in 0..6 {
                    assert!((col[i] - m[(i, j)]).abs() < 1e-10, "M[{i},{j}] crba {} rnea {}", m[(i, j)], col[i]);
                }
            }
        }
    }
}

#[test]
fn gravity_is_the_gradient_of_the_potential_energy() {
    let mut rng = Rng(42);
    let h = 1e-6;
    for d in models() {
        for _ in 0..30 {
            let q = rng.vec(3.0);
            let g = d.gravity_torque(&q);
            for i in 0..6 {
                let (mut qp, mut qm) = (q, q);
                qp[i] += h;
                qm[i] -= h;
                let du = (d.potential_energy(&qp) - d.potential_energy(&qm)) / (2.0 * h);
                assert!((du - g[i]).abs() < 1e-6, "joint {i}: dU/dq {du} G {}", g[i]);
            }
        }
    }
}

#[test]
fn mdot_minus_two_c_is_skew_symmetric() {
    // x^T (dM/dt - 2C) x = 0 for every x: with C the Christoffel matrix, checked for x = qd
    // (the power balance) and for the bilinear form C(q, qd) v with random v.
    let mut rng = Rng(7);
    let h = 1e-6;
    for d in models() {
        for _ in 0..30 {
            let q = rng.vec(3.0);
            let qd = rng.vec(2.0);
            let qp: JointVec = core::array::from_fn(|i| q[i] + h * qd[i]);
            let qm: JointVec = core::array::from_fn(|i| q[i] - h * qd[i]);
            let mdot: Matrix6<f64> = (d.mass_matrix(&qp) - d.mass_matrix(&qm)) / (2.0 * h);
            let s = d.link_state(&q);
            // N = Mdot - 2C must be skew: v^T N v = 0 for random v.
            for _ in 0..5 {
                let v = rng.vec(1.0);
                let cv = Vector6::from(coriolis_bilinear_at(&d, &s, &qd, &v));
                let vv = Vector6::from(v);
                let val = vv.dot(&(mdot * vv)) - 2.0 * vv.dot(&cv);
                assert!(val.abs() < 1e-6, "v^T (Mdot - 2C) v = {val}");
            }
            // C(q, qd) qd from the bilinear form equals RNEA's.
            let c1 = d.coriolis(&q, &qd);
            let c2 = coriolis_bilinear_at(&d, &s, &qd, &qd);
            for i in 0..6 {
                assert!((c1[i] - c2[i]).abs() < 1e-10);
            }
        }
    }
}

#[test]
fn inverse_and_forward_dynamics_are_inverses() {
    let mut rng = Rng(99);
    for d in models() {
        for _ in 0..50 {
            let (q, qd, qdd) = (rng.vec(3.0), rng.vec(2.0), rng.vec(5.0));
            let tau = d.inverse_dynamics(&q, &qd, &qdd);
            let back = d.forward_dynamics(&q, &qd, &tau).expect("M is positive definite");
            for i in 0..6 {
                assert!((back[i] - qdd[i]).abs() < 1e-8, "qdd[{i}] {} vs {}", back[i], qdd[i]);
            }
        }
    }
}

/// RK4 step of the free (tau = 0) arm.
fn rk4(d: &Dynamics, q: &JointVec, qd: &JointVec, dt: f64) -> (JointVec, JointVec) {
    let f = |q: &JointVec, qd: &JointVec| d.forward_dynamics(q, qd, &[0.0; 6]).unwrap();
    let add = |a: &JointVec, b: &JointVec, s: f64| -> JointVec { core::array::from_fn(|i| a[i] + s * b[i]) };
    let k1q = *qd;
    let k1v = f(q, qd);
    let k2q = add(qd, &k1v, dt / 2.0);
    let k2v = f(&add(q, &k1q, dt / 2.0), &k2q);
    let k3q = add(qd, &k2v, dt / 2.0);
    let k3v = f(&add(q, &k2q, dt / 2.0), &k3q);
    let k4q = add(qd, &k3v, dt);
    let k4v = f(&add(q, &k3q, dt), &k4q);
    let q1 = core::array::from_fn(|i| q[i] + dt / 6.0 * (k1q[i] + 2.0 * k2q[i] + 2.0 * k3q[i] + k4q[i]));
    let qd1 = core::array::from_fn(|i| qd[i] + dt / 6.0 * (k1v[i] + 2.0 * k2v[i] + 2.0 * k3v[i] + k4v[i]));
    (q1, qd1)
}

#[test]
fn free_swinging_arm_conserves_energy() {
    // 2 s of free swinging from rest at a stretched-out pose, RK4 at 0.5 ms: the total energy
    // (about 60 J swings between potential and kinetic) stays within 1e-4 J.
    let d = Dynamics::new(&RobotModel::ur5());
    let (mut q, mut qd) = ([0.3, -0.4, 0.5, -1.0, 0.7, 0.2], [0.0; 6]);
    let e0 = d.kinetic_energy(&q, &qd) + d.potential_energy(&q);
    let mut max_kinetic: f64 = 0.0;
    for _ in 0..4000 {
        (q, qd) = rk4(&d, &q, &qd, 5e-4);
        let t = d.kinetic_energy(&q, &qd);
        max_kinetic = max_kinetic.max(t);
        let e = t + d.potential_energy(&q);
        assert!((e - e0).abs() < 1e-4, "energy drift {}", e - e0);
    }
    assert!(max_kinetic > 10.0, "the arm did swing ({max_kinetic} J)");
}
