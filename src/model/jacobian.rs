//! Geometric Jacobians of points on the arm (first paper, eq. 2-5).
//!
//! For a point p (base frame) rigidly attached to link k, row l of J^T (l = 1..=DOF) is
//! `j_l^T = [(^{l-1}z_0 x (p - ^{l-1}t_0))^T, ^{l-1}z_0^T]` for l <= k and 0 for l > k (eq. 3-4).
//! Here the Jacobian itself is returned (6 x DOF, rows 0..3 linear, 3..6 angular); J^T w is the
//! joint torque of a wrench w at p (eq. 2).

use nalgebra::{Matrix4, Matrix6, Vector3};

use super::kinematics::Frames;
use super::robot::DOF;

/// ^iT_0 = ^kT_0 ^iT_k (Alg. 2, l. 9): the pose of a frame on link `k` (1..=DOF) in the base frame.
#[inline]
pub fn point_pose(frames: &Frames, k: usize, pose_k: &Matrix4<f64>) -> Matrix4<f64> {
    frames.t[k] * pose_k
}

/// The geometric Jacobian (eq. 3-4) of the point `p` (base frame) on link `k` (1..=DOF; larger
/// values are taken as DOF): column l-1 = [^{l-1}z_0 x (p - ^{l-1}t_0); ^{l-1}z_0] for l <= k,
/// zero for l > k.
pub fn point_jacobian(frames: &Frames, k: usize, p: &Vector3<f64>) -> Matrix6<f64> {
    let mut j = Matrix6::zeros();
    for l in 1..=k.min(DOF) {
        let z = frames.z(l - 1); // ^{l-1}z_0, eq. 5
        let t = frames.origin(l - 1); // ^{l-1}t_0
        let lin = z.cross(&(p - t)); // eq. 3
        j.fixed_view_mut::<3, 1>(0, l - 1).copy_from(&lin);
        j.fixed_view_mut::<3, 1>(3, l - 1).copy_from(&z);
    }
    j
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{RobotModel, forward_kinematics};

    #[test]
    fn joints_after_k_do_not_move_the_point() {
        let f = forward_kinematics(&RobotModel::ur5(), &[0.1, -0.5, 0.7, 0.2, -0.3, 0.4]);
        let j = point_jacobian(&f, 3, &Vector3::new(0.1, 0.2, 0.3));
        for l in 3..DOF {
            assert_eq!(j.column(l).norm(), 0.0);
        }
        assert!(j.column(0).norm() > 0.0);
    }
}
