//! Algorithm 1 of the first paper: fuse normalised force F_c and proximity F_p into the external
//! normal force F_z of a cell.

use super::{Gains, Thresholds};

/// Thresholds F_c,th, F_p,th, F_z,th and gains alpha_c, alpha_p of Alg. 1.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fusion {
    pub f_c_th: f64,
    pub f_p_th: f64,
    pub f_z_th: f64,
    pub alpha_c: f64,
    pub alpha_p: f64,
}

impl Fusion {
    pub fn new(th: &Thresholds, gains: &Gains) -> Self {
        Self { f_c_th: th.f_c_th, f_p_th: th.f_p_th, f_z_th: th.f_z_th, alpha_c: gains.alpha_c, alpha_p: gains.alpha_p }
    }

    /// Alg. 1. A value exactly at its threshold is kept (the paper zeroes only `< th`). A
    /// non-finite F_c or F_p counts as 0 (a broken channel must not poison the torque sum).
    #[inline]
    pub fn fz(&self, fc: f64, fp: f64) -> f64 {
        let fc = if fc.is_finite() && fc >= self.f_c_th { fc } else { 0.0 }; // Alg. 1, l. 1-3
        let fp = if fp.is_finite() && fp >= self.f_p_th { fp } else { 0.0 }; // l. 4-6
        let fz = self.alpha_c * fc + self.alpha_p * fp; // l. 7
        if fz.is_finite() && fz >= self.f_z_th { fz } else { 0.0 } // l. 8-10
    }
}
