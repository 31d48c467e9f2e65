//! Value checks that serde cannot express. Each check reports a key path and a message that says
//! what is allowed; the caller turns paths into file positions.

use std::collections::HashMap;
use std::net::{IpAddr, SocketAddr};

use super::locate::Seg::{self, Index, Key};
use super::ranges::{self, Range};
use super::schema::{BOX_HEARTBEAT_PERIOD_MS, CellEntry, ConfigFile, JointEntry};
use crate::control::behaviour::MAX_LAG_PERIODS;
use crate::model::SPEEDJ_MAX_ACCELERATION;
use crate::rtde::{E_SERIES_CONTROLLER_HZ, SLOWEST_CONTROLLER_HZ};
use crate::runtime::params::{MAX_QUEUE_CAPACITY, MIN_QUEUE_CAPACITY};
use crate::skin::{MAX_EVENT_DELTA_FORCE, MAX_EVENT_DELTA_PROXIMITY, Transport};

/// Behaviour presets known to the controller fusion.
pub const BEHAVIOURS: &[&str] = &["reactive", "joint-compliant", "joint-spline", "kinesthetic"];

/// Largest cell id; 0x3FFF is the wire's "all cells".
pub const MAX_CELL_ID: u16 = 0x3FFE;

/// Most `[[skin.box]]` entries: each box gets its own socket and a preallocated queue.
pub const MAX_BOXES: usize = 64;

/// Tolerance on |q| = 1 for cell rotations.
pub const UNIT_QUATERNION_TOL: f64 = 1e-6;

/// A problem at a key path.
pub struct Problem {
    pub path: Vec<Seg>,
    pub message: String,
}

#[derive(Default)]
pub struct Problems(pub Vec<Problem>);

impl Problems {
    pub(super) fn push(&mut self, path: Vec<Seg>, message: impl Into<String>) {
        self.0.push(Problem { path, message: message.into() });
    }

    /// `v` inside `range` ([`ranges`]); returns whether it was.
    fn range(&mut self, path: Vec<Seg>, range: &Range, v: f64) -> bool {
        let r = range.check(v);
        let ok = r.is_ok();
        if let Err(m) = r {
            self.push(path, m);
        }
        ok
    }

    /// Every element of `values` inside `range`, each element named `{element} N`.
    fn range_each(&mut self, path: Vec<Seg>, range: &Range, values: &[f64], element: &str) -> bool {
        let r = range.check_each(values, element);
        let ok = r.is_ok();
        if let Err(m) = r {
            self.push(path, m);
        }
        ok
    }
}

fn p(segs: &[Seg]) -> Vec<Seg> {
    segs.to_vec()
}

/// Checks everything in the main file except the cell rows (see [`check_cells`]).
pub fn check(file: &ConfigFile, problems: &mut Problems) {
    check_robot(file, problems);
    check_skin(file, problems);
    let t = &file.thresholds;
    for (name, range, v) in [
        ("f_c_th", &ranges::F_C_TH, t.f_c_th),
        ("f_p_th", &ranges::F_P_TH, t.f_p_th),
        ("f_z_th", &ranges::F_Z_TH, t.f_z_th),
        ("f_z_e_th", &ranges::F_Z_E_TH, t.f_z_e_th),
        ("q_e_th", &ranges::Q_E_TH, t.q_e_th),
    ] {
        problems.range(p(&[Key("thresholds"), Key(name)]), range, v);
    }
    let g = &file.gains;
    for (name, range, v) in [("alpha_c", &ranges::ALPHA_C, g.alpha_c), ("alpha_p", &ranges::ALPHA_P, g.alpha_p)] {
        problems.range(p(&[Key("gains"), Key(name)]), range, v);
    }
    let r = &file.rtde;
    problems.range(p(&[Key("rtde"), Key("frequency")]), &ranges::RTDE_FREQUENCY, r.frequency);
    if !(24..=40).contains(&r.input_register_base) {
        problems.push(
            p(&[Key("rtde"), Key("input_register_base")]),
            format!(
                "must be in 24..=40 (registers 0-23 belong to fieldbus interfaces; skind uses 8 registers from the base), got {}",
                r.input_register_base
            ),
        );
    }
    if !(24..=40).contains(&r.output_register_base) {
        problems.push(
            p(&[Key("rtde"), Key("output_register_base")]),
            format!("must be in 24..=40, got {}", r.output_register_base),
        );
    }
    if let Err(m) = check_host(&r.host) {
        problems.push(p(&[Key("rtde"), Key("host")]), m);
    }
    problems.range(p(&[Key("rtde"), Key("acceleration")]), &ranges::RTDE_ACCELERATION, r.acceleration);
    problems.range(
        p(&[Key("rtde"), Key("connect_timeout_ms")]),
        &ranges::RTDE_CONNECT_TIMEOUT_MS,
        r.connect_timeout_ms as f64,
    );
    // A stream counts as lost after `stale_after_ms` without a package: at least two package
    // periods, so that one late package is not a loss. The controller sends at `frequency` capped
    // by its own maximum: 125 Hz on a CB3 ("ur5"), 500 Hz on an e-Series ("ur5e"); a "custom"
    // model may be either, so the slower one is assumed.
    if r.frequency.is_finite() && r.frequency > 0.0 {
        let (controller_hz, controller) = match file.robot.model.as_str() {
            "ur5e" => (E_SERIES_CONTROLLER_HZ, "an e-Series controller (robot.model = \"ur5e\")"),
            "ur5" => (SLOWEST_CONTROLLER_HZ, "a CB3 controller (robot.model = \"ur5\")"),
            _ => (SLOWEST_CONTROLLER_HZ, "a CB3 controller, assumed for robot.model = \"custom\" (the slower kind)"),
        };
        let period_ms = 1000.0 / r.frequency.min(controller_hz);
        if (r.stale_after_ms as f64) < 2.0 * period_ms {
            problems.push(
                p(&[Key("rtde"), Key("stale_after_ms")]),
                format!(
                    "must be at least two robot-state periods, {} ms: with rtde.frequency = {} Hz on {controller} \
                     (at most {controller_hz} Hz) a state comes every {period_ms} ms, so stale_after_ms = {} \
                     would report every state stale; got {}",
                    (2.0 * period_ms).ceil(),
                    r.frequency,
                    r.stale_after_ms,
                    r.stale_after_ms
                ),
            );
        }
    }
    if r.hold_watchdog_ms < r.stale_after_ms || r.hold_watchdog_ms > 10_000 {
        problems.push(
            p(&[Key("rtde"), Key("hold_watchdog_ms")]),
            format!(
                "the hold watchdog must be between stale_after_ms ({} ms) and 10000 ms, got {}",
                r.stale_after_ms, r.hold_watchdog_ms
            ),
        );
    }
    let rt = &file.runtime;
    if !(100..=100_000).contains(&rt.period_us) {
        problems.push(
            p(&[Key("runtime"), Key("period_us")]),
            format!("the control period must be positive, in 100..=100000 us, got {}", rt.period_us),
        );
    }
    if !(1..=99).contains(&rt.rt_priority) {
        problems.push(
            p(&[Key("runtime"), Key("rt_priority")]),
            format!("SCHED_FIFO priorities are 1..=99, got {}", rt.rt_priority),
        );
    }
    if rt.link_priority != 0 && !(1..=99).contains(&rt.link_priority) {
        problems.push(
            p(&[Key("runtime"), Key("link_priority")]),
            format!("SCHED_FIFO priorities are 1..=99 (0: normal scheduling), got {}", rt.link_priority),
        );
    } else if rt.link_priority >= rt.rt_priority && (1..=99).contains(&rt.rt_priority) {
        problems.push(
            p(&[Key("runtime"), Key("link_priority")]),
            format!(
                "must be below the control thread's rt_priority {} (the tick must preempt the link), got {}",
                rt.rt_priority, rt.link_priority
            ),
        );
    }
    // The ingress queues whole frames (pipeline::accept, runtime::queue).
    use skin_protocol::EVENTS_PER_ETHERNET_FRAME as MAX_RECORDS;
    if !(MIN_QUEUE_CAPACITY..=MAX_QUEUE_CAPACITY).contains(&rt.queue_capacity) {
        problems.push(
            p(&[Key("runtime"), Key("queue_capacity")]),
            format!(
                "must be {MIN_QUEUE_CAPACITY}..={MAX_QUEUE_CAPACITY} records (at least 4 whole frames of {MAX_RECORDS} \
                 records and their markers), got {}",
                rt.queue_capacity
            ),
        );
    }
    // The fault ramp and the controlled stop brake at this; speedj takes at most 40 rad/s^2. It may
    // exceed [control.limits] accel_max: a fault may brake harder than normal motion does.
    problems.range(p(&[Key("runtime"), Key("fault_deceleration")]), &ranges::FAULT_DECELERATION, rt.fault_deceleration);
    // Data mode: a box sends a frame per sample period; a silence shorter than two of them would
    // fault on every frame (or on one late frame).
    let rate = file.skin.sample_rate_hz;
    if rate.is_finite() && rate > 0.0 {
        let frame_ms = 1000.0 / rate;
        if (rt.skin_silence_ms as f64) < 2.0 * frame_ms {
            problems.push(
                p(&[Key("runtime"), Key("skin_silence_ms")]),
                format!(
                    "must be at least two sample periods, {} ms: with skin.sample_rate_hz = {rate} a box sends a \
                     frame every {frame_ms} ms; got {}",
                    (2.0 * frame_ms).ceil(),
                    rt.skin_silence_ms
                ),
            );
        }
    } else if rt.skin_silence_ms == 0 {
        problems.push(p(&[Key("runtime"), Key("skin_silence_ms")]), "must be > 0 ms");
    }
    // Event mode: a box sends a heartbeat every BOX_HEARTBEAT_PERIOD_MS (protocol/SPEC.md 3.2).
    if rt.heartbeat_timeout_ms < 2 * BOX_HEARTBEAT_PERIOD_MS {
        problems.push(
            p(&[Key("runtime"), Key("heartbeat_timeout_ms")]),
            format!(
                "must be at least two heartbeat periods, {} ms: a box sends a heartbeat every \
                 {BOX_HEARTBEAT_PERIOD_MS} ms (protocol/SPEC.md 3.2); got {}",
                2 * BOX_HEARTBEAT_PERIOD_MS,
                rt.heartbeat_timeout_ms
            ),
        );
    }
    if rt.rest_period_ms != 0 {
        let half = rt.heartbeat_timeout_ms / 2;
        if rt.rest_period_ms.saturating_mul(1000) < rt.period_us || rt.rest_period_ms > half {
            problems.push(
                p(&[Key("runtime"), Key("rest_period_ms")]),
                format!(
                    "must be 0 (never rest) or between the control period and half of heartbeat_timeout_ms \
                     ({half} ms), so that a resting loop still notices missed heartbeats in time; got {}",
                    rt.rest_period_ms
                ),
            );
        }
    }
    if rt.rest_after_ms > 10_000 {
        problems.push(
            p(&[Key("runtime"), Key("rest_after_ms")]),
            format!("must be at most 10000 ms of quiet before resting, got {}", rt.rest_after_ms),
        );
    }
    problems.range(p(&[Key("runtime"), Key("rest_velocity")]), &ranges::REST_VELOCITY, rt.rest_velocity);
    check_control(file, problems);
}

/// The fusion weights of eq. 16. The virtual robot carries the model's whole G(q), so the fused G
/// must cancel it exactly (w_gravity = 1): with 0.9 an untouched arm sank 0.2 rad in 3 s, with 0
/// its shoulder fell 1.9 rad. A negative skin weight drives the arm into the person pushing it, a
/// negative damping weight is negative damping; and without the joint controller (w_joint = 0)
/// only the damping w_d D plus the virtual robot's friction D_f brings a released arm to rest,
/// so it must not be 0 on any joint.
fn check_weights(c: &super::schema::ControlSection, problems: &mut Problems) {
    let at = |k: &'static str| vec![Key("control"), Key("weights"), Key(k)];
    let w = &c.weights;
    for (k, v) in [("skin", w.skin), ("joint", w.joint), ("damping", w.damping)] {
        if let Some(v) = v {
            problems.range(at(k), &ranges::WEIGHT, v);
        }
    }
    if let Some(v) = w.gravity.filter(|v| *v != 1.0) {
        problems.push(
            at("gravity"),
            format!(
                "the gravity weight must be 1, got {v}: the virtual robot carries the whole G(q), and any other \
                 weight lets an untouched arm sink or rise"
            ),
        );
    }
    let Some(preset) = crate::control::behaviour::Preset::from_name(&c.behaviour) else { return };
    let defaults = preset.weights();
    let (joint, damping) = (w.joint.unwrap_or(defaults.joint), w.damping.unwrap_or(defaults.damping));
    if joint == 0.0 && ranges::WEIGHT.contains(damping) {
        let d = c.gains.damping.unwrap_or(preset.damping());
        let f = c.resolver.friction.unwrap_or(preset.friction());
        if let Some(j) = (0..6).find(|&j| damping * d[j] + f[j] <= 0.0) {
            problems.push(
                at("damping"),
                format!(
                    "`{}` has no joint controller (weight 0), so only the damping (weight {damping} x D) and the \
                     resolver's friction bring a released arm to rest: on joint {} both are 0 and the arm would \
                     coast to its limit",
                    c.behaviour,
                    j + 1
                ),
            );
        }
    }
}

fn check_control(file: &ConfigFile, problems: &mut Problems) {
    let c = &file.control;
    let at = |segs: &[&'static str]| {
        let mut v = vec![Key("control")];
        v.extend(segs.iter().map(|s| Key(s)));
        v
    };
    if !BEHAVIOURS.contains(&c.behaviour.as_str()) {
        problems.push(
            at(&["behaviour"]),
            format!("unknown behaviour `{}`; allowed: {}", c.behaviour, BEHAVIOURS.join(", ")),
        );
    }
    // Position limits of the robot, for q_d, q_g and the soft limits.
    let robot_limits: Option<[(f64, f64); 6]> = match file.robot.model.as_str() {
        "ur5" | "ur5e" => Some([(-2.0 * core::f64::consts::PI, 2.0 * core::f64::consts::PI); 6]),
        "custom" if file.robot.joints.len() == 6 => {
            Some(core::array::from_fn(|i| (file.robot.joints[i].q_min, file.robot.joints[i].q_max)))
        }
        _ => None,
    };
    if c.q_g.is_none() && c.behaviour == "joint-spline" {
        problems.push(at(&["behaviour"]), "`joint-spline` needs a goal: set `q_g = [..6 angles..]` in [control]")
    }
    problems.range(at(&["t_f"]), &ranges::T_F, c.t_f);
    check_weights(c, problems);
    let g = &c.gains;
    if let Some(d) = &g.damping {
        problems.range_each(at(&["gains", "damping"]), &ranges::DAMPING, d, "joint");
    }
    problems.range_each(at(&["gains", "k_d"]), &ranges::K_D, &g.k_d, "joint");
    problems.range_each(at(&["gains", "k_i1"]), &ranges::K_I1, &g.k_i1, "joint");
    problems.range_each(at(&["gains", "k_i2"]), &ranges::K_I2, &g.k_i2, "joint");
    for (k, range, v) in [
        ("mu", &ranges::MU, g.mu),
        ("epsilon", &ranges::EPSILON, g.epsilon),
        ("delta", &ranges::DELTA, g.delta),
        ("kappa", &ranges::KAPPA, g.kappa),
        ("t_b", &ranges::T_B, g.t_b),
        ("kp_min", &ranges::KP_MIN, g.kp_min),
        ("touch_threshold", &ranges::TOUCH_THRESHOLD, g.touch_threshold),
    ] {
        problems.range(at(&["gains", k]), range, v);
    }
    let r = &c.resolver;
    if let Some(f) = &r.friction {
        problems.range_each(at(&["resolver", "friction"]), &ranges::FRICTION, f, "joint");
    }
    problems.range_each(at(&["resolver", "armature"]), &ranges::ARMATURE, &r.armature, "joint");
    for (k, range, v) in [
        ("kp_v", &ranges::KP_V, r.kp_v),
        ("ki_v", &ranges::KI_V, r.ki_v),
        ("i_limit", &ranges::I_LIMIT, r.i_limit),
        ("tracking_error_max", &ranges::TRACKING_ERROR_MAX, r.tracking_error_max),
    ] {
        problems.range(at(&["resolver", k]), range, v);
    }
    let nyquist = 0.5e6 / file.runtime.period_us.max(1) as f64;
    if !(r.estimator_hz.is_finite() && r.estimator_hz > 0.0 && r.estimator_hz < nyquist) {
        problems.push(
            at(&["resolver", "estimator_hz"]),
            format!(
                "the estimator cut-off must be in (0, {nyquist}) Hz (half the control rate), got {}",
                r.estimator_hz
            ),
        );
    }
    let l = &c.limits;
    let positive6 = |problems: &mut Problems, path: Vec<Seg>, v: &[f64; 6], what: &str| {
        if v.iter().any(|x| !x.is_finite() || *x <= 0.0) {
            problems.push(path, format!("{what}: 6 finite numbers > 0, got {v:?}"));
        }
    };
    if !(l.filter_hz.is_finite() && l.filter_hz > 0.0 && l.filter_hz < nyquist) {
        problems.push(
            at(&["limits", "filter_hz"]),
            format!("the low-pass cut-off must be in (0, {nyquist}) Hz (half the control rate), got {}", l.filter_hz),
        );
    }
    positive6(problems, at(&["limits", "accel_max"]), &l.accel_max, "acceleration limits [rad/s^2]");
    // The arm follows the command at speedj's acceleration, no faster; the soft limits brake at
    // accel_max counting on the arm following (control::behaviour::braking).
    let speedj = file.rtde.acceleration;
    let speedj_ok = speedj.is_finite() && speedj > 0.0 && speedj <= SPEEDJ_MAX_ACCELERATION;
    let (bound, whose) =
        if speedj_ok { (speedj, "[rtde] acceleration") } else { (SPEEDJ_MAX_ACCELERATION, "speedj's limit") };
    if let Some(j) = (0..6).find(|&j| l.accel_max[j] > bound) {
        problems.push(
            at(&["limits", "accel_max"]),
            format!(
                "joint {} acceleration limit {} rad/s^2: at most {bound} ({whose}, the acceleration the arm follows \
                 the command at: the soft limits brake at accel_max counting on it)",
                j + 1,
                l.accel_max[j],
            ),
        );
    }
    if l.lag_periods > MAX_LAG_PERIODS {
        problems.push(
            at(&["limits", "lag_periods"]),
            format!("the measured position's lag must be 0..={MAX_LAG_PERIODS} control periods, got {}", l.lag_periods),
        );
    }
    positive6(problems, at(&["limits", "qd_max"]), &l.qd_max, "velocity limits [rad/s]");
    let robot_qd_max: Option<[f64; 6]> = match file.robot.model.as_str() {
        "ur5" | "ur5e" => Some([core::f64::consts::PI; 6]),
        "custom" if file.robot.joints.len() == 6 => Some(core::array::from_fn(|i| file.robot.joints[i].qd_max)),
        _ => None,
    };
    if let Some(lim) = robot_qd_max {
        if let Some(j) = (0..6).find(|&j| l.qd_max[j] > lim[j]) {
            problems.push(
                at(&["limits", "qd_max"]),
                format!("joint {} velocity clamp {} rad/s exceeds the robot's limit {}", j + 1, l.qd_max[j], lim[j]),
            );
        }
    }
    let margin = l.position_margin;
    let margin_ok = problems.range(at(&["limits", "position_margin"]), &ranges::POSITION_MARGIN, margin)
        && match robot_limits.and_then(|lim| lim.iter().position(|(lo, hi)| 2.0 * margin >= hi - lo)) {
            None => true,
            Some(j) => {
                problems.push(
                    at(&["limits", "position_margin"]),
                    format!("a margin of {margin} rad on both sides leaves joint {} no range", j + 1),
                );
                false
            }
        };
    for (k, v) in [("q_min", &l.q_min), ("q_max", &l.q_max)] {
        if let Some(v) = v {
            if v.iter().any(|x| !x.is_finite()) {
                problems.push(at(&["limits", k]), format!("{k} must be 6 finite joint angles [rad]"));
            } else if let Some(lim) = robot_limits.filter(|_| margin_ok) {
                if let Some(j) = (0..6).find(|&j| v[j] < lim[j].0 + margin || v[j] > lim[j].1 - margin) {
                    problems.push(
                        at(&["limits", k]),
                        format!(
                            "joint {}: soft limit {} rad lies outside [{}, {}], the robot's limits less position_margin ({margin} rad)",
                            j + 1,
                            v[j],
                            lim[j].0 + margin,
                            lim[j].1 - margin
                        ),
                    );
                }
            }
        }
    }
    let mut soft_ok = true;
    if let (Some(lo), Some(hi)) = (&l.q_min, &l.q_max) {
        if let Some(j) = (0..6).find(|&j| lo[j] >= hi[j]) {
            soft_ok = false;
            problems.push(
                at(&["limits", "q_min"]),
                format!("joint {}: need q_min < q_max, got {} and {}", j + 1, lo[j], hi[j]),
            );
        }
    }
    // q_d (eq. 14) and q_g (eq. 15) must lie inside the soft limits the arm is held within. A
    // target beyond them would be chased forever against the limit.
    let soft_limits = robot_limits.filter(|_| margin_ok && soft_ok).map(|lim| l.soft_position_limits(lim));
    for (key, v) in [("q_d", &c.q_d), ("q_g", &c.q_g)] {
        let Some(v) = v else { continue };
        if v.iter().any(|x| !x.is_finite()) {
            problems.push(at(&[key]), format!("{key} must be 6 finite joint angles [rad]"));
        } else if let Some((lo, hi)) = soft_limits {
            if let Some(j) = (0..6).find(|&j| v[j] < lo[j] || v[j] > hi[j]) {
                let whose = if l.q_min.is_some() || l.q_max.is_some() {
                    "[control.limits] q_min / q_max"
                } else {
                    "the robot's limits less position_margin"
                };
                problems.push(
                    at(&[key]),
                    format!(
                        "joint {} of {key} is {} rad, outside the soft limits [{}, {}] ({whose}): the arm could never reach it",
                        j + 1,
                        v[j],
                        lo[j],
                        hi[j]
                    ),
                );
            }
        }
    }
}

fn check_robot(file: &ConfigFile, problems: &mut Problems) {
    let r = &file.robot;
    match r.model.as_str() {
        "ur5" | "ur5e" => {
            if !r.joints.is_empty() {
                problems.push(
                    p(&[Key("robot"), Key("joint")]),
                    format!(
                        "`[[robot.joint]]` rows are only allowed with model = \"custom\" (model is \"{}\")",
                        r.model
                    ),
                );
            }
        }
        "custom" => {
            if r.joints.len() != 6 {
                problems.push(
                    p(&[Key("robot"), Key("joint")]),
                    format!("a custom robot needs exactly 6 `[[robot.joint]]` rows, found {}", r.joints.len()),
                );
            }
            for (n, j) in r.joints.iter().enumerate() {
                check_joint(n, j, problems);
            }
        }
        other => problems.push(
            p(&[Key("robot"), Key("model")]),
            format!("unknown robot model `{other}`; allowed: ur5, ur5e, custom"),
        ),
    }
}

fn check_joint(n: usize, j: &JointEntry, problems: &mut Problems) {
    let at = |k: &'static str| p(&[Key("robot"), Key("joint"), Index(n), Key(k)]);
    for (k, range, v) in [
        ("a", &ranges::JOINT_LENGTH, j.a),
        ("d", &ranges::JOINT_LENGTH, j.d),
        ("alpha", &ranges::JOINT_ANGLE, j.alpha),
        ("theta_offset", &ranges::JOINT_ANGLE, j.theta_offset),
        ("mass", &ranges::JOINT_MASS, j.mass),
        ("qd_max", &ranges::JOINT_QD_MAX, j.qd_max),
        ("tau_max", &ranges::JOINT_TAU_MAX, j.tau_max),
    ] {
        problems.range(at(k), range, v);
    }
    problems.range_each(at("com"), &ranges::JOINT_COM, &j.com, "axis");
    if problems.range_each(at("inertia"), &ranges::JOINT_INERTIA, &j.inertia, "element")
        && j.inertia[..3].iter().any(|&v| v < 0.0)
    {
        problems.push(at("inertia"), "inertia is [ixx, iyy, izz, ixy, ixz, iyz] with ixx, iyy, izz >= 0");
    }
    let q_ok = problems.range(at("q_min"), &ranges::JOINT_POSITION, j.q_min)
        & problems.range(at("q_max"), &ranges::JOINT_POSITION, j.q_max);
    if q_ok && j.q_min >= j.q_max {
        problems.push(at("q_min"), format!("need q_min < q_max, got {} and {}", j.q_min, j.q_max));
    }
}

/// `[skin] event_delta_force` (and the control socket's `set_event_deltas`): at most
/// [`MAX_EVENT_DELTA_FORCE`].
pub fn check_event_delta_force(force: u16) -> Result<(), String> {
    check_event_delta(force, MAX_EVENT_DELTA_FORCE, "a force channel reads 0..=1023 counts")
}

/// `[skin] event_delta_proximity` (and `set_event_deltas`): at most [`MAX_EVENT_DELTA_PROXIMITY`].
pub fn check_event_delta_proximity(proximity: u16) -> Result<(), String> {
    check_event_delta(proximity, MAX_EVENT_DELTA_PROXIMITY, "a proximity channel reads 0..=65535 counts")
}

/// A box sends a channel when it moved by more than the delta: a delta above `max` (the channel's
/// range less one) never sends.
fn check_event_delta(delta: u16, max: u16, range: &str) -> Result<(), String> {
    if delta > max {
        return Err(format!(
            "must be below {}: {range}, so no change exceeds {delta} (no event would ever be sent)",
            u32::from(max) + 1
        ));
    }
    Ok(())
}

fn check_skin(file: &ConfigFile, problems: &mut Problems) {
    let s = &file.skin;
    if !(s.sample_rate_hz.is_finite() && s.sample_rate_hz >= 1.0 && s.sample_rate_hz <= 1000.0) {
        problems.push(
            p(&[Key("skin"), Key("sample_rate_hz")]),
            format!("must be in [1, 1000] Hz, got {}", s.sample_rate_hz),
        );
    } else if s.sample_rate_hz.fract() != 0.0 {
        problems.push(
            p(&[Key("skin"), Key("sample_rate_hz")]),
            format!("the boxes take a whole number of Hz (SET_RATE), got {}", s.sample_rate_hz),
        );
    }
    if let Err(e) = check_event_delta_force(s.event_delta_force) {
        problems.push(p(&[Key("skin"), Key("event_delta_force")]), e);
    }
    if let Err(e) = check_event_delta_proximity(s.event_delta_proximity) {
        problems.push(p(&[Key("skin"), Key("event_delta_proximity")]), e);
    }
    if s.boxes.is_empty() {
        problems.push(p(&[Key("skin")]), "at least one `[[skin.box]]` is needed");
    }
    if s.boxes.len() > MAX_BOXES {
        problems.push(
            p(&[Key("skin"), Key("box"), Index(MAX_BOXES)]),
            format!(
                "at most {MAX_BOXES} interface boxes (each gets its own socket and a queue of \
                 runtime.queue_capacity records), found {}",
                s.boxes.len()
            ),
        );
    }
    // No cells at all is [`check_cells`]'s, for inline rows and a cells file alike.
    if s.cells_file.is_some() && !s.cells.is_empty() {
        problems.push(
            p(&[Key("skin"), Key("cells_file")]),
            "give the cell table either as `cells_file` or as inline `[[skin.cell]]` rows, not both",
        );
    }
    let mut ids = HashMap::with_capacity(s.boxes.len());
    let mut listens: HashMap<SocketAddr, u16> = HashMap::with_capacity(s.boxes.len());
    for (n, b) in s.boxes.iter().enumerate() {
        let at = |k: &'static str| p(&[Key("skin"), Key("box"), Index(n), Key(k)]);
        if let Some(first) = ids.get(&b.id) {
            problems.push(at("id"), format!("duplicate interface-box id {} (first at row {first})", b.id));
        } else {
            ids.insert(b.id, n);
        }
        match b.transport {
            Transport::Udp => {
                match &b.listen {
                    None => problems
                        .push(at("transport"), "a UDP box needs `listen = \"IP:PORT\"` (the address skind binds)"),
                    Some(l) => match l.parse::<SocketAddr>() {
                        Err(_) => problems.push(at("listen"), format!("`{l}` is not an IP:PORT socket address")),
                        // Each box binds its own socket: a second bind of one address fails at
                        // start (EADDRINUSE), port 0 (any free port) excepted.
                        Ok(addr) if addr.port() != 0 => {
                            if let Some(first) = listens.get(&addr) {
                                problems.push(
                                    at("listen"),
                                    format!(
                                        "boxes {first} and {} both listen on {addr}: each box needs its own address \
                                         (the second could not bind it)",
                                        b.id
                                    ),
                                );
                            } else {
                                listens.insert(addr, b.id);
                            }
                        }
                        Ok(_) => {}
                    },
                }
                if b.source.parse::<IpAddr>().is_err() {
                    problems
                        .push(at("source"), format!("a UDP box's source must be an IP address, got `{}`", b.source));
                }
                if let Some(c) = &b.command {
                    if c.parse::<SocketAddr>().is_err() {
                        problems.push(at("command"), format!("`{c}` is not an IP:PORT socket address"));
                    }
                }
            }
            Transport::Ethernet => {
                if b.interface.as_deref().is_none_or(str::is_empty) {
                    problems.push(at("transport"), "an Ethernet box needs `interface = \"NAME\"`");
                }
                if crate::runtime::net::parse_mac(&b.source).is_err() {
                    problems.push(
                        at("source"),
                        format!("an Ethernet box's source must be a MAC aa:bb:cc:dd:ee:ff, got `{}`", b.source),
                    );
                }
            }
        }
        if b.recv_buffer < 65536 {
            problems.push(at("recv_buffer"), format!("must be at least 65536 bytes, got {}", b.recv_buffer));
        }
    }
}

/// Checks cell rows; `root` is the path of the array (`skin.cell` or `cell`), `max_offset` the
/// farthest a cell may lie from its link's frame ([`cell_offset_limit`]). Linear in the rows.
/// An empty table is refused, inline or in a cells file: a skin without cells senses nothing.
pub fn check_cells(cells: &[CellEntry], box_ids: &[u16], max_offset: f64, root: &[Seg], problems: &mut Problems) {
    if cells.is_empty() {
        let inline = root.first() == Some(&Key("skin"));
        problems.push(
            root.to_vec(),
            if inline {
                "no cells: set `cells_file` or add `[[skin.cell]]` rows"
            } else {
                "no cells: the cells file has no `[[cell]]` rows (a skin without cells senses nothing)"
            },
        );
    }
    let mut seen = std::collections::HashMap::with_capacity(cells.len());
    for (n, c) in cells.iter().enumerate() {
        let at = |k: &'static str| {
            let mut v = root.to_vec();
            v.push(Index(n));
            v.push(Key(k));
            v
        };
        if c.id == 0 || c.id > MAX_CELL_ID {
            problems.push(
                at("id"),
                format!("cell ids are 14-bit, 1..={MAX_CELL_ID} (0x3FFF means all cells), got {}", c.id),
            );
        }
        match seen.entry(c.id) {
            std::collections::hash_map::Entry::Occupied(first) => {
                problems.push(at("id"), format!("duplicate cell id {} (first at row {})", c.id, first.get()));
            }
            std::collections::hash_map::Entry::Vacant(v) => {
                v.insert(n);
            }
        }
        if !(1..=6).contains(&c.link) {
            problems.push(at("link"), format!("link index k must be 1..=6 (the robot has 6 joints), got {}", c.link));
        }
        let offset = c.translation.iter().map(|v| v * v).sum::<f64>().sqrt();
        if !offset.is_finite() || offset > max_offset {
            problems.push(
                at("translation"),
                format!(
                    "a cell lies on its link: its translation must be 3 finite numbers at most {max_offset} m from \
                     the link's frame (the robot's longest link plus {CELL_OFFSET_MARGIN} m), got {:?}, {offset} m",
                    c.translation
                ),
            );
        }
        let norm = c.rotation.iter().map(|v| v * v).sum::<f64>().sqrt();
        if !norm.is_finite() || (norm - 1.0).abs() > UNIT_QUATERNION_TOL {
            problems.push(
                at("rotation"),
                format!(
                    "rotation is a unit quaternion [w, x, y, z]; its norm is {norm}, allowed 1 +- {UNIT_QUATERNION_TOL}"
                ),
            );
        }
        if let Some(b) = c.box_id {
            if !box_ids.contains(&b) {
                problems.push(at("box"), format!("interface box {b} is not configured; boxes: {box_ids:?}"));
            }
        }
        problems.range_each(at("baseline"), &ranges::CELL_BASELINE, &c.baseline, "channel");
        problems.range_each(at("scale"), &ranges::CELL_SCALE, &c.scale, "channel");
    }
}

/// How far beyond the robot's longest link a cell may lie from its link's frame [m]: the radius
/// of a link housing and the skin on it.
pub const CELL_OFFSET_MARGIN: f64 = 0.1;

/// The farthest a cell may lie from the DH frame of its link [m]: the robot's longest link
/// (hypot(a, d) of its DH table: 0.425 m on a UR5) plus [`CELL_OFFSET_MARGIN`]. A custom robot
/// whose table is not valid is held to a UR5's.
pub fn cell_offset_limit(file: &ConfigFile) -> f64 {
    let longest = |dh: &mut dyn Iterator<Item = (f64, f64)>| dh.map(|(a, d)| a.hypot(d)).fold(0.0, f64::max);
    let model = match file.robot.model.as_str() {
        "ur5e" => crate::model::RobotModel::ur5e(),
        _ => crate::model::RobotModel::ur5(),
    };
    let builtin = longest(&mut model.dh.iter().map(|j| (j.a, j.d)));
    let link = match file.robot.model.as_str() {
        "custom" => {
            let j = &file.robot.joints;
            let valid = j.len() == 6
                && j.iter().all(|j| ranges::JOINT_LENGTH.contains(j.a) && ranges::JOINT_LENGTH.contains(j.d));
            if valid { longest(&mut j.iter().map(|j| (j.a, j.d))) } else { builtin }
        }
        _ => builtin,
    };
    link + CELL_OFFSET_MARGIN
}

/// `[rtde] host`: required (there is no default robot), an IP address or a host name (RFC 1123:
/// labels of letters, digits and `-`, at most 63 characters each and 253 in all).
fn check_host(host: &str) -> Result<(), String> {
    if host.is_empty() {
        return Err("required: the robot controller's IP address or host name (there is no default)".into());
    }
    if host.parse::<IpAddr>().is_ok() {
        return Ok(());
    }
    let label_ok = |l: &str| {
        !l.is_empty()
            && l.len() <= 63
            && l.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'-')
            && !l.starts_with('-')
            && !l.ends_with('-')
    };
    if host.len() <= 253 && host.trim_end_matches('.').split('.').all(label_ok) {
        Ok(())
    } else {
        let shown: String = host.chars().take(64).collect();
        Err(format!("`{shown}` is neither an IP address nor a host name (letters, digits, `-` and `.`)"))
    }
}
