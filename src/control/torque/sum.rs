//! A drift-free running torque sum for the incremental updates of Alg. 5 (l. 30, 36).
//!
//! `tau := tau - tau_i + tau_i'` repeated 10^7 times in plain f64 accumulates rounding error.
//! Each component is kept as a Neumaier (improved Kahan-Babuska) compensated sum `s + c`: the
//! error of every addition is captured exactly in `c`, so the total error after n updates is
//! bounded by about 2u|tau| + n u^2 sum|x| (u = 2^-53) instead of n u sum|x|. The event controller
//! also re-sums from scratch from the per-cell torques at every joint event and resets to exact 0 when
//! no cell is active, which clears any residue. tests/core/torque_drift.rs checks 10^7 events.

use super::Tau;
use crate::model::DOF;

/// Compensated per-component sum.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TorqueSum {
    s: Tau,
    c: Tau,
}

impl TorqueSum {
    /// Exact zero.
    pub fn clear(&mut self) {
        *self = Self::default();
    }

    /// tau := x exactly (compensation 0), e.g. after a fresh re-sum.
    pub fn set(&mut self, x: &Tau) {
        *self = Self { s: *x, c: [0.0; DOF] };
    }

    /// tau := tau + x (Neumaier).
    #[inline]
    pub fn add(&mut self, x: &Tau) {
        for l in 0..DOF {
            let (s, x) = (self.s[l], x[l]);
            let t = s + x;
            self.c[l] += if s.abs() >= x.abs() { (s - t) + x } else { (x - t) + s };
            self.s[l] = t;
        }
    }

    /// tau := tau - x.
    #[inline]
    pub fn sub(&mut self, x: &Tau) {
        self.add(&x.map(|v| -v));
    }

    /// The current sum.
    #[inline]
    pub fn value(&self) -> Tau {
        core::array::from_fn(|l| self.s[l] + self.c[l])
    }
}
