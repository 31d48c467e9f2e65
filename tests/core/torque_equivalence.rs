//! Component-wise torque (eq. 11-20) equals the cell-wise reference (Alg. 2, eq. 2-5); the
//! per-point Jacobian's linear part equals finite differences of forward kinematics.

use nalgebra::Vector3;
use proptest::prelude::*;
use skind::control::torque::{
    Algorithm, CellTerms, DataController, JointTerms, cell_torque_cellwise, cell_torque_componentwise, cellwise_torque,
};
use skind::model::jacobian::{point_jacobian, point_pose};
use skind::model::{DOF, RobotModel, forward_kinematics};

use crate::support::torque::*;

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn componentwise_equals_cellwise(seed in any::<u64>(), n in 1usize..40, ur5e in any::<bool>()) {
        let mut rng = Rng(seed);
        let robot = if ur5e { RobotModel::ur5e() } else { RobotModel::ur5() };
        let cells = random_cells(&mut rng, n);
        let q = rng.q();
        // Random forces; about a quarter of the cells untouched.
        let fz: Vec<f64> = (0..n).map(|_| if rng.f64() < 0.25 { 0.0 } else { rng.range(0.0, 50.0) }).collect();
        let frames = forward_kinematics(&robot, &q);
        let mut joints = JointTerms::default();
        joints.update_all(&frames);

        let mut sum = [0.0; DOF];
        for (cell, &f) in cells.iter().zip(&fz) {
            let a = cell_torque_cellwise(&frames, cell.link, &cell.pose, f);
            let b = cell_torque_componentwise(&joints, &CellTerms::new(cell), f);
            let scale = max_abs(&a).max(f * 1e-3).max(1e-300);
            prop_assert!(max_diff(&a, &b) <= 1e-10 * scale, "cell {:?}: {:?} vs {:?}", cell.id, a, b);
            for v in &b[cell.link..] {
                prop_assert_eq!(*v, 0.0); // eq. 21: joints after k carry nothing
            }
            for (acc, v) in sum.iter_mut().zip(b) { *acc += v; }
        }
        let reference = cellwise_torque(&frames, &cells, &fz);
        prop_assert!(max_diff(&sum, &reference) <= 1e-10 * max_abs(&reference).max(1e-12));

        // Both data controllers give the same tau as the reference.
        let th = zero_thresholds();
        for alg in [Algorithm::CellWise, Algorithm::ComponentWise] {
            let mut c = DataController::new(&robot, &cells, &th, &gains(), alg);
            for (i, &f) in fz.iter().enumerate() { c.set_fz(i, f); }
            let tau = c.update(&q);
            prop_assert!(max_diff(&tau, &reference) <= 1e-10 * max_abs(&reference).max(1e-12), "{:?}", alg);
        }
    }

    #[test]
    fn jacobian_linear_part_is_the_derivative_of_position(seed in any::<u64>()) {
        let mut rng = Rng(seed);
        let robot = RobotModel::ur5();
        let cell = random_cells(&mut rng, 1)[0];
        let q = rng.q();
        let position = |q: &[f64; DOF]| -> Vector3<f64> {
            point_pose(&forward_kinematics(&robot, q), cell.link, &cell.pose).fixed_view::<3, 1>(0, 3).into_owned()
        };
        let j = point_jacobian(&forward_kinematics(&robot, &q), cell.link, &position(&q));
        let h = 1e-6;
        for l in 0..DOF {
            let (mut qp, mut qm) = (q, q);
            qp[l] += h;
            qm[l] -= h;
            let fd = (position(&qp) - position(&qm)) / (2.0 * h); // central difference, O(h^2)
            let col = j.fixed_view::<3, 1>(0, l).into_owned();
            prop_assert!((fd - col).norm() < 1e-8, "joint {}: fd {:?} vs J {:?}", l + 1, fd, col);
        }
    }
}
