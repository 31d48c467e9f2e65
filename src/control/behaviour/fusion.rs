//! Control fusion (second paper, eq. 16): tau_sum = w_s tau_skin + sum_k w_k tau_k.

use super::params::Weights;
use crate::model::DOF;

/// The controllers' outputs of one tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Contributions {
    pub skin: [f64; DOF],
    pub joint: [f64; DOF],
    pub gravity: [f64; DOF],
    pub damping: [f64; DOF],
}

/// eq. 16.
#[inline]
pub fn fuse(w: &Weights, c: &Contributions) -> [f64; DOF] {
    core::array::from_fn(|j| {
        w.skin * c.skin[j] + w.joint * c.joint[j] + w.gravity * c.gravity[j] + w.damping * c.damping[j]
    })
}
