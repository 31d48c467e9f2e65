//! Spline joint control (second paper, Sec. IV-C): the quintic trajectory of eq. 15.

use crate::model::DOF;

/// Desired position, velocity and acceleration of eq. 15 at time `tau` after the start, from q_i to
/// q_g in t_f: q_d = a_1 (q_g - q_i) + q_i, qd_d = a_2 (q_g - q_i), qdd_d = a_3 (q_g - q_i), with
/// r = tau / t_f clamped to [0, 1] (before the start the spline rests at q_i, after t_f at q_g).
pub fn quintic(q_i: &[f64; DOF], q_g: &[f64; DOF], t_f: f64, tau: f64) -> ([f64; DOF], [f64; DOF], [f64; DOF]) {
    let (a1, a2, a3) = if tau <= 0.0 {
        (0.0, 0.0, 0.0)
    } else if tau >= t_f {
        (1.0, 0.0, 0.0)
    } else {
        let r = tau / t_f;
        let (r2, r3) = (r * r, r * r * r);
        (
            10.0 * r3 - 15.0 * r3 * r + 6.0 * r3 * r2,
            (30.0 * r2 - 60.0 * r3 + 30.0 * r2 * r2) / t_f,
            (60.0 * r - 180.0 * r2 + 120.0 * r3) / (t_f * t_f),
        )
    };
    let dq: [f64; DOF] = core::array::from_fn(|j| q_g[j] - q_i[j]);
    (
        core::array::from_fn(|j| a1 * dq[j] + q_i[j]),
        core::array::from_fn(|j| a2 * dq[j]),
        core::array::from_fn(|j| a3 * dq[j]),
    )
}
