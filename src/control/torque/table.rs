//! What both controllers hold per cell, built once from the cell table.

use nalgebra::Matrix4;

use super::cellwise::cell_torque_cellwise;
use super::component::{CellTerms, JointTerms, cell_torque_componentwise};
use super::{Algorithm, Tau};
use crate::model::Frames;
use crate::skin::Cell;

#[derive(Debug, Clone, PartialEq)]
pub(super) struct CellTable {
    pub algorithm: Algorithm,
    /// Static parts (eq. 16), index i.
    pub terms: Vec<CellTerms>,
    /// ^iT_k, kept only for Alg. 2 (empty for the component-wise algorithm).
    pub poses: Vec<Matrix4<f64>>,
}

impl CellTable {
    pub fn new(cells: &[Cell], algorithm: Algorithm) -> Self {
        let poses = match algorithm {
            Algorithm::CellWise => cells.iter().map(|c| c.pose).collect(),
            Algorithm::ComponentWise => Vec::new(),
        };
        Self { algorithm, terms: cells.iter().map(CellTerms::new).collect(), poses }
    }

    pub fn len(&self) -> usize {
        self.terms.len()
    }

    /// tau_i of cell i (i < len) with F_z,i = fz.
    #[inline]
    pub fn torque(&self, frames: &Frames, joints: &JointTerms, i: usize, fz: f64) -> Tau {
        let cell = &self.terms[i];
        match self.algorithm {
            Algorithm::ComponentWise => cell_torque_componentwise(joints, cell, fz),
            Algorithm::CellWise => cell_torque_cellwise(frames, cell.k, &self.poses[i], fz),
        }
    }
}
