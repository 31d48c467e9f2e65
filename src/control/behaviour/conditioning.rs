//! Output conditioning of the velocity command, always in this order (libfranka's): low-pass
//! filter, rate (acceleration) limit, finite check, per-joint velocity clamp, soft joint-position
//! limits. The last two are safety limits and always hold; the rate limit holds unless the
//! position limit had to act. The position-limit stage, [`limit_positions`], also conditions the
//! fault ramp's output (the pipeline's ramp to zero on a fault or a controlled stop).

use super::params::Limits;
use crate::model::DOF;

/// Which stages changed the command this tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Conditioned {
    pub rate_limited: bool,
    pub non_finite: bool,
    pub velocity_clamped: bool,
    pub position_limited: bool,
}

/// Filter state and the previous output.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Conditioner {
    pub limits: Limits,
    filtered: [f64; DOF],
    prev: [f64; DOF],
}

impl Conditioner {
    pub fn new(limits: Limits) -> Self {
        Self { limits, filtered: [0.0; DOF], prev: [0.0; DOF] }
    }

    /// Starts from the real robot's velocity (non-finite entries count as 0).
    pub fn reset(&mut self, qd: &[f64; DOF]) {
        let qd = core::array::from_fn(|j| if qd[j].is_finite() { qd[j] } else { 0.0 });
        self.filtered = qd;
        self.prev = qd;
    }

    /// The previous output.
    pub fn last(&self) -> [f64; DOF] {
        self.prev
    }

    /// Conditions `raw` for a robot at measured position `q`. Never returns a non-finite value and
    /// never more than `qd_max`; with q inside [q_min, q_max], q + dt qd stays inside too.
    pub fn apply(&mut self, raw: &[f64; DOF], q: &[f64; DOF], dt: f64) -> ([f64; DOF], Conditioned) {
        let l = &self.limits;
        let mut c = Conditioned::default();
        let dt = if dt.is_finite() && dt > 0.0 { dt } else { 1e-3 };
        // 1. low-pass filter (first order, exact discretisation)
        let alpha = 1.0 - (-2.0 * core::f64::consts::PI * l.filter_hz * dt).exp();
        let mut y = [0.0; DOF];
        for j in 0..DOF {
            self.filtered[j] += alpha * (raw[j] - self.filtered[j]);
            // 2. rate limit
            let step = l.accel_max[j] * dt;
            let d = self.filtered[j] - self.prev[j];
            let dl = d.clamp(-step, step);
            c.rate_limited |= dl != d;
            y[j] = self.prev[j] + dl;
        }
        // 3. finite check: a non-finite command (or state) is replaced by the previous command
        // decelerated at the rate limit; the filter restarts from it.
        let q_ok = q.iter().all(|v| v.is_finite());
        if y.iter().any(|v| !v.is_finite()) || !q_ok {
            c.non_finite = true;
            for j in 0..DOF {
                let step = l.accel_max[j] * dt;
                y[j] = self.prev[j] - self.prev[j].clamp(-step, step);
            }
            self.filtered = y;
        }
        for j in 0..DOF {
            // 4. per-joint velocity clamp
            let v = y[j].clamp(-l.qd_max[j], l.qd_max[j]);
            c.velocity_clamped |= v != y[j];
            y[j] = v;
        }
        // 5. soft joint-position limits
        if q_ok {
            c.position_limited = limit_positions(l, &mut y, q, dt);
        }
        self.prev = y;
        (y, c)
    }
}

/// The soft joint-position limit stage (stage 5 of [`Conditioner::apply`], and the fault ramp's
/// only stage, `pipeline`): for a robot at measured position `q`, each joint's velocity is at most
/// the speed from which it can still stop at `accel_max` before its limit, sqrt(2 a_max d), and
/// never takes it past the limit within one period, d / dt. Only moves towards a limit are cut,
/// never reversed or sped up (|result| <= |qd|, same sign); a joint already past a limit may only
/// move back. Returns whether it acted. `q` must be finite; a non-finite or non-positive `dt`
/// counts as 1 ms.
pub fn limit_positions(limits: &Limits, qd: &mut [f64; DOF], q: &[f64; DOF], dt: f64) -> bool {
    let l = limits;
    let dt = if dt.is_finite() && dt > 0.0 { dt } else { 1e-3 };
    let mut acted = false;
    for j in 0..DOF {
        let up = ((l.q_max[j] - q[j]).max(0.0) * 2.0 * l.accel_max[j]).sqrt().min((l.q_max[j] - q[j]) / dt);
        let down = ((q[j] - l.q_min[j]).max(0.0) * 2.0 * l.accel_max[j]).sqrt().min((q[j] - l.q_min[j]) / dt);
        let v = qd[j].min(up.max(0.0)).max(-down.max(0.0));
        acted |= v != qd[j];
        qd[j] = v;
    }
    acted
}
