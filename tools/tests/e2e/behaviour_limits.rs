//! The joint controller near the limits (the tenth session's review of the behaviours): a start
//! inside the position_margin band, a spline faster than the velocity clamp, and a configured q_d
//! away from the start pose. Deterministic, 500 Hz, on the simulated speedj arm of tests/common.
#![allow(clippy::needless_range_loop)] // joint-indexed math

use crate::support::closed_loop::*;
use skind::control::behaviour::{BehaviourFlags, JointControl, JointReference};
use skind::model::RobotModel;
use skind::model::dynamics::Dynamics;

const TWO_PI: f64 = 2.0 * core::f64::consts::PI;

/// The base starts 0.02 rad from its joint limit, inside the 0.05 rad position_margin band. The
/// default q_d (the start pose) used to stay there, outside the soft limits the virtual robot is
/// held inside: the joint controller's integrals wound up against the limit (377 N m after 20 s),
/// tau_sum sat at tau_max, and a 20 N m push moved the base 0 rad. Now q_d lies inside the soft
/// limits and the integrals stop while a joint is held at a limit: the joint stays compliant.
#[test]
fn a_start_in_the_position_margin_band_keeps_the_joint_compliant() {
    let _turn = crate::support::shared_machine();
    let cfg = config();
    let mut b = behaviour(&section("joint-compliant"));
    let mut q = q0();
    q[0] = TWO_PI - 0.02;
    let mut robot = UrSim::new(q);
    b.reset(&robot.q, &robot.qd);
    let mut peak_joint: f64 = 0.0;
    let mut t = 0.0;
    for _ in 0..10_000 {
        let cmd = step(&mut b, &mut robot, t, &[0.0; 6]);
        peak_joint = peak_joint.max(cmd.contributions.joint[0].abs());
        t += DT;
    }
    assert!(b.q_d()[0] <= TWO_PI - 0.05 + 1e-12, "q_d {} outside the soft limit", b.q_d()[0]);
    assert!(peak_joint < 20.0, "the joint controller wound up: {peak_joint:.1} N m");
    // A 20 N m push away from the limit (negative on the base) for 1 s moves it.
    let q_before = robot.q[0];
    for _ in 0..500 {
        step(&mut b, &mut robot, t, &[-20.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        t += DT;
    }
    let moved = q_before - robot.q[0];
    assert!(moved > 0.05, "a 20 N m push moved the base {moved:.4} rad");
    let _ = cfg;
}

/// joint-spline asked for 1 rad in 1 s: the quintic's peak speed (1.88 rad/s) is above the
/// 1 rad/s velocity clamp of the virtual robot. The integrals wound up while it was held back and
/// the arm overshot the goal by 25 %. With no wind-up on a limited joint it stays within 2 %.
#[test]
fn a_spline_faster_than_the_velocity_clamp_does_not_overshoot() {
    let _turn = crate::support::shared_machine();
    for (delta, t_f) in [(1.0, 1.0), (1.5, 1.0), (0.7, 0.8)] {
        let mut control = section("joint-spline");
        let q_g: [f64; 6] = core::array::from_fn(|j| q0()[j] + if j == 0 || j == 5 { delta } else { 0.0 });
        control.q_g = Some(q_g);
        control.t_f = t_f;
        let mut b = behaviour(&control);
        let mut robot = UrSim::new(q0());
        b.reset(&robot.q, &robot.qd);
        let (mut over, mut limited) = (0.0f64, 0);
        for k in 0..5000 {
            let cmd = step(&mut b, &mut robot, k as f64 * DT, &[0.0; 6]);
            limited += usize::from(cmd.flags.contains(BehaviourFlags::VIRTUAL_LIMITED));
            for j in [0, 5] {
                over = over.max((robot.q[j] - q_g[j]) / delta);
            }
        }
        assert!(limited > 100, "the case must hit the clamp: {limited} limited ticks");
        assert!(over < 0.02, "{delta} rad in {t_f} s overshot by {:.1} %", over * 100.0);
        for j in [0, 5] {
            assert!((robot.q[j] - q_g[j]).abs() < 0.01, "joint {j} not at the goal: {}", robot.q[j] - q_g[j]);
        }
    }
}

/// Eq. 13 builds S_d so that S_delta(t_0) = 0. With the kp_min floor in force from t_0, S(t_0)
/// must include kp_min dq(t_0); it used to assume K_p(t_0) = 0, so a configured q_d away from the
/// start pose began with a step (84 N m at once for 0.5 rad) instead of the time-base generator's
/// smooth start.
#[test]
fn s_delta_starts_at_zero_with_the_kp_floor() {
    let _turn = crate::support::shared_machine();
    let d = Dynamics::new(&RobotModel::ur5());
    let q = q0();
    let s = d.link_state(&q);
    let m = d.mass_matrix(&q);
    let gains: skind::control::behaviour::JointGains = (&skind::config::ControlGains::default()).into();
    assert!(gains.kp_min > 0.0);
    let mut jc = JointControl::new(gains);
    let mut q_d = q;
    q_d[0] += 0.5;
    let r = JointReference { q_d, ..Default::default() };
    let (tau, terms) = jc.torque(3.0, DT, &d, &s, &m, &q, &[0.0; 6], &r, false, &[0.0; 6]);
    assert!(terms.s_delta.iter().all(|v| v.abs() < 1e-12), "S_delta(t_0) = {:?}", terms.s_delta);
    // What remains is M kappa S(t_0): S_d's exponential decay (10 N m here, 84 N m before).
    assert!(tau[0].abs() < 15.0, "the start is a step: {:.1} N m", tau[0]);
}

/// A configured q_d 0.3 rad from the start pose: the approach follows the time-base generator
/// (t_b = 2 s) without a lunge, and a 1 rad one does not overshoot.
#[test]
fn a_configured_q_d_is_approached_smoothly() {
    let _turn = crate::support::shared_machine();
    for (delta, max_peak) in [(0.3, 10.0), (1.0, 40.0)] {
        let mut control = section("joint-compliant");
        let q_d: [f64; 6] = core::array::from_fn(|j| q0()[j] + if j == 0 { delta } else { 0.0 });
        control.q_d = Some(q_d);
        let mut b = behaviour(&control);
        let mut robot = UrSim::new(q0());
        b.reset(&robot.q, &robot.qd);
        let (mut over, mut peak, mut t90) = (0.0f64, 0.0f64, f64::NAN);
        for k in 0..6000 {
            let t = k as f64 * DT;
            let cmd = step(&mut b, &mut robot, t, &[0.0; 6]);
            over = over.max((robot.q[0] - q_d[0]) / delta);
            peak = peak.max(cmd.contributions.joint[0].abs());
            if t90.is_nan() && (robot.q[0] - q0()[0]) / delta > 0.9 {
                t90 = t;
            }
        }
        assert!(over < 0.02, "{delta} rad: overshoot {:.1} %", over * 100.0);
        assert!(peak < max_peak, "{delta} rad: peak joint torque {peak:.1} N m");
        assert!(t90 > 1.0, "{delta} rad: 90 % after {t90:.2} s: a lunge, not the TBG's approach");
    }
}

/// The run-time setters refuse what the config would refuse, and change nothing then.
#[test]
fn setters_refuse_non_finite_targets_and_times() {
    let _turn = crate::support::shared_machine();
    let mut b = behaviour(&section("joint-spline"));
    let before = *b.params();
    assert!(b.set_goal(q0(), f64::NAN).is_err());
    assert!(b.set_goal(q0(), 0.0).is_err());
    assert!(b.set_goal([f64::INFINITY; 6], 2.0).is_err());
    assert!(b.set_q_d(Some([f64::NAN; 6])).is_err());
    assert_eq!(*b.params(), before, "a refused set changed the parameters");
    assert!(b.set_goal(q0(), 2.0).is_ok());
    assert!(b.set_q_d(None).is_ok());
}

/// A goal just inside the soft limit, approached fast (the virtual robot meets the velocity clamp
/// and comes close to the limit on the way): the joint settles on q_d and nothing holds it at a
/// limit afterwards. The anti-windup holds only the part of an integral update that drives
/// further into the limit the joint is held at, so integrals may still unwind there (a review
/// worried that holding every update could pin a joint past its goal; this case settles with
/// either, and stays a check of the goal next to the limit).
#[test]
fn a_goal_next_to_the_soft_limit_is_reached_and_left_unpinned() {
    let _turn = crate::support::shared_machine();
    let mut control = section("joint-compliant");
    let q_max = TWO_PI - 0.05;
    let mut start = q0();
    start[5] = q_max - 1.0;
    let mut q_d = start;
    q_d[5] = q_max - 0.005;
    control.q_d = Some(q_d);
    let mut b = behaviour(&control);
    let mut robot = UrSim::new(start);
    b.reset(&robot.q, &robot.qd);
    let mut limited_late = 0;
    for k in 0..6000 {
        let cmd = step(&mut b, &mut robot, k as f64 * DT, &[0.0; 6]);
        if k >= 5000 && cmd.flags.contains(BehaviourFlags::VIRTUAL_LIMITED) {
            limited_late += 1;
        }
    }
    assert_eq!(limited_late, 0, "the joint is still held at the limit after 10 s");
    assert!((robot.q[5] - q_d[5]).abs() < 0.002, "joint 6 at {:.4}, q_d {:.4}", robot.q[5], q_d[5]);
}

/// What a run into a soft limit showed, over every tick and joint (in units of each joint's own
/// limits): the hardest change of the command per period / (accel_max dt), the largest command
/// away from the limit it was pushed towards, how far the arm got past the limit, and how far
/// from it the arm came to rest.
#[derive(Debug, Default)]
struct LimitRun {
    rate: f64,
    reversal: f64,
    past: f64,
    short: f64,
}

/// The conditioning alone, in closed loop with ur-sim's arm (speedj at `speedj_a`, the command
/// `delay` cycles late, the reported q `lag` cycles behind the arm and `lag_periods` saying so):
/// every joint starts at rest `d0` from a soft limit (odd joints the lower one) and is driven
/// towards it by a constant `raw` rad/s for 3 s.
fn condition_into_limits(d0: f64, raw: f64, delay: usize, lag: usize, speedj_a: f64) -> LimitRun {
    use skind::control::behaviour::Conditioner;
    use skind_tools::sim::ursim::arm::{Arm, Measurement};
    let cfg = config();
    let mut l = cfg.behaviour().limits;
    l.lag_periods = lag;
    let dir: [f64; 6] = core::array::from_fn(|j| if j % 2 == 0 { 1.0 } else { -1.0 });
    let limit: [f64; 6] = core::array::from_fn(|j| if dir[j] > 0.0 { l.q_max[j] } else { l.q_min[j] });
    let mut arm = Arm { q: core::array::from_fn(|j| limit[j] - dir[j] * d0), qd: [0.0; 6] };
    let mut measured = Measurement::new(lag, 0.0, 1, arm);
    let mut c = Conditioner::new(l);
    c.reset(&arm.qd);
    let raw: [f64; 6] = core::array::from_fn(|j| dir[j] * raw);
    let mut in_flight = vec![[0.0; 6]; delay];
    let mut prev = [0.0; 6];
    let mut r = LimitRun::default();
    for _ in 0..1500 {
        let (y, _) = c.apply(&raw, &measured.actual.q, DT);
        in_flight.push(y);
        let sent = in_flight.remove(0);
        assert!(!arm.speedj_step(&sent, speedj_a, 1.0, DT), "the arm reached the robot's limit");
        measured.observe(&arm);
        for j in 0..6 {
            r.rate = r.rate.max((y[j] - prev[j]).abs() / (l.accel_max[j] * DT));
            r.reversal = r.reversal.max(-dir[j] * y[j]);
            r.past = r.past.max(dir[j] * (arm.q[j] - limit[j]));
        }
        prev = y;
    }
    r.short = (0..6).fold(0.0f64, |m, j| m.max(dir[j] * (limit[j] - arm.q[j])));
    r
}

/// Pushed into a soft limit with a constant command far above the velocity clamp, the
/// conditioning brakes early enough that ur-sim's arm (following speedj at `[rtde] acceleration`,
/// 4 rad/s^2 = accel_max) stops at the limit: the command never changes faster than accel_max,
/// never turns away from the limit, and the arm never passes it (0 overshoot up to float
/// rounding) and comes to rest within 1 micro-radian of it. With the command on time or a cycle
/// late, the reported q 0, 2 or 4 cycles behind the arm (`lag_periods` set to match), from a
/// start at rest far from the limit or a few micro-radians from it, and on an arm that brakes
/// faster than asked. A cap at the continuous sqrt(2 a d) fails this: its last periods brake at
/// 17-20 rad/s^2 and the arm passes the limit by 1 mrad, 3 mrad with the command a cycle late.
#[test]
fn a_push_into_a_soft_limit_brakes_within_accel_max_and_stops_at_it() {
    let _turn = crate::support::shared_machine();
    let a_r = config().rtde().acceleration;
    for delay in [0, 1] {
        for lag in [0, 2, 4] {
            for speedj_a in [a_r, 40.0] {
                for d0 in [1.0, 0.2, 0.03, 1e-3, 2e-5, 0.0] {
                    let r = condition_into_limits(d0, 5.0, delay, lag, speedj_a);
                    let case = format!(
                        "delay {delay}, lag {lag}, speedj a = {speedj_a}, start {d0} rad from the limit: {r:?}"
                    );
                    assert!(r.rate <= 1.0 + 1e-9, "{case}: the command changed faster than accel_max");
                    assert!(r.reversal <= 0.0, "{case}: the command turned away from the limit");
                    assert!(r.past <= 1e-12, "{case}: the arm passed the soft limit");
                    assert!(r.short <= 1e-6, "{case}: the arm stopped short of the limit");
                }
            }
        }
    }
}
