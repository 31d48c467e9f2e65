//! Rigid-body dynamics of a 6-joint standard-DH arm: G(q), C(q, qd) qd, M(q), inverse and
//! forward dynamics, on fixed-size types and without allocation.
//!
//! The second paper (Sec. III-B) derives M, C and G symbolically by Euler-Lagrange from the link
//! Jacobians. skind computes the same quantities numerically:
//! - [`rnea`]: recursive Newton-Euler, tau = M(q) qdd + C(q, qd) qd + G(q) in O(n), in base-frame
//!   coordinates (one forward pass of velocities/accelerations, one backward pass of forces);
//! - [`crba`]: the composite-rigid-body algorithm, M(q) in O(n^2);
//! - forward dynamics qdd = M^-1 (tau - C qd - G) with a fixed-size Cholesky factorisation.
//!
//! Every query first builds a [`LinkState`] (the world poses of joints, centres of mass and inertias
//! at q); callers that need several quantities at the same q build it once and use the `*_at`
//! functions.

// Joint-indexed loops read like the equations (tau_j, M_ij); iterator chains would hide that.
#![allow(clippy::needless_range_loop)]

mod crba;
mod rnea;

use nalgebra::{Matrix3, Matrix6, Vector3, Vector6};

use super::kinematics::dh_transform;
use super::robot::{DOF, DhJoint, RobotModel};

pub use crba::mass_matrix_at;
pub use rnea::rnea_at;

/// Joint-space vector.
pub type JointVec = [f64; DOF];

/// The rigid-body parameters of an arm, prepared for the algorithms (inertias as matrices).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dynamics {
    pub dh: [DhJoint; DOF],
    pub mass: [f64; DOF],
    /// Centre of mass of link l in DH frame l.
    pub com: [Vector3<f64>; DOF],
    /// Inertia of link l about its centre of mass, axes of DH frame l.
    pub inertia: [Matrix3<f64>; DOF],
    /// Gravity in the base frame [m/s^2].
    pub gravity: Vector3<f64>,
}

/// The kinematic state of every link at one q, in base-frame coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkState {
    /// z axis of frame l (l = 0..=5): the axis of joint l+1 (^lz_0).
    pub z: [Vector3<f64>; DOF],
    /// Origin of frame l, l = 0..=6 (^lt_0); joint l+1 turns about the line (o[l], z[l]).
    pub o: [Vector3<f64>; DOF + 1],
    /// Centre of mass of link l+1.
    pub c: [Vector3<f64>; DOF],
    /// Inertia of link l+1 about its centre of mass, base axes: R I R^T.
    pub inertia: [Matrix3<f64>; DOF],
}

impl Dynamics {
    /// Prepares the model's link data. Allocation-free.
    pub fn new(robot: &RobotModel) -> Self {
        let com = core::array::from_fn(|l| Vector3::from(robot.links[l].com));
        let inertia = core::array::from_fn(|l| {
            let [ixx, iyy, izz, ixy, ixz, iyz] = robot.links[l].inertia;
            Matrix3::new(ixx, ixy, ixz, ixy, iyy, iyz, ixz, iyz, izz)
        });
        Self {
            dh: robot.dh,
            mass: core::array::from_fn(|l| robot.links[l].mass),
            com,
            inertia,
            gravity: Vector3::from(robot.gravity),
        }
    }

    /// Poses of joints and links at q (one pass of standard-DH forward kinematics).
    pub fn link_state(&self, q: &JointVec) -> LinkState {
        let mut s = LinkState {
            z: [Vector3::zeros(); DOF],
            o: [Vector3::zeros(); DOF + 1],
            c: [Vector3::zeros(); DOF],
            inertia: [Matrix3::zeros(); DOF],
        };
        let mut t = nalgebra::Matrix4::<f64>::identity();
        for l in 0..DOF {
            s.z[l] = t.fixed_view::<3, 1>(0, 2).into_owned();
            s.o[l] = t.fixed_view::<3, 1>(0, 3).into_owned();
            t *= dh_transform(&self.dh[l], q[l]);
            let r: Matrix3<f64> = t.fixed_view::<3, 3>(0, 0).into_owned();
            let p: Vector3<f64> = t.fixed_view::<3, 1>(0, 3).into_owned();
            s.c[l] = p + r * self.com[l];
            s.inertia[l] = r * self.inertia[l] * r.transpose();
        }
        s.o[DOF] = t.fixed_view::<3, 1>(0, 3).into_owned();
        s
    }

    /// Inverse dynamics tau = M(q) qdd + C(q, qd) qd + G(q) (RNEA).
    pub fn inverse_dynamics(&self, q: &JointVec, qd: &JointVec, qdd: &JointVec) -> JointVec {
        rnea_at(self, &self.link_state(q), qd, qdd, true)
    }

    /// G(q): gravity torque, so that tau = G(q) holds the arm still.
    pub fn gravity_torque(&self, q: &JointVec) -> JointVec {
        rnea_at(self, &self.link_state(q), &[0.0; DOF], &[0.0; DOF], true)
    }

    /// C(q, qd) qd: Coriolis and centrifugal torque.
    pub fn coriolis(&self, q: &JointVec, qd: &JointVec) -> JointVec {
        rnea_at(self, &self.link_state(q), qd, &[0.0; DOF], false)
    }

    /// M(q), symmetric positive definite (CRBA).
    pub fn mass_matrix(&self, q: &JointVec) -> Matrix6<f64> {
        mass_matrix_at(self, &self.link_state(q))
    }

    /// Forward dynamics qdd = M(q)^-1 (tau - C(q, qd) qd - G(q)); `None` if M is not positive
    /// definite (only possible for a model without mass or with non-physical inertias).
    pub fn forward_dynamics(&self, q: &JointVec, qd: &JointVec, tau: &JointVec) -> Option<JointVec> {
        let s = self.link_state(q);
        let h = rnea_at(self, &s, qd, &[0.0; DOF], true);
        let m = mass_matrix_at(self, &s);
        let rhs = Vector6::from(*tau) - Vector6::from(h);
        let x = m.cholesky()?.solve(&rhs);
        Some(x.into())
    }

    /// Potential energy U(q) = -sum_l m_l g . c_l(q) (zero at the base origin).
    pub fn potential_energy(&self, q: &JointVec) -> f64 {
        let s = self.link_state(q);
        (0..DOF).map(|l| -self.mass[l] * self.gravity.dot(&s.c[l])).sum()
    }

    /// Kinetic energy T = 1/2 qd^T M(q) qd.
    pub fn kinetic_energy(&self, q: &JointVec, qd: &JointVec) -> f64 {
        let v = Vector6::from(*qd);
        0.5 * v.dot(&(self.mass_matrix(q) * v))
    }
}

/// C(q, qd) v with the Christoffel-symbol C: the symmetric bilinear form whose diagonal is
/// C(q, qd) qd, by polarisation: (Q(qd + v) - Q(qd - v)) / 4 with Q(x) = C(q, x) x.
/// This is the C for which dM/dt - 2C is skew-symmetric.
pub fn coriolis_bilinear_at(dynamics: &Dynamics, s: &LinkState, qd: &JointVec, v: &JointVec) -> JointVec {
    let plus: JointVec = core::array::from_fn(|i| qd[i] + v[i]);
    let minus: JointVec = core::array::from_fn(|i| qd[i] - v[i]);
    let a = rnea_at(dynamics, s, &plus, &[0.0; DOF], false);
    let b = rnea_at(dynamics, s, &minus, &[0.0; DOF], false);
    core::array::from_fn(|i| 0.25 * (a[i] - b[i]))
}
