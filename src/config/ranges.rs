//! The physically meaningful range of every plain gain, threshold, limit and geometry value, for
//! a UR5-class arm and its skin: one table, checked the same way by the config file
//! ([`super::validate`]) and by the control socket's `set_params` (`control_socket::params`).
//! docs/configuration.md lists it.
//!
//! Values whose bound depends on other values (velocity limits against the robot's, timeouts
//! against the periods they supervise, cut-offs against the control rate) are checked in
//! [`super::validate`]; their plain bounds live here too where they have one.

use std::f64::consts::PI;

use crate::model::SPEEDJ_MAX_ACCELERATION;

/// The largest per-channel `scale` of a cell: a cell 10 times less sensitive than nominal is
/// still corrected, a larger gain amplifies noise into contact. It bounds F_c (three channels) at
/// 30 and F_p at 10, and so F_c,th and F_p,th.
pub const MAX_CELL_SCALE: f64 = 10.0;

/// The UR5's largest joint torque [N m] (base, shoulder, elbow; reference/ur5.md).
const UR5_TAU_MAX: f64 = 150.0;

/// An interval of finite numbers, with its unit and why it is what it is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Range {
    /// The dotted key as the config file names it (`gains.alpha_c`, `control.gains.k_d`).
    pub key: &'static str,
    pub min: f64,
    /// `true`: the minimum itself is excluded (`(0, 40]`).
    pub min_excluded: bool,
    pub max: f64,
    /// Unit after the interval (`N`, `rad/s^2`); empty for normalised values.
    pub unit: &'static str,
    /// Why the bounds are these, in a few words.
    pub why: &'static str,
}

impl Range {
    /// Whether `v` is a finite number inside the range.
    pub fn contains(&self, v: f64) -> bool {
        v.is_finite() && (v > self.min || (!self.min_excluded && v == self.min)) && v <= self.max
    }

    /// `[0, 200] N`, `(0, 40] rad/s^2`, `[-2 pi, 2 pi] rad`.
    pub fn interval(&self) -> String {
        let open = if self.min_excluded { '(' } else { '[' };
        let unit = if self.unit.is_empty() { String::new() } else { format!(" {}", self.unit) };
        format!("{open}{}, {}]{unit}", bound(self.min), bound(self.max))
    }

    /// `Ok` inside the range, else the message both the config and the socket give.
    pub fn check(&self, v: f64) -> Result<(), String> {
        if self.contains(v) {
            Ok(())
        } else {
            Err(format!("must be a finite number in {} ({}), got {v:?}", self.interval(), self.why))
        }
    }

    /// Every element of a per-joint (or per-axis) array; the message names the first one outside
    /// (`joint 3: must be ...`).
    pub fn check_each(&self, values: &[f64], element: &str) -> Result<(), String> {
        match values.iter().position(|&v| !self.contains(v)) {
            None => Ok(()),
            Some(i) => Err(format!("{element} {}: {}", i + 1, self.check(values[i]).unwrap_err())),
        }
    }
}

/// A bound as written: a whole multiple of pi as `2 pi`, anything else as the number.
fn bound(v: f64) -> String {
    let turns = v / PI;
    if v != 0.0 && turns == turns.round() && turns.abs() <= 16.0 { format!("{turns} pi") } else { v.to_string() }
}

const fn closed(key: &'static str, min: f64, max: f64, unit: &'static str, why: &'static str) -> Range {
    Range { key, min, min_excluded: false, max, unit, why }
}

const fn positive(key: &'static str, max: f64, unit: &'static str, why: &'static str) -> Range {
    Range { key, min: 0.0, min_excluded: true, max, unit, why }
}

// Alg. 1, 5 and 6 of the first paper: `[thresholds]` and `[gains]`, also set over the socket.
pub const F_C_TH: Range = closed(
    "thresholds.f_c_th",
    0.0,
    3.0 * MAX_CELL_SCALE,
    "",
    "normalised force: F_c sums three channels of at most 1 times a scale of at most 10",
);
pub const F_P_TH: Range = closed(
    "thresholds.f_p_th",
    0.0,
    MAX_CELL_SCALE,
    "",
    "normalised proximity: F_p is one channel of at most 1 times a scale of at most 10",
);
pub const F_Z_TH: Range =
    closed("thresholds.f_z_th", 0.0, 50.0, "N", "a noise threshold (Alg. 1): above 50 N a firm push would go unfelt");
pub const F_Z_E_TH: Range = closed(
    "thresholds.f_z_e_th",
    0.0,
    50.0,
    "N",
    "the smallest change of F_z that updates tau (Alg. 5): above 50 N a firm push would update nothing",
);
pub const Q_E_TH: Range = closed(
    "thresholds.q_e_th",
    0.0,
    0.1,
    "rad",
    "the smallest joint change that updates the skin Jacobians (Alg. 6): 0.1 rad moves a cell 1 m out by 0.1 m",
);
pub const ALPHA_C: Range = closed(
    "gains.alpha_c",
    0.0,
    200.0,
    "N",
    "N per unit of normalised force (Alg. 1): a full reading of a unit-scale cell then stands for at most 600 N",
);
pub const ALPHA_P: Range = closed(
    "gains.alpha_p",
    0.0,
    200.0,
    "N",
    "N per unit of normalised proximity (Alg. 1): a full reading then stands for at most 200 N",
);

// [rtde] and [runtime].
pub const RTDE_FREQUENCY: Range =
    positive("rtde.frequency", 500.0, "Hz", "an e-Series controller sends at most 500 Hz, a CB3 125 Hz");
pub const RTDE_ACCELERATION: Range =
    positive("rtde.acceleration", SPEEDJ_MAX_ACCELERATION, "rad/s^2", "speedj accepts at most 40 rad/s^2");
pub const RTDE_CONNECT_TIMEOUT_MS: Range = closed(
    "rtde.connect_timeout_ms",
    100.0,
    60_000.0,
    "ms",
    "a controller on the local network answers within milliseconds; a minute is a dead link",
);
pub const FAULT_DECELERATION: Range = positive(
    "runtime.fault_deceleration",
    SPEEDJ_MAX_ACCELERATION,
    "rad/s^2",
    "the fault ramp brakes at it, and speedj takes at most 40 rad/s^2",
);
pub const REST_VELOCITY: Range =
    positive("runtime.rest_velocity", 0.01, "rad/s", "a joint slower than it counts as at rest");

// [control]: the second paper's controllers (eq. 9-16) and the resolver (Fig. 4).
pub const T_F: Range = positive("control.t_f", 600.0, "s", "the spline's duration (eq. 15)");
pub const WEIGHT: Range = closed("control.weights", 0.0, 10.0, "", "a fusion weight of eq. 16: the presets use 0 to 2");
pub const DAMPING: Range = closed(
    "control.gains.damping",
    0.0,
    500.0,
    "N m s/rad",
    "D of the D control: at 500 a joint at 0.3 rad/s asks for the UR5's 150 N m",
);
pub const K_D: Range = closed(
    "control.gains.k_d",
    0.0,
    500.0,
    "N m s/rad",
    "K_d of eq. 9: at 500 a joint at 0.3 rad/s asks for the UR5's 150 N m",
);
pub const K_I1: Range =
    closed("control.gains.k_i1", 0.0, 100.0, "1/s", "K_i1 of eq. 11: at 100/s its time constant is 5 control periods");
pub const K_I2: Range = closed("control.gains.k_i2", 0.0, 100.0, "rad/s^2", "K_i2 of eq. 11: the default is 0.05");
pub const MU: Range =
    positive("control.gains.mu", 1000.0, "s/rad", "tanh(mu S_delta) of eq. 11 is a sign function beyond 1000");
pub const EPSILON: Range = positive("control.gains.epsilon", 10.0, "", "epsilon of eq. 12: the default is 0.05");
pub const DELTA: Range = positive("control.gains.delta", 10.0, "", "delta of eq. 12: the default is 0.05");
pub const KAPPA: Range =
    closed("control.gains.kappa", 0.0, 1000.0, "1/s", "the decay rate of S_d (eq. 13): the default is 5");
pub const T_B: Range = positive("control.gains.t_b", 600.0, "s", "the convergence time of xi (eq. 12)");
pub const KP_MIN: Range = closed(
    "control.gains.kp_min",
    0.0,
    100.0,
    "1/s",
    "the floor of K_p(t): at 100/s its time constant is 5 control periods",
);
pub const TOUCH_THRESHOLD: Range = closed(
    "control.gains.touch_threshold",
    0.0,
    UR5_TAU_MAX,
    "N m",
    "a skin torque above the UR5's largest joint torque cannot be reached",
);
pub const FRICTION: Range = closed(
    "control.resolver.friction",
    0.0,
    500.0,
    "N m s/rad",
    "the virtual robot's viscous friction: at 500 a joint at 0.3 rad/s meets the UR5's 150 N m",
);
pub const ARMATURE: Range =
    closed("control.resolver.armature", 0.0, 10.0, "kg m^2", "rotor inertia added to M: the defaults use up to 0.4");
pub const KP_V: Range =
    closed("control.resolver.kp_v", 0.0, 100.0, "", "the inner velocity loop's P gain: the default is 0.5");
pub const KI_V: Range = closed(
    "control.resolver.ki_v",
    0.0,
    1000.0,
    "1/s",
    "the inner velocity loop's I gain: at 1000/s its time constant is half a control period",
);
pub const I_LIMIT: Range =
    closed("control.resolver.i_limit", 0.0, 1.0, "rad", "the bound of the integral term: the default is 0.05");
pub const TRACKING_ERROR_MAX: Range = positive(
    "control.resolver.tracking_error_max",
    1.0,
    "rad",
    "a real arm 1 rad behind the virtual one does not follow it at all",
);
pub const POSITION_MARGIN: Range = closed(
    "control.limits.position_margin",
    0.0,
    0.5,
    "rad",
    "the soft limits' distance from the robot's own: the default is 0.05",
);

// [[robot.joint]] of a custom robot.
pub const JOINT_LENGTH: Range = closed(
    "robot.joint.a, robot.joint.d",
    -2.0,
    2.0,
    "m",
    "a DH length of a UR5-class arm: the longest UR link is 0.6 m (UR10)",
);
pub const JOINT_ANGLE: Range =
    closed("robot.joint.alpha, robot.joint.theta_offset", -2.0 * PI, 2.0 * PI, "rad", "one turn either way");
pub const JOINT_MASS: Range =
    closed("robot.joint.mass", 0.0, 100.0, "kg", "a link of a UR5-class arm: the UR5's heaviest is 8.4 kg");
pub const JOINT_COM: Range =
    closed("robot.joint.com", -2.0, 2.0, "m", "the centre of mass lies on the link, within its DH lengths");
pub const JOINT_INERTIA: Range =
    closed("robot.joint.inertia", -100.0, 100.0, "kg m^2", "100 kg at 1 m; ixx, iyy, izz are also >= 0");
pub const JOINT_POSITION: Range =
    closed("robot.joint.q_min, robot.joint.q_max", -4.0 * PI, 4.0 * PI, "rad", "two turns either way");
pub const JOINT_QD_MAX: Range = positive(
    "robot.joint.qd_max",
    2.0 * PI,
    "rad/s",
    "the fastest UR joint turns at 2 pi rad/s (UR3 wrist), the UR5's at pi",
);
pub const JOINT_TAU_MAX: Range =
    positive("robot.joint.tau_max", 1000.0, "N m", "a UR5-class joint: the UR5's strongest gives 150 N m");

// [[skin.cell]] / [[cell]] rows.
pub const CELL_SCALE: Range = positive(
    "cell.scale",
    MAX_CELL_SCALE,
    "",
    "a channel's gain: 10 corrects a cell 10 times less sensitive than nominal",
);
pub const CELL_BASELINE: Range = closed("cell.baseline", 0.0, 1.0, "", "normalised: raw / full scale");

/// Every range, in the order docs/configuration.md lists them.
pub const ALL: &[Range] = &[
    F_C_TH,
    F_P_TH,
    F_Z_TH,
    F_Z_E_TH,
    Q_E_TH,
    ALPHA_C,
    ALPHA_P,
    RTDE_FREQUENCY,
    RTDE_ACCELERATION,
    RTDE_CONNECT_TIMEOUT_MS,
    FAULT_DECELERATION,
    REST_VELOCITY,
    T_F,
    WEIGHT,
    DAMPING,
    K_D,
    K_I1,
    K_I2,
    MU,
    EPSILON,
    DELTA,
    KAPPA,
    T_B,
    KP_MIN,
    TOUCH_THRESHOLD,
    FRICTION,
    ARMATURE,
    KP_V,
    KI_V,
    I_LIMIT,
    TRACKING_ERROR_MAX,
    POSITION_MARGIN,
    JOINT_LENGTH,
    JOINT_ANGLE,
    JOINT_MASS,
    JOINT_COM,
    JOINT_INERTIA,
    JOINT_POSITION,
    JOINT_QD_MAX,
    JOINT_TAU_MAX,
    CELL_SCALE,
    CELL_BASELINE,
];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bounds_and_messages() {
        assert!(ALPHA_C.contains(0.0) && ALPHA_C.contains(200.0));
        for v in [-1e-9, 200.000001, 1e300, f64::NAN, f64::INFINITY] {
            assert!(!ALPHA_C.contains(v), "{v}");
        }
        assert!(!RTDE_ACCELERATION.contains(0.0) && RTDE_ACCELERATION.contains(40.0));
        assert_eq!(RTDE_ACCELERATION.interval(), "(0, 40] rad/s^2");
        assert_eq!(F_C_TH.interval(), "[0, 30]");
        assert_eq!(JOINT_ANGLE.interval(), "[-2 pi, 2 pi] rad");
        assert_eq!(JOINT_QD_MAX.interval(), "(0, 2 pi] rad/s");
        let e = ALPHA_C.check(1e300).unwrap_err();
        assert!(e.starts_with("must be a finite number in [0, 200] N (N per unit of normalised force"), "{e}");
        assert!(e.ends_with("got 1e300"), "{e}");
        let e = K_D.check_each(&[1.0, 2.0, 501.0, 1.0, 1.0, 1.0], "joint").unwrap_err();
        assert!(e.starts_with("joint 3: must be a finite number in [0, 500] N m s/rad"), "{e}");
        assert_eq!(K_D.check_each(&[0.0, 500.0], "joint"), Ok(()));
    }

    #[test]
    fn every_range_is_a_non_empty_interval_with_a_reason() {
        for r in ALL {
            assert!(r.min.is_finite() && r.max.is_finite() && r.min < r.max, "{}", r.key);
            assert!(!r.why.is_empty(), "{}", r.key);
        }
        let mut keys: Vec<_> = ALL.iter().map(|r| r.key).collect();
        keys.sort_unstable();
        keys.dedup();
        assert_eq!(keys.len(), ALL.len(), "one row per key");
    }
}
