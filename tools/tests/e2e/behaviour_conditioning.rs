//! The output conditioning never lets a command exceed its limits, whatever comes in
//! (NaN and Inf included), and the whole tick stays finite and bounded on garbage input.
#![allow(clippy::needless_range_loop)] // joint-indexed math

use crate::support::closed_loop::*;
use proptest::prelude::*;
use skind::control::behaviour::{BehaviourFlags, Conditioner, InFlight, Limits, limit_positions, stop_speed};
use skind_tools::sim::ursim::arm::{Arm, Measurement};

fn limits() -> Limits {
    Limits {
        filter_hz: 25.0,
        accel_max: [4.0, 4.0, 5.0, 6.0, 6.0, 8.0],
        qd_max: [1.0, 1.0, 1.2, 2.0, 2.0, 3.0],
        q_min: [-1.0; 6],
        q_max: [1.0; 6],
        tau_max: [150.0, 150.0, 150.0, 28.0, 28.0, 28.0],
        lag_periods: 0,
    }
}

/// Any f64 with NaN, +-Inf, huge and ordinary values well represented.
fn wild() -> impl Strategy<Value = f64> {
    prop_oneof![
        3 => -5.0..5.0f64,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => any::<f64>(),
    ]
}

fn wild6() -> impl Strategy<Value = [f64; 6]> {
    proptest::array::uniform6(wild())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn conditioned_commands_respect_every_limit(
        start in proptest::array::uniform6(-1.0..1.0f64),
        seq in proptest::collection::vec((wild6(), proptest::array::uniform6(-1.2..1.2f64), prop::bool::weighted(0.05)), 1..60),
    ) {
        let _turn = crate::support::shared_machine();
        let l = limits();
        let dt = 0.002;
        let mut c = Conditioner::new(l);
        c.reset(&start);
        let mut prev = c.last();
        for (raw, q, nan_q) in seq {
            let q = if nan_q { [f64::NAN; 6] } else { q };
            let (y, flags) = c.apply(&raw, &q, dt);
            for j in 0..6 {
                prop_assert!(y[j].is_finite(), "non-finite output {y:?}");
                prop_assert!(y[j].abs() <= l.qd_max[j] + 1e-12, "joint {j}: {} beyond {}", y[j], l.qd_max[j]);
                if q[j].is_finite() {
                    if q[j] >= l.q_max[j] { prop_assert!(y[j] <= 0.0); }
                    if q[j] <= l.q_min[j] { prop_assert!(y[j] >= 0.0); }
                    if (l.q_min[j]..=l.q_max[j]).contains(&q[j]) {
                        // On time, or a period late after the previous command (a joint the stage lets move at
                        // all has room for both).
                        let late = if y[j] > 0.0 { prev[j].max(0.0) } else if y[j] < 0.0 { prev[j].min(0.0) } else { 0.0 };
                        for next in [q[j] + dt * y[j], q[j] + dt * (late + y[j])] {
                            prop_assert!(next <= l.q_max[j] + 1e-12 && next >= l.q_min[j] - 1e-12, "joint {j} would cross a limit: {next}");
                        }
                    }
                }
                if !flags.position_limited {
                    prop_assert!((y[j] - prev[j]).abs() <= l.accel_max[j] * dt + 1e-12, "rate limit broken on joint {j}");
                }
            }
            prev = y;
        }
    }

    #[test]
    fn a_tick_on_garbage_input_gives_a_bounded_finite_command(
        steps in proptest::collection::vec((wild6(), wild6(), wild6(), wild()), 1..20),
    ) {
        let _turn = crate::support::shared_machine();
        let mut b = behaviour(&section("joint-compliant"));
        b.reset(&q0(), &[0.0; 6]);
        let qd_max = b.params().limits.qd_max;
        let mut t = 0.0;
        for (q, qd, tau, dt) in steps {
            t += 0.002;
            let cmd = b.tick(t, dt, &q, &qd, &tau);
            for j in 0..6 {
                prop_assert!(cmd.qd_cmd[j].is_finite());
                prop_assert!(cmd.qd_cmd[j].abs() <= qd_max[j] + 1e-12);
                prop_assert!(cmd.q_v[j].is_finite() && cmd.qd_v[j].is_finite());
            }
            let bad_in = q.iter().chain(qd.iter()).any(|v| !v.is_finite());
            prop_assert_eq!(cmd.flags.contains(BehaviourFlags::BAD_STATE), bad_in);
        }
    }
}

#[test]
fn a_non_finite_command_decelerates_at_the_rate_limit() {
    let _turn = crate::support::shared_machine();
    let l = limits();
    let mut c = Conditioner::new(l);
    c.reset(&[0.5; 6]);
    let (y, flags) = c.apply(&[f64::NAN; 6], &[0.0; 6], 0.002);
    assert!(flags.non_finite);
    for j in 0..6 {
        assert!((y[j] - (0.5 - l.accel_max[j] * 0.002)).abs() < 1e-12);
    }
    // It recovers from the next finite input on (no NaN left in the filter).
    let (y2, f2) = c.apply(&[0.0; 6], &[0.0; 6], 0.002);
    assert!(!f2.non_finite && y2.iter().all(|v| v.is_finite()));
}

/// Driven towards q_max = 1 at full speed with an ideal robot (each command applied at once), the
/// command stays on or under the discrete braking curve (D(v) <= d: it can still stop before the
/// limit at accel_max on the 2 ms grid), never changes faster than accel_max, and the joint
/// reaches the limit without crossing it.
#[test]
fn the_soft_limit_slows_down_before_the_limit_and_never_crosses_it() {
    let _turn = crate::support::shared_machine();
    let l = limits();
    let dt = 0.002;
    let mut c = Conditioner::new(l);
    c.reset(&[0.0; 6]);
    let mut q = [0.0; 6];
    let mut prev = 0.0;
    for _ in 0..3000 {
        let (y, _) = c.apply(&[1.0, 0.0, 0.0, 0.0, 0.0, 0.0], &q, dt);
        let d = l.q_max[0] - q[0];
        assert!(y[0] <= stop_speed(d, l.accel_max[0], dt) + 1e-12, "{} at {d} rad from the limit", y[0]);
        assert!((y[0] - prev).abs() <= l.accel_max[0] * dt + 1e-12, "{} after {prev}", y[0]);
        prev = y[0];
        q[0] += dt * y[0];
        assert!(q[0] <= 1.0, "crossed the limit: {}", q[0]);
    }
    assert!(q[0] > 1.0 - 1e-9, "stopped short of it: {}", q[0]);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    /// The soft-limit stage on its own (what the fault ramp's output goes through): it only cuts
    /// a move towards a limit, never reverses or speeds one up, and never lets the next period
    /// cross, also when the previous command is applied first.
    #[test]
    fn the_position_stage_only_slows_moves_towards_a_limit(
        qd in proptest::array::uniform6(-3.0..3.0f64),
        prev in proptest::array::uniform6(-3.0..3.0f64),
        q in proptest::array::uniform6(-1.2..1.2f64),
    ) {
        let _turn = crate::support::shared_machine();
        let l = limits();
        let dt = 0.002;
        let mut sent = InFlight::new(0);
        sent.push(&prev);
        let mut y = qd;
        let acted = limit_positions(&l, &mut y, &q, &sent, dt);
        prop_assert_eq!(acted, y != qd);
        for j in 0..6 {
            prop_assert!(y[j].abs() <= qd[j].abs() && y[j] * qd[j] >= 0.0, "joint {}: {} from {}", j, y[j], qd[j]);
            let d_up = l.q_max[j] - q[j];
            let d_down = q[j] - l.q_min[j];
            prop_assert!(y[j] <= stop_speed(d_up, l.accel_max[j], dt) + 1e-12);
            prop_assert!(-y[j] <= stop_speed(d_down, l.accel_max[j], dt) + 1e-12);
            if (l.q_min[j]..=l.q_max[j]).contains(&q[j]) {
                let late = if y[j] > 0.0 { prev[j].max(0.0) } else if y[j] < 0.0 { prev[j].min(0.0) } else { 0.0 };
                for next in [q[j] + dt * y[j], q[j] + dt * (late + y[j])] {
                    prop_assert!(next <= l.q_max[j] + 1e-12 && next >= l.q_min[j] - 1e-12, "joint {} crosses: {}", j, next);
                }
            } else {
                prop_assert!(y[j] == 0.0 || (q[j] > l.q_max[j]) == (y[j] < 0.0), "past a limit, only back: {}", y[j]);
            }
            // A move away from q_max, 1 rad or more from q_min, is never cut (and likewise).
            if (-2.0..0.0).contains(&qd[j]) && d_up >= 0.0 && d_down >= 1.0 {
                prop_assert_eq!(y[j], qd[j]);
            }
            if (0.0..2.0).contains(&qd[j]) && d_down >= 0.0 && d_up >= 1.0 {
                prop_assert_eq!(y[j], qd[j]);
            }
        }
    }

    /// In closed loop with ur-sim's arm (speedj at accel_max, its reported q `lag` periods behind
    /// and `[control.limits] lag_periods` saying so), each command applied on time or a period
    /// late in any mix, whatever comes in (a push plus anything, NaN included), from a start at
    /// rest anywhere up to a soft limit: the command never changes faster than accel_max and the arm never passes a
    /// soft limit. The braking the position stage asks for is always within accel_max.
    #[test]
    fn in_closed_loop_the_soft_limits_brake_within_accel_max(
        lag in 0usize..5,
        from_limit in proptest::array::uniform6(0.0..0.03f64),
        push in proptest::array::uniform6(-3.0..3.0f64),
        seq in proptest::collection::vec((wild6(), prop::bool::ANY), 1..200),
    ) {
        let _turn = crate::support::shared_machine();
        let cfg = config();
        let mut l = cfg.behaviour().limits;
        l.lag_periods = lag;
        let a = cfg.rtde().acceleration;
        let dt = 0.002;
        let q: [f64; 6] = core::array::from_fn(|j| if j % 2 == 0 { l.q_max[j] - from_limit[j] } else { l.q_min[j] + from_limit[j] });
        let mut arm = Arm { q, qd: [0.0; 6] };
        let mut measured = Measurement::new(lag, 0.0, 1, arm);
        let mut c = Conditioner::new(l);
        c.reset(&[0.0; 6]);
        let mut prev = [0.0; 6];
        for (raw, late) in seq {
            let raw: [f64; 6] = core::array::from_fn(|j| push[j] + raw[j]);
            let (y, _) = c.apply(&raw, &measured.actual.q, dt);
            let applied = if late { prev } else { y };
            prop_assert!(!arm.speedj_step(&applied, a, 1.0, dt), "the arm reached the robot's limit");
            measured.observe(&arm);
            for j in 0..6 {
                prop_assert!((y[j] - prev[j]).abs() <= l.accel_max[j] * dt * (1.0 + 1e-9), "joint {j}: {} after {}", y[j], prev[j]);
                prop_assert!(arm.q[j] <= l.q_max[j] + 1e-12 && arm.q[j] >= l.q_min[j] - 1e-12, "joint {j} at {}", arm.q[j]);
            }
            prev = y;
        }
    }
}
