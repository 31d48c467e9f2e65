//! G & D control (second paper, Sec. IV-D): gravity compensation and joint damping.

use crate::model::DOF;

/// tau = G(q) (the gravity torque, computed by the model).
#[inline]
pub fn gravity_compensation(g: &[f64; DOF]) -> [f64; DOF] {
    *g
}

/// tau = -D qd with D diagonal.
#[inline]
pub fn damping(d: &[f64; DOF], qd: &[f64; DOF]) -> [f64; DOF] {
    core::array::from_fn(|j| -d[j] * qd[j])
}
