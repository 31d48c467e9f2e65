//! Component-wise skin torque (eq. 11-21): the Jacobian torque split into per-cell static parts,
//! per-joint parts and their combination.
//!
//! tau_{l,i} = [^{l-1}z_0^T ^ic_0 - ^iz_{r,0}^T ^{l-1}c_0] F_{z,i} for l <= k (eq. 20-21), with
//! ^ic_0 = ^kA_0 ^ic_k - ^kB_0 ^iz_k (eq. 13) and ^iz_{r,0} = ^kR_0 ^iz_k (eq. 17). The bracket
//! equals (^{l-1}z_0 x (^it_0 - ^{l-1}t_0))^T ^iz_0, row l of eq. 3 applied to the unit normal.

use nalgebra::{Matrix3, Vector3};

use super::{Tau, contact_force};
use crate::model::{DOF, Frames};
use crate::skin::Cell;

/// Static per-cell parts, computed once from the calibration ^iT_k.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CellTerms {
    /// Link k (1..=DOF) the cell is on (its last active joint).
    pub k: usize,
    /// ^ic_k = ^iz_k x ^it_k (eq. 16).
    pub c_k: Vector3<f64>,
    /// ^iz_k, the outward normal in link frame k.
    pub z_k: Vector3<f64>,
}

impl CellTerms {
    /// From a cell of the table; a link outside 1..=DOF is clamped into it (the config
    /// validation already rejects such links).
    pub fn new(cell: &Cell) -> Self {
        let z_k = cell.normal();
        Self { k: cell.link.clamp(1, DOF), c_k: z_k.cross(&cell.translation()), z_k }
    }
}

/// Per-joint parts, recomputed only when q changes (and, in event mode, when k_max grows or a
/// joint becomes active). Index `l - 1` holds the terms of frame l-1 (eq. 19) and index `k - 1`
/// those of frame k (eq. 14, 15, 18).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointTerms {
    /// ^{l-1}z_0, l = 1..=DOF.
    pub z: [Vector3<f64>; DOF],
    /// ^{l-1}c_0 = ^{l-1}z_0 x ^{l-1}t_0 (eq. 19).
    pub c: [Vector3<f64>; DOF],
    /// ^kA_0 = (^kz_0 x ^ky_0, ^kx_0 x ^kz_0, ^ky_0 x ^kx_0) (eq. 14), k = 1..=DOF.
    pub a: [Matrix3<f64>; DOF],
    /// ^kB_0 = (^kx_0 x ^kt_0, ^ky_0 x ^kt_0, ^kz_0 x ^kt_0) (eq. 15).
    pub b: [Matrix3<f64>; DOF],
    /// ^kR_0 = (^kx_0, ^ky_0, ^kz_0) (eq. 18).
    pub r: [Matrix3<f64>; DOF],
}

impl Default for JointTerms {
    fn default() -> Self {
        Self {
            z: [Vector3::zeros(); DOF],
            c: [Vector3::zeros(); DOF],
            a: [Matrix3::zeros(); DOF],
            b: [Matrix3::zeros(); DOF],
            r: [Matrix3::zeros(); DOF],
        }
    }
}

impl JointTerms {
    /// Axis terms of joint l (1..=DOF): ^{l-1}z_0 and ^{l-1}c_0 (eq. 19).
    #[inline]
    pub fn update_axis(&mut self, frames: &Frames, l: usize) {
        let (z, t) = (frames.z(l - 1), frames.origin(l - 1));
        self.z[l - 1] = z;
        self.c[l - 1] = z.cross(&t); // eq. 19
    }

    /// Link terms of joint k (1..=DOF): ^kA_0, ^kB_0, ^kR_0 (eq. 14, 15, 18).
    #[inline]
    pub fn update_link(&mut self, frames: &Frames, k: usize) {
        let m = &frames.t[k];
        let x: Vector3<f64> = m.fixed_view::<3, 1>(0, 0).into_owned();
        let y: Vector3<f64> = m.fixed_view::<3, 1>(0, 1).into_owned();
        let z: Vector3<f64> = m.fixed_view::<3, 1>(0, 2).into_owned();
        let t: Vector3<f64> = m.fixed_view::<3, 1>(0, 3).into_owned();
        self.a[k - 1] = Matrix3::from_columns(&[z.cross(&y), x.cross(&z), y.cross(&x)]); // eq. 14
        self.b[k - 1] = Matrix3::from_columns(&[x.cross(&t), y.cross(&t), z.cross(&t)]); // eq. 15
        self.r[k - 1] = Matrix3::from_columns(&[x, y, z]); // eq. 18
    }

    /// All axis and link terms (Alg. 4 l. 3-5).
    pub fn update_all(&mut self, frames: &Frames) {
        for l in 1..=DOF {
            self.update_axis(frames, l);
            self.update_link(frames, l);
        }
    }
}

/// tau_i of one cell, eq. 13, 17, 20-21: entries l > k are 0. Needs the axis terms of joints
/// 1..=k and the link terms of k to be current.
#[inline]
pub fn cell_torque_componentwise(j: &JointTerms, cell: &CellTerms, fz: f64) -> Tau {
    let k = cell.k;
    let c_0 = j.a[k - 1] * cell.c_k - j.b[k - 1] * cell.z_k; // eq. 13
    let z_r0 = j.r[k - 1] * cell.z_k; // eq. 17
    let f = contact_force(fz);
    // eq. 20 for every l, then eq. 21 keeps l <= k: branch-free, so the compiler can vectorise.
    core::array::from_fn(|l| if l < k { (j.z[l].dot(&c_0) - z_r0.dot(&j.c[l])) * f } else { 0.0 })
}
