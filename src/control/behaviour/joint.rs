//! Joint control (second paper, Sec. IV-B): the second-order sliding-mode controller of eq. 9-14
//! with the time-varying gain K_p(t) of eq. 12.
//!
//! The regressor term Y_r Theta of eq. 9 is linear in the dynamic parameters Theta (masses, first
//! moments, inertias); for the model's nominal Theta its value is the inverse dynamics along the
//! reference, Y_r(q, qd, qd_r, qdd_r) Theta = M(q) qdd_r + C(q, qd) qd_r + G(q), with C the
//! Christoffel-symbol matrix (the one for which dM/dt - 2C is skew-symmetric). skind evaluates that
//! sum with the model (CRBA for M, two RNEA passes for the bilinear C(q, qd) qd_r, see
//! [`crate::model::dynamics::coriolis_bilinear_at`]) instead of building the 6 x 60 regressor: same
//! number, fewer operations. The G(q) part is supplied by the fused G controller (the gravity weight
//! of eq. 16), so [`JointControl::torque`] returns -K_d S_q + M qdd_r + C qd_r and eq. 9 is exactly
//! `joint + gravity` with both weights 1.

use nalgebra::{Matrix6, Vector6};

use super::params::JointGains;
use super::tbg;
use crate::model::DOF;
use crate::model::dynamics::{Dynamics, LinkState, coriolis_bilinear_at};

/// Desired joint trajectory (eq. 14-15): q_d, qd_d, qdd_d.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct JointReference {
    pub q_d: [f64; DOF],
    pub qd_d: [f64; DOF],
    pub qdd_d: [f64; DOF],
}

/// State of the sliding-mode controller: t_0, S(t_0) and the two integrals of eq. 11.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointControl {
    pub gains: JointGains,
    t0: Option<f64>,
    s0: [f64; DOF],
    i1: [f64; DOF],
    i2: [f64; DOF],
}

/// Intermediate values of one evaluation of the sliding-mode joint control (for logging and tests).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SlidingModeTerms {
    pub kp: f64,
    pub s_delta: [f64; DOF],
    pub s_q: [f64; DOF],
    pub qd_r: [f64; DOF],
    pub qdd_r: [f64; DOF],
}

impl JointControl {
    pub fn new(gains: JointGains) -> Self {
        Self { gains, t0: None, s0: [0.0; DOF], i1: [0.0; DOF], i2: [0.0; DOF] }
    }

    /// Forget t_0 and the integrals; the next call starts the controller again (t_0 = its t).
    pub fn restart(&mut self) {
        self.t0 = None;
        self.i1 = [0.0; DOF];
        self.i2 = [0.0; DOF];
    }

    /// Time since t_0 (0 before the first call).
    pub fn elapsed(&self, t: f64) -> f64 {
        self.t0.map_or(0.0, |t0| t - t0)
    }

    /// tau = -K_d S_q + M qdd_r + C(q, qd) qd_r (eq. 9 without its G(q) part, see the module doc),
    /// at the state (q, qd) whose poses are `s` and mass matrix `m`; integrates eq. 11 over `dt`
    /// unless `touched` (a touch is present, see `touch_threshold`: the integrals keep their
    /// values); `limit[j]` is +1 / -1 when joint j's torque or virtual robot was held at its upper
    /// / lower limit in the last period, 0 otherwise: then only the part of the update that would
    /// drive further into that limit is held (no wind-up against a limit the joint cannot pass,
    /// while the integrals may still unwind).
    #[allow(clippy::too_many_arguments)]
    pub fn torque(
        &mut self,
        t: f64,
        dt: f64,
        dynamics: &Dynamics,
        s: &LinkState,
        m: &Matrix6<f64>,
        q: &[f64; DOF],
        qd: &[f64; DOF],
        r: &JointReference,
        touched: bool,
        limit: &[f64; DOF],
    ) -> ([f64; DOF], SlidingModeTerms) {
        let g = self.gains;
        let dq: [f64; DOF] = core::array::from_fn(|j| q[j] - r.q_d[j]); // eq. 14
        let dqd: [f64; DOF] = core::array::from_fn(|j| qd[j] - r.qd_d[j]);
        let t0 = *self.t0.get_or_insert(t);
        let tau_t = t - t0;
        let (kp, kp_dot) = tbg::kp(tau_t, g.t_b, g.epsilon, g.delta); // eq. 12
        // Floor (ControlGains::kp_min): while it holds, K_p is constant.
        let (kp, kp_dot) = if kp < g.kp_min { (g.kp_min, 0.0) } else { (kp, kp_dot) };
        if tau_t == 0.0 {
            // S(t_0) = dqd(t_0) + K_p(t_0) dq(t_0) (eq. 13: S_delta(t_0) = 0, no reaching phase).
            // K_p(t_0) of eq. 12 is 0 (xi-dot(t_0) = 0), but the floor holds from t_0.
            self.s0 = core::array::from_fn(|j| dqd[j] + kp * dq[j]);
        }
        let decay = (-g.kappa * tau_t).exp();
        let mut terms = SlidingModeTerms { kp, ..Default::default() };
        let mut qdd_r = [0.0; DOF];
        for j in 0..DOF {
            let s_j = dqd[j] + kp * dq[j];
            let s_d = self.s0[j] * decay;
            let s_delta = s_j - s_d; // eq. 13
            let th = (g.mu * s_delta).tanh();
            // qd_r falls with the integrals (eq. 11): a negative S_delta raises qd_r, into an
            // upper limit; a positive one, into a lower limit.
            let hold = touched || limit[j] * s_delta < 0.0;
            if !hold {
                self.i1[j] += s_delta * dt;
                self.i2[j] += th * dt;
            }
            // eq. 11
            let qd_r = r.qd_d[j] - kp * dq[j] + s_d - g.k_i1[j] * self.i1[j] - g.k_i2[j] * self.i2[j];
            let (di1, di2) = if hold { (0.0, 0.0) } else { (s_delta, th) };
            qdd_r[j] = r.qdd_d[j] - kp_dot * dq[j] - kp * dqd[j] - g.kappa * s_d - g.k_i1[j] * di1 - g.k_i2[j] * di2;
            terms.s_delta[j] = s_delta;
            terms.qd_r[j] = qd_r;
            terms.s_q[j] = qd[j] - qd_r; // eq. 10
        }
        terms.qdd_r = qdd_r;
        let c_r = coriolis_bilinear_at(dynamics, s, qd, &terms.qd_r);
        let m_r = m * Vector6::from(qdd_r);
        let tau = core::array::from_fn(|j| -g.k_d[j] * terms.s_q[j] + m_r[j] + c_r[j]);
        (tau, terms)
    }
}
