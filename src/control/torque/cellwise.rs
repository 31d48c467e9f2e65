//! Cell-wise skin torque, Algorithm 2: the reference the component-wise form is checked against.

use nalgebra::{Matrix4, Vector4, Vector6};

use super::{Tau, contact_force};
use crate::model::jacobian::{point_jacobian, point_pose};
use crate::model::{DOF, Frames};
use crate::skin::Cell;

/// tau_i of one cell on link `k` with calibration `pose_k` = ^iT_k (Alg. 2, l. 8-16).
#[inline]
pub fn cell_torque_cellwise(frames: &Frames, k: usize, pose_k: &Matrix4<f64>, fz: f64) -> Tau {
    let k = k.clamp(1, DOF);
    let t_i0 = point_pose(frames, k, pose_k); // l. 9: ^iT_0 = ^kT_0 ^iT_k
    let f_bar = Vector4::new(0.0, 0.0, contact_force(fz), 0.0); // l. 10-11 (sign: see mod docs)
    let f_0 = t_i0 * f_bar; // l. 12
    let w_0 = Vector6::new(f_0.x, f_0.y, f_0.z, 0.0, 0.0, 0.0); // l. 13
    let p = t_i0.fixed_view::<3, 1>(0, 3).into_owned(); // l. 14: ^it_0
    let j = point_jacobian(frames, k, &p); // l. 15, eq. 3-4
    let tau = j.transpose() * w_0; // l. 16, eq. 2
    core::array::from_fn(|l| tau[l])
}

/// Alg. 2 over a whole table, with F_z,i already fused (Alg. 1): tau = sum of tau_i over cells
/// with F_z,i > 0. `frames` must be ^lT_0(q) (l. 1). Cells beyond `fz.len()` count as inactive.
pub fn cellwise_torque(frames: &Frames, cells: &[Cell], fz: &[f64]) -> Tau {
    let mut tau = [0.0; DOF];
    for (cell, &f) in cells.iter().zip(fz) {
        if f.is_nan() || f <= 0.0 {
            continue; // l. 5-7
        }
        let t = cell_torque_cellwise(frames, cell.link, &cell.pose, f);
        for (acc, t) in tau.iter_mut().zip(t) {
            *acc += t; // l. 17
        }
    }
    tau
}
