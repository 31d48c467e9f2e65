//! Standard-DH forward kinematics on fixed-size types (first paper, eq. 5).

use nalgebra::{Matrix4, Vector3};

use super::robot::{DOF, DhJoint, RobotModel};

/// ^{l-1}T_l of one DH row at joint angle q.
#[inline]
pub fn dh_transform(j: &DhJoint, q: f64) -> Matrix4<f64> {
    let (st, ct) = (q + j.theta_offset).sin_cos();
    let (sa, ca) = j.alpha.sin_cos();
    Matrix4::new(
        ct,
        -st * ca,
        st * sa,
        j.a * ct, //
        st,
        ct * ca,
        -ct * sa,
        j.a * st, //
        0.0,
        sa,
        ca,
        j.d, //
        0.0,
        0.0,
        0.0,
        1.0,
    )
}

/// All frames ^lT_0, l = 0..=6 (index 0 is the identity base frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frames {
    pub t: [Matrix4<f64>; DOF + 1],
}

impl Default for Frames {
    fn default() -> Self {
        Self { t: [Matrix4::identity(); DOF + 1] }
    }
}

impl Frames {
    /// z axis of frame l in the base frame (^lz_0).
    #[inline]
    pub fn z(&self, l: usize) -> Vector3<f64> {
        self.t[l].fixed_view::<3, 1>(0, 2).into_owned()
    }
    /// Origin of frame l in the base frame (^lt_0).
    #[inline]
    pub fn origin(&self, l: usize) -> Vector3<f64> {
        self.t[l].fixed_view::<3, 1>(0, 3).into_owned()
    }
}

/// Fills `frames` with ^lT_0(q) for every l (no allocation).
#[allow(clippy::needless_range_loop)] // l indexes dh, q and t in step
pub fn forward_kinematics_into(robot: &RobotModel, q: &[f64; DOF], frames: &mut Frames) {
    frames.t[0] = Matrix4::identity();
    for l in 0..DOF {
        frames.t[l + 1] = frames.t[l] * dh_transform(&robot.dh[l], q[l]);
    }
}

/// ^lT_0(q) for every l.
pub fn forward_kinematics(robot: &RobotModel, q: &[f64; DOF]) -> Frames {
    let mut f = Frames::default();
    forward_kinematics_into(robot, q, &mut f);
    f
}
