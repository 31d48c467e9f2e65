//! Each behaviour shows its defining property on a simulated arm (UR velocity interface as a
//! first-order lag with an acceleration limit), deterministically at 500 Hz.
#![allow(clippy::needless_range_loop)] // joint-indexed math

use crate::support::closed_loop::*;
use skind::control::behaviour::{BehaviourFlags, Preset};

#[test]
fn kinesthetic_moves_while_pushed_and_stays_where_released() {
    let _turn = crate::support::shared_machine();
    let cfg = config();
    let mut b = behaviour(&section("kinesthetic"));
    let mut robot = UrSim::new(q0());
    b.reset(&robot.q, &robot.qd);
    let cell = CellPoint::forearm();
    let (push_end, n_total) = (1.5, 5000);
    let mut q_release = robot.q;
    let mut q_settled = robot.q;
    let mut drift: f64 = 0.0;
    let mut stop_time = None;
    for k in 0..n_total {
        let t = k as f64 * DT;
        let tau = if (0.5..push_end).contains(&t) { cell.push(&cfg, &robot.q, 15.0) } else { [0.0; 6] };
        let cmd = step(&mut b, &mut robot, t, &tau);
        assert!(!cmd.flags.contains(BehaviourFlags::NON_FINITE));
        if (t - push_end).abs() < DT / 2.0 {
            q_release = robot.q;
        }
        if t > push_end && stop_time.is_none() && max_abs(&robot.qd) < 1e-3 && max_abs(&cmd.qd_cmd) < 1e-3 {
            stop_time = Some(t - push_end);
            q_settled = robot.q;
        }
        if stop_time.is_some() {
            drift = drift.max(max_abs(&diff(&robot.q, &q_settled)));
        }
    }
    let moved = max_abs(&diff(&q_release, &q0()));
    let stop = stop_time.expect("the arm stops after release");
    println!("kinesthetic: moved {moved:.4} rad, stopped {stop:.3} s after release, drift {:.2e} rad", drift);
    assert!(moved > 0.05, "the push moves the arm ({moved} rad)");
    assert!(stop < 0.5, "stops within 0.5 s of release (took {stop} s)");
    assert!(drift < 1e-3, "drifts less than 1 mrad after stopping ({drift} rad)");
}

#[test]
fn joint_compliant_yields_and_returns_to_q_d_without_overshoot() {
    let _turn = crate::support::shared_machine();
    let cfg = config();
    let mut b = behaviour(&section("joint-compliant"));
    let mut robot = UrSim::new(q0());
    b.reset(&robot.q, &robot.qd);
    let cell = CellPoint::forearm();
    let (push_start, release) = (2.5, 3.5);
    let mut e_release = [0.0; 6];
    let mut overshoot = [0.0f64; 6];
    let mut e_after_2s = [0.0; 6];
    for k in 0..4000 {
        let t = k as f64 * DT;
        let tau = if (push_start..release).contains(&t) { cell.push(&cfg, &robot.q, 20.0) } else { [0.0; 6] };
        step(&mut b, &mut robot, t, &tau);
        let e = diff(&robot.q, &q0());
        if (t - release).abs() < DT / 2.0 {
            e_release = e;
        }
        if t > release {
            for j in 0..6 {
                // Excursion past q_d, on the other side from where the push left the joint.
                overshoot[j] = overshoot[j].max(-e[j] * e_release[j].signum());
            }
        }
        if (t - (release + 2.0)).abs() < DT / 2.0 {
            e_after_2s = e;
        }
    }
    assert_eq!(b.q_d(), q0(), "q_d defaults to q(t_0)");
    let disp = max_abs(&e_release);
    let rel_overshoot = (0..6)
        .filter(|&j| e_release[j].abs() > 0.1 * disp)
        .map(|j| overshoot[j] / e_release[j].abs())
        .fold(0.0, f64::max);
    let rel_residual = max_abs(&e_after_2s) / disp;
    println!(
        "joint-compliant: displaced {disp:.4} rad, residual after 2 s {:.2} %, overshoot {:.2} %",
        100.0 * rel_residual,
        100.0 * rel_overshoot
    );
    assert!(disp > 0.05, "the push displaces the arm ({disp} rad)");
    assert!(rel_residual < 0.02, "back within 2 % of the displacement 2 s after release");
    assert!(rel_overshoot < 0.05, "overshoot below 5 %");
}

#[test]
fn joint_spline_reaches_q_g_and_resumes_after_a_touch() {
    let _turn = crate::support::shared_machine();
    let cfg = config();
    let delta = [0.3, -0.2, 0.25, 0.2, -0.3, 0.4];
    let q_g: [f64; 6] = core::array::from_fn(|j| q0()[j] + delta[j]);
    let mut control = section("joint-spline");
    control.q_g = Some(q_g);
    control.t_f = 3.0;
    let mut b = behaviour(&control);
    let mut robot = UrSim::new(q0());
    b.reset(&robot.q, &robot.qd);
    let cell = CellPoint::forearm();
    let mut past_goal = [0.0f64; 6];
    let mut deviation: f64 = 0.0;
    for k in 0..4000 {
        let t = k as f64 * DT;
        let touched = (1.0..1.8).contains(&t);
        let tau = if touched { cell.push(&cfg, &robot.q, 20.0) } else { [0.0; 6] };
        step(&mut b, &mut robot, t, &tau);
        if touched {
            // Distance from the undisturbed spline at this time.
            let (qs, _, _) = skind::control::behaviour::spline::quintic(&q0(), &q_g, 3.0, t);
            deviation = deviation.max(max_abs(&diff(&robot.q, &qs)));
        }
        for j in 0..6 {
            past_goal[j] = past_goal[j].max((robot.q[j] - q_g[j]) * delta[j].signum());
        }
    }
    let err = max_abs(&diff(&robot.q, &q_g));
    let over = (0..6).map(|j| past_goal[j] / delta[j].abs()).fold(0.0, f64::max);
    println!(
        "joint-spline: touch deviation {deviation:.4} rad, final error {err:.2e} rad, overshoot {:.2} %",
        100.0 * over
    );
    assert!(deviation > 0.02, "the arm yields to the touch ({deviation} rad)");
    assert!(err < 2e-3, "reaches q_g (error {err} rad)");
    assert!(over < 0.05, "no overshoot past q_g ({over})");
}

#[test]
fn reactive_moves_the_touched_cell_away_from_the_stimulus_and_comes_to_rest() {
    let _turn = crate::support::shared_machine();
    let cfg = config();
    let mut b = behaviour(&section("reactive"));
    assert_eq!(b.preset(), Preset::Reactive);
    let mut robot = UrSim::new(q0());
    b.reset(&robot.q, &robot.qd);
    let cell = CellPoint::forearm();
    // A stimulus 3 cm in front of the cell; like proximity, it pushes harder the closer it is
    // (20 N at contact, nothing beyond 10 cm), along the cell's inward normal.
    let (p0, n0) = cell.world(&cfg, &robot.q);
    let stimulus = p0 + n0 * 0.03;
    let distance = |q: &[f64; 6]| (cell.world(&cfg, q).0 - stimulus).norm();
    let d0 = distance(&robot.q);
    for k in 0..2500 {
        let t = k as f64 * DT;
        let d = distance(&robot.q);
        let tau = if d < 0.1 { cell.push(&cfg, &robot.q, 20.0 * (1.0 - d / 0.1)) } else { [0.0; 6] };
        step(&mut b, &mut robot, t, &tau);
    }
    let d1 = distance(&robot.q);
    println!("reactive: distance {d0:.3} m -> {d1:.3} m, final |qd| {:.2e}", max_abs(&robot.qd));
    assert!(d1 > d0 + 0.02, "the cell moved away from the stimulus ({d0} -> {d1} m)");
    assert!(max_abs(&robot.qd) < 5e-3, "and came to rest");
}

#[test]
fn the_same_inputs_give_bit_identical_commands() {
    let _turn = crate::support::shared_machine();
    // Determinism (replay): two runs of the same closed loop produce the same bits.
    let cfg = config();
    let run = || {
        let mut b = behaviour(&section("joint-compliant"));
        let mut robot = UrSim::new(q0());
        b.reset(&robot.q, &robot.qd);
        let cell = CellPoint::forearm();
        let mut trace = Vec::with_capacity(1000);
        for k in 0..1000 {
            let t = k as f64 * DT;
            let tau = if (0.5..1.0).contains(&t) { cell.push(&cfg, &robot.q, 20.0) } else { [0.0; 6] };
            let cmd = step(&mut b, &mut robot, t, &tau);
            trace.push(cmd.qd_cmd.map(f64::to_bits));
        }
        trace
    };
    assert_eq!(run(), run());
}

#[test]
fn kinesthetic_holds_with_a_slower_robot() {
    let _turn = crate::support::shared_machine();
    // The same release test against a 50 ms velocity lag: still stops within 0.5 s, no drift.
    let cfg = config();
    let mut b = behaviour(&section("kinesthetic"));
    let mut robot = UrSim::new(q0());
    robot.lag = 0.05;
    b.reset(&robot.q, &robot.qd);
    let cell = CellPoint::forearm();
    let mut stop = None;
    let mut q_stop = robot.q;
    let mut drift: f64 = 0.0;
    for k in 0..4000 {
        let t = k as f64 * DT;
        let tau = if (0.5..1.5).contains(&t) { cell.push(&cfg, &robot.q, 15.0) } else { [0.0; 6] };
        let cmd = step(&mut b, &mut robot, t, &tau);
        if t > 1.5 && stop.is_none() && max_abs(&robot.qd) < 1e-3 && max_abs(&cmd.qd_cmd) < 1e-3 {
            stop = Some(t - 1.5);
            q_stop = robot.q;
        }
        if stop.is_some() {
            drift = drift.max(max_abs(&diff(&robot.q, &q_stop)));
        }
    }
    let stop = stop.expect("stops");
    println!("kinesthetic, 50 ms lag: stopped {stop:.3} s after release, drift {drift:.2e} rad");
    assert!(stop < 0.5 && drift < 1e-3);
}

/// A push that drives a joint into its limit, on ur-sim's own speedj model (acceleration bound
/// `[rtde] acceleration`, the command one cycle late as over RTDE): the arm slows down and stops
/// short of the robot's limit, where the real controller would protective-stop. The soft limit
/// keeps `position_margin` from it, so the arm's lag cannot carry it across.
#[test]
fn a_push_into_a_joint_limit_stops_short_of_the_robots_limit() {
    let _turn = crate::support::shared_machine();
    use skind_tools::sim::ursim::arm::{Arm, JOINT_LIMIT};
    let cfg = config();
    let mut b = behaviour(&section("kinesthetic"));
    let mut q = q0();
    q[0] = JOINT_LIMIT - 0.15; // the base joint, 0.15 rad from the robot's limit
    let mut arm = Arm { q, qd: [0.0; 6] };
    b.reset(&arm.q, &arm.qd);
    let mut sent = [0.0; 6];
    let mut closest = f64::INFINITY;
    for k in 0..5000 {
        let t = k as f64 * DT;
        // 30 N m on the base joint towards +q for 8 s: far more than enough to reach the limit.
        let tau = if t < 8.0 { [30.0, 0.0, 0.0, 0.0, 0.0, 0.0] } else { [0.0; 6] };
        let cmd = b.tick(t, DT, &arm.q, &arm.qd, &tau);
        let out_of_range = arm.speedj_step(&sent, cfg.rtde().acceleration, 1.0, DT);
        assert!(!out_of_range, "t = {t:.3} s: joint 1 reached the robot's limit (q = {:.5} rad)", arm.q[0]);
        sent = cmd.qd_cmd;
        closest = closest.min(JOINT_LIMIT - arm.q[0]);
    }
    let margin = cfg.file().control.limits.position_margin;
    println!("closest approach to the robot's limit: {closest:.5} rad (margin {margin} rad)");
    assert!(closest > 0.0 && closest < margin + 0.01, "the arm went up to the soft limit: {closest} rad left");
}
