//! The time-varying gain K_p(t) of eq. 12, driven by the C2 spline xi(t).

/// xi(t) with its first two derivatives: the quintic 10 s^3 - 15 s^4 + 6 s^5, s = (t - t_0) / t_b,
/// rising from xi(t_0) = 0 to xi(t_b) = 1 with xi-dot and xi-ddot zero at both ends (C2 on the
/// whole time axis: constant 0 before t_0, constant 1 after t_b).
#[inline]
pub fn xi(tau: f64, t_b: f64) -> (f64, f64, f64) {
    if tau <= 0.0 {
        return (0.0, 0.0, 0.0);
    }
    if tau >= t_b {
        return (1.0, 0.0, 0.0);
    }
    let s = tau / t_b;
    let x = s * s * s * (10.0 + s * (-15.0 + 6.0 * s));
    let xd = 30.0 * s * s * (1.0 - s) * (1.0 - s) / t_b;
    let xdd = 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s) / (t_b * t_b);
    (x, xd, xdd)
}

/// K_p(t) = (1 + epsilon) xi-dot / ((1 - xi) + delta) (eq. 12) and its time derivative.
#[inline]
pub fn kp(tau: f64, t_b: f64, epsilon: f64, delta: f64) -> (f64, f64) {
    let (x, xd, xdd) = xi(tau, t_b);
    let den = 1.0 - x + delta;
    let k = (1.0 + epsilon) * xd / den;
    let kd = (1.0 + epsilon) * (xdd * den + xd * xd) / (den * den);
    (k, kd)
}
