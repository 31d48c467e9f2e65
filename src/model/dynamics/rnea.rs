//! Recursive Newton-Euler in base-frame coordinates.

use nalgebra::Vector3;

use super::{Dynamics, JointVec, LinkState};
use crate::model::robot::DOF;

/// tau = M(q) qdd + C(q, qd) qd (+ G(q) when `with_gravity`), at the poses in `s`.
///
/// Forward pass (link l+1 turns about the axis (o_l, z_l)): omega, omega-dot and the linear
/// acceleration of the frame origins; gravity enters as a base acceleration of -g. Backward pass:
/// the force F and the moment N (about o_l) that link l exerts on link l+1; tau = z_l . N.
pub fn rnea_at(d: &Dynamics, s: &LinkState, qd: &JointVec, qdd: &JointVec, with_gravity: bool) -> JointVec {
    let mut w = Vector3::zeros();
    let mut wd = Vector3::zeros();
    // Acceleration of o_0 (on the joint-1 axis, fixed in the base).
    let mut a = if with_gravity { -d.gravity } else { Vector3::zeros() };
    let mut f_inertial = [Vector3::zeros(); DOF];
    let mut n_inertial = [Vector3::zeros(); DOF];
    for l in 0..DOF {
        let z = s.z[l];
        let w_new = w + z * qd[l];
        wd = wd + z * qdd[l] + w.cross(&(z * qd[l]));
        w = w_new;
        // o_l lies on the joint axis, so it has the same acceleration on link l and link l+1.
        let rc = s.c[l] - s.o[l];
        let ac = a + wd.cross(&rc) + w.cross(&w.cross(&rc));
        let r = s.o[l + 1] - s.o[l];
        a = a + wd.cross(&r) + w.cross(&w.cross(&r));
        let i = &s.inertia[l];
        f_inertial[l] = ac * d.mass[l];
        // Moment about the centre of mass (Euler), moved to o_l below.
        n_inertial[l] = i * wd + w.cross(&(i * w));
    }
    let mut tau = [0.0; DOF];
    let mut f = Vector3::zeros();
    let mut n = Vector3::zeros();
    for l in (0..DOF).rev() {
        // Child force f acts at o_{l+1}; n is the child's moment about o_{l+1}.
        let n_l = n + (s.o[l + 1] - s.o[l]).cross(&f) + (s.c[l] - s.o[l]).cross(&f_inertial[l]) + n_inertial[l];
        f += f_inertial[l];
        n = n_l;
        tau[l] = s.z[l].dot(&n);
    }
    tau
}
