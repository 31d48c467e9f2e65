//! The discrete braking curve of the soft joint-position limits: how fast a joint may move
//! towards a limit and still stop at it, on the robot's own time grid.
//!
//! The arm takes one velocity per period and moves by it (q_{k+1} = q_k + dt v_{k+1}, speedj's
//! update), and a command slows by at most a dt per period. From a speed v the shortest stop is
//! v, v - a dt, v - 2 a dt, ..., down to the last positive step, a distance
//!
//! ```text
//! D(v) = a dt^2 (m + 1) (x - m / 2),   x = v / (a dt),   m = floor(x)
//! ```
//!
//! (the period at v itself included, so D(v) >= dt v). D is piecewise linear in v with knots at
//! whole multiples of a dt, where it equals a dt^2 x (x + 1) / 2; between them it lies above that
//! parabola by up to a dt^2 / 8. [`stop_speed`] inverts D exactly; the continuous sqrt(2 a d) lies
//! above it (by about a dt / 2 far from the limit, relatively more near it), so a joint held to
//! sqrt(2 a d) cannot stop in time at a.
//!
//! The measured position trails the commands: each command acts from the next period (speedj) or
//! one later (it reached the controller late), and the reported q may trail the arm's motion by a
//! known number of periods (`[control.limits] lag_periods`: a real UR's actual_q behind its
//! target_q). [`InFlight`] keeps the commands the measured q may not show yet; [`approach_speed`]
//! caps the next command so that the arm can stop at the limit whichever of the two timings
//! holds, and the next period's cap is never more than a dt below this one.

use crate::model::DOF;

/// The longest lag of the measured position behind the commanded motion the soft limits count
/// (`[control.limits] lag_periods`) [control periods].
pub const MAX_LAG_PERIODS: usize = 16;

/// The largest speed v >= 0 with D(v) <= `d`: the joint may move at v for the coming period and
/// still stop within `d` [rad] by slowing at most `a` [rad/s^2] per period of `dt` [s]. 0 for
/// `d <= 0` or `a <= 0`; d / dt for an infinite `a`; infinite for an infinite `d`. `dt` must be
/// finite and positive.
pub fn stop_speed(d: f64, a: f64, dt: f64) -> f64 {
    if !(d > 0.0 && a > 0.0) {
        return 0.0;
    }
    let step = a * dt; // speed lost per period
    let unit = step * dt; // a dt^2: the distance of one period at speed a dt
    if !unit.is_finite() {
        return d / dt;
    }
    let x = d / unit;
    if !x.is_finite() {
        return f64::INFINITY;
    }
    // m: the whole periods of braking, the largest m with D(m a dt) = m (m + 1) / 2 <= x.
    let mut m = (((1.0 + 8.0 * x).sqrt() - 1.0) * 0.5).floor();
    if (m + 1.0) * (m + 2.0) * 0.5 <= x {
        m += 1.0;
    }
    if m > 0.0 && m * (m + 1.0) * 0.5 > x {
        m -= 1.0;
    }
    // On that segment D is linear: x = (m + 1)(v / (a dt) - m / 2).
    (x / (m + 1.0) + 0.5 * m) * step
}

/// The largest speed towards a limit that keeps a stop at it within `a`, for a joint `d` [rad]
/// from it (measured) and `sent` [rad/s] the commands sent before, newest first, `dir` the
/// limit's side (+1 above, -1 below: `dir * sent[i]` is the part towards it): `sent[0]` the
/// previous command, `sent.len() - 1` the reported
/// position's lag in periods (`lag_periods`). The commands `sent[1..]` have moved the arm since
/// the measurement; `sent[0]` may have too (a command applied a period late) or not (on time).
///
/// With the worst case first, the position this command starts from, P = q + dt sum(sent), the
/// cap v must satisfy D(v) <= d - dt sum(sent) - R, where R covers what P would be off by if the
/// commands arrived on time after all: then each later period's P grows by dt v plus one rise of
/// the history, R = dt sum_i (sent[i] - sent[i + 1])^+ + dt (v - sent[0])^+ (v's own rise
/// included). Solved for v:
///
/// - Slowing down or holding (v <= sent[0]): `stop_speed(d')`, d' = d - dt sum(sent) - R_past.
/// - Speeding up (v > sent[0]): D(v) + dt v <= d' + dt sent[0], i.e.
///   `stop_speed(d' + dt sent[0] + a dt^2) - a dt` (D(v + a dt) = D(v) + dt (v + a dt)).
///
/// Either way, whether the robot applies each command on time or a period late, the cap of the
/// next period is at least this result less a dt, and the arm's position never passes the limit
/// (docs/behaviours.md, "Output conditioning"). Commands away from the limit count as 0.
pub fn approach_speed(d: f64, sent: &[f64], dir: f64, a: f64, dt: f64) -> f64 {
    let towards = |v: f64| if v.is_finite() { (dir * v).max(0.0) } else { 0.0 };
    let prev = sent.first().map_or(0.0, |v| towards(*v));
    let mut moved = 0.0;
    let mut rises = 0.0;
    for (i, v) in sent.iter().enumerate() {
        let v = towards(*v);
        moved += v;
        if let Some(older) = sent.get(i + 1) {
            rises += (v - towards(*older)).max(0.0);
        }
    }
    let room = d - dt * (moved + rises);
    let hold = stop_speed(room, a, dt);
    if hold <= prev { hold } else { (stop_speed(room + dt * prev + a * dt * dt, a, dt) - a * dt).clamp(prev, hold) }
}

/// The commands sent in the last `lag_periods + 1` periods, newest first, per joint: the ones a
/// measured position may not show yet. Fixed storage, no allocation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InFlight {
    sent: [[f64; MAX_LAG_PERIODS + 1]; DOF],
    len: usize,
}

impl InFlight {
    /// Keeps `lag_periods + 1` commands (at most [`MAX_LAG_PERIODS`] + 1), all zero at first.
    pub fn new(lag_periods: usize) -> Self {
        Self { sent: [[0.0; MAX_LAG_PERIODS + 1]; DOF], len: lag_periods.min(MAX_LAG_PERIODS) + 1 }
    }

    /// Every kept command becomes `qd` (a robot found moving at qd was commanded qd).
    pub fn fill(&mut self, qd: &[f64; DOF]) {
        for (s, v) in self.sent.iter_mut().zip(qd) {
            *s = [if v.is_finite() { *v } else { 0.0 }; MAX_LAG_PERIODS + 1];
        }
    }

    /// A new command was sent.
    pub fn push(&mut self, qd: &[f64; DOF]) {
        for (s, v) in self.sent.iter_mut().zip(qd) {
            s.copy_within(0..self.len - 1, 1);
            s[0] = *v;
        }
    }

    /// Joint `j`'s kept commands, newest first.
    pub fn joint(&self, j: usize) -> &[f64] {
        &self.sent[j][..self.len]
    }

    /// The newest command.
    pub fn last(&self) -> [f64; DOF] {
        core::array::from_fn(|j| self.sent[j][0])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// D(v) by summing the braking steps.
    fn distance(v: f64, a: f64, dt: f64) -> f64 {
        let mut s = 0.0;
        let mut v = v;
        while v > 0.0 {
            s += dt * v;
            v -= a * dt;
        }
        s
    }

    #[test]
    fn stop_speed_inverts_the_stepped_braking_distance() {
        let (a, dt) = (4.0, 0.002);
        let unit = a * dt * dt;
        // On the knots: m periods of a dt, D = m (m + 1) / 2 a dt^2.
        for m in [1.0, 2.0, 7.0, 125.0] {
            let v = stop_speed(m * (m + 1.0) / 2.0 * unit, a, dt);
            assert!((v - m * a * dt).abs() < 1e-12, "m = {m}: {v}");
        }
        // Between them, exactly: D(stop_speed(d)) = d.
        for d in [1e-7, 1.6e-5, 2.5e-5, 1e-3, 0.0123, 0.3, 2.0] {
            let v = stop_speed(d, a, dt);
            let back = distance(v, a, dt);
            assert!((back - d).abs() <= 1e-12 + 1e-9 * d, "d = {d}: v = {v}, D(v) = {back}");
            // Below the parabola's a dt (sqrt(1/4 + 2 d / (a dt^2)) - 1/2) and sqrt(2 a d).
            let parabola = a * dt * ((0.25 + 2.0 * d / unit).sqrt() - 0.5);
            assert!(v <= parabola + 1e-12 && v < (2.0 * a * d).sqrt(), "d = {d}: {v} vs {parabola}");
        }
        assert_eq!(stop_speed(0.0, a, dt), 0.0);
        assert_eq!(stop_speed(-1.0, a, dt), 0.0);
        assert_eq!(stop_speed(1.0, 0.0, dt), 0.0);
        assert_eq!(stop_speed(f64::NAN, a, dt), 0.0);
        assert_eq!(stop_speed(1e-3, f64::INFINITY, dt), 1e-3 / dt);
        assert_eq!(stop_speed(f64::INFINITY, a, dt), f64::INFINITY);
    }

    #[test]
    fn approach_speed_keeps_the_next_cap_within_a_dt() {
        let (a, dt) = (4.0, 0.002);
        for d in [1e-6, 3e-5, 4e-4, 0.01, 0.2] {
            for prev in [0.0, 0.001, 0.01, 0.05, 0.2, 1.0] {
                let v = approach_speed(d, &[prev], 1.0, a, dt);
                assert!(v >= 0.0 && dt * (prev + v) <= d + 1e-15 || v == 0.0, "d {d} prev {prev}: {v}");
                // Late (the joint moved dt prev) and on time (it moved dt v): the next cap is
                // at least v - a dt.
                for moved in [dt * prev, dt * v] {
                    let next = approach_speed(d - moved, &[v], 1.0, a, dt);
                    assert!(next >= v - a * dt - 1e-12, "d {d} prev {prev} v {v}: next {next}");
                }
            }
        }
        // Commands away from the limit give no room; no history is a joint at rest.
        let at_rest = approach_speed(0.01, &[0.0], 1.0, a, dt);
        assert_eq!(approach_speed(0.01, &[-1.0], 1.0, a, dt), at_rest);
        assert_eq!(approach_speed(0.01, &[], 1.0, a, dt), at_rest);
        // A lower limit reads the commands mirrored.
        assert_eq!(approach_speed(0.01, &[-0.3, -0.2], -1.0, a, dt), approach_speed(0.01, &[0.3, 0.2], 1.0, a, dt));
    }

    /// With a lag of L periods, the cap counts the L + 1 newest commands as moved and keeps a
    /// margin of dt times each rise among them.
    #[test]
    fn approach_speed_counts_the_commands_in_flight() {
        let (a, dt) = (4.0, 0.002);
        let d = 0.03; // close enough that the cap is below 0.5 rad/s: slowing down
        let steady = approach_speed(d, &[0.5, 0.5, 0.5], 1.0, a, dt);
        assert!((steady - stop_speed(d - dt * 1.5, a, dt)).abs() < 1e-12, "{steady}");
        let rose = approach_speed(d, &[0.5, 0.492, 0.484], 1.0, a, dt);
        let moved = 0.5 + 0.492 + 0.484;
        let rises = 0.016;
        assert!((rose - stop_speed(d - dt * (moved + rises), a, dt)).abs() < 1e-12, "{rose}");
    }

    #[test]
    fn in_flight_keeps_the_last_commands_newest_first() {
        let mut f = InFlight::new(2);
        f.push(&[1.0; DOF]);
        f.push(&[2.0; DOF]);
        assert_eq!(f.joint(3), &[2.0, 1.0, 0.0]);
        f.push(&[3.0; DOF]);
        f.push(&[4.0; DOF]);
        assert_eq!(f.joint(0), &[4.0, 3.0, 2.0]);
        assert_eq!(f.last(), [4.0; DOF]);
        f.fill(&[0.5, f64::NAN, 0.0, 0.0, 0.0, 0.0]);
        assert_eq!((f.joint(0), f.joint(1)), (&[0.5; 3][..], &[0.0; 3][..]));
        assert_eq!(InFlight::new(99).joint(0).len(), MAX_LAG_PERIODS + 1);
    }
}
