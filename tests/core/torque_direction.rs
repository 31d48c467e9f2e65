//! Direction: the skin torque moves a touched point away from whatever touches it. For any
//! touched cell the Cartesian effect of tau at the cell, J_i J_i^T f_i (f_i the contact force),
//! points into the surface: negative along the outward normal ^iz_0.

use nalgebra::Vector3;
use proptest::prelude::*;
use skind::control::torque::{Algorithm, CellEvent, DataController, EventController};
use skind::model::jacobian::{point_jacobian, point_pose};
use skind::model::{DOF, RobotModel, forward_kinematics};

use crate::support::torque::*;

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    #[test]
    fn torque_pushes_the_touched_point_into_its_surface(seed in any::<u64>(), fz in 0.01f64..100.0) {
        let mut rng = Rng(seed);
        let robot = RobotModel::ur5();
        let cells = random_cells(&mut rng, 1);
        let cell = cells[0];
        let q = rng.q();
        let frames = forward_kinematics(&robot, &q);
        let pose = point_pose(&frames, cell.link, &cell.pose);
        let n: Vector3<f64> = pose.fixed_view::<3, 1>(0, 2).into_owned(); // outward normal ^iz_0
        let p: Vector3<f64> = pose.fixed_view::<3, 1>(0, 3).into_owned();
        let jv = point_jacobian(&frames, cell.link, &p).fixed_rows::<3>(0).into_owned();
        let jt_n = jv.transpose() * n;

        let th = zero_thresholds();
        let g = gains();
        let mut taus = Vec::new();
        for alg in [Algorithm::CellWise, Algorithm::ComponentWise] {
            let mut d = DataController::new(&robot, &cells, &th, &g, alg);
            d.set_fz(0, fz);
            taus.push(d.update(&q));
            let mut e = EventController::new(&robot, &cells, &th, &g, alg);
            e.update(&q);
            e.on_event(0, CellEvent::Force(fz / g.alpha_c));
            taus.push(e.tau());
        }
        for tau in taus {
            let tau = nalgebra::Vector6::from_column_slice(&tau);
            // tau = J_i^T f_i with the contact force f_i = -F_z n.
            let expected = jv.transpose() * (-fz * n);
            prop_assert!((tau - expected).norm() <= 1e-9 * (1.0 + expected.norm()));
            // Cartesian effect at the cell: J_i J_i^T f_i = J_v tau; along n it is -F_z |J_v^T n|^2.
            let along_n = (jv * tau).dot(&n);
            prop_assert!(along_n <= 0.0, "effect along the outward normal {along_n} > 0");
            prop_assert!((along_n + fz * jt_n.norm_squared()).abs() <= 1e-9 * (1.0 + fz * jt_n.norm_squared()));
            if jt_n.norm() > 1e-6 {
                prop_assert!(along_n < 0.0);
            }
        }
    }
}

/// A concrete case that can be checked by hand: cell 1 of config/minimal.toml (forearm, normal
/// +z of frame 3) at q = 0.
#[test]
fn minimal_config_cell_moves_inward() {
    let cfg = skind::config::load("config/minimal.toml").unwrap();
    let mut d =
        DataController::new(cfg.robot(), &cfg.skin().cells, &cfg.thresholds(), &cfg.gains(), Algorithm::ComponentWise);
    d.on_sample(0, 0.5, 0.0); // F_z = 40 * 0.5 = 20 N
    let q = [0.0, -1.0, 1.0, 0.0, 0.5, 0.0];
    let tau = d.update(&q);
    let frames = forward_kinematics(cfg.robot(), &q);
    let pose = point_pose(&frames, 3, &cfg.skin().cells[0].pose);
    let n: Vector3<f64> = pose.fixed_view::<3, 1>(0, 2).into_owned();
    let p: Vector3<f64> = pose.fixed_view::<3, 1>(0, 3).into_owned();
    let jv = point_jacobian(&frames, 3, &p).fixed_rows::<3>(0).into_owned();
    let v = jv * nalgebra::Vector6::from_column_slice(&tau);
    assert!(v.dot(&n) < -1.0, "{v:?} along {n:?}");
    assert_eq!(&tau[3..], &[0.0; DOF - 3]); // a forearm cell moves joints 1..=3 only
}
