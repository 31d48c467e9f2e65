//! Composite-rigid-body algorithm in base-frame coordinates.

use nalgebra::{Matrix3, Matrix6, Vector3};

use super::{Dynamics, LinkState};
use crate::model::robot::DOF;

/// M(q) at the poses in `s`.
///
/// The composite body of links j+1..=6 has mass m, first moment h = sum m_l c_l and inertia about
/// the base origin I_O = sum (I_l + m_l (|c_l|^2 1 - c_l c_l^T)). Joint j's unit twist at the base
/// origin is (omega = z_j, v_O = o_j x z_j); the composite's momentum for it is
/// p = m v_O - h x omega, L_O = I_O omega + h x v_O, and M_ij (i <= j) = z_i . L_O + (o_i x z_i) . p.
pub fn mass_matrix_at(d: &Dynamics, s: &LinkState) -> Matrix6<f64> {
    let mut m_matrix = Matrix6::zeros();
    let mut mass = 0.0;
    let mut h = Vector3::zeros();
    let mut i_o = Matrix3::zeros();
    let v_o: [Vector3<f64>; DOF] = core::array::from_fn(|j| s.o[j].cross(&s.z[j]));
    for j in (0..DOF).rev() {
        let m = d.mass[j];
        let c = s.c[j];
        mass += m;
        h += c * m;
        i_o += s.inertia[j] + (Matrix3::identity() * c.norm_squared() - c * c.transpose()) * m;
        let (w, v) = (s.z[j], v_o[j]);
        let p = v * mass - h.cross(&w);
        let l_o = i_o * w + h.cross(&v);
        for i in 0..=j {
            let mij = s.z[i].dot(&l_o) + v_o[i].dot(&p);
            m_matrix[(i, j)] = mij;
            m_matrix[(j, i)] = mij;
        }
    }
    m_matrix
}
