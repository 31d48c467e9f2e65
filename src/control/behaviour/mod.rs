//! Behaviours of the second paper (Sec. IV): controllers, fusion (eq. 16), the torque resolver
//! (Fig. 4) and output conditioning, behind one allocation-free per-tick API for the daemon.
//!
//! ```text
//! tau_skin (torque core) --+
//! G(q_v), -D qd_v ---------+--> eq. 16 --> tau_sum --> virtual robot --> q_v, qd_v
//! joint control eq. 9-15 --+                                   |
//!                                   real q, qd --> inner PI + feed-forward --> conditioning --> qd_cmd
//! ```
//!
//! The controllers act on the virtual robot's state (q_v, qd_v): the virtual robot is the plant
//! tau_sum drives (Fig. 4), it is re-initialised from the real robot on [`Behaviour::reset`], and the
//! inner velocity loop keeps the real robot on it. G(q_v) therefore cancels the virtual robot's
//! gravity exactly, so a released arm stays where it is. tau_skin comes from the real robot's pose
//! (the cells are where the real arm is).
//!
//! Use: [`Behaviour::new`] (allocates nothing after it returns), [`Behaviour::reset`] on start and
//! after every fault, then one [`Behaviour::tick`] per control period with the time passed in.
//! Setters take effect at the next tick. See docs/behaviours.md.

// Joint-indexed loops read like the equations (tau_j, M_ij); iterator chains would hide that.
#![allow(clippy::needless_range_loop)]

pub mod braking;
pub mod conditioning;
pub mod fusion;
pub mod gd;
pub mod joint;
pub mod params;
pub mod resolver;
pub mod spline;
pub mod tbg;

use nalgebra::Matrix6;

pub use braking::{InFlight, MAX_LAG_PERIODS, approach_speed, stop_speed};
pub use conditioning::{Conditioned, Conditioner, limit_positions};
pub use fusion::{Contributions, fuse};
pub use joint::{JointControl, JointReference, SlidingModeTerms};
pub use params::{BehaviourParams, JointGains, Limits, Preset, ResolverParams, Weights};
pub use resolver::Resolver;

use crate::model::dynamics::{Dynamics, mass_matrix_at, rnea_at};
use crate::model::{DOF, RobotModel};

/// Flags of one behaviour tick, a flat set (libfranka's reflex style).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct BehaviourFlags(pub u32);

impl BehaviourFlags {
    /// tau_sum was clamped to the robot's torque limits.
    pub const TAU_CLAMPED: BehaviourFlags = BehaviourFlags(1 << 0);
    /// tau_skin had a non-finite entry; it was taken as 0.
    pub const SKIN_NON_FINITE: BehaviourFlags = BehaviourFlags(1 << 1);
    /// The virtual robot's step failed; it was re-initialised from the real robot.
    pub const VIRTUAL_RESET: BehaviourFlags = BehaviourFlags(1 << 2);
    /// The virtual robot was held inside the position or velocity limits.
    pub const VIRTUAL_LIMITED: BehaviourFlags = BehaviourFlags(1 << 3);
    /// |q_v - q| exceeds `tracking_error_max`: the real robot does not follow.
    pub const TRACKING_ERROR: BehaviourFlags = BehaviourFlags(1 << 4);
    /// Conditioning: the rate limit acted.
    pub const RATE_LIMITED: BehaviourFlags = BehaviourFlags(1 << 5);
    /// Conditioning: the command was not finite and was replaced by a deceleration.
    pub const NON_FINITE: BehaviourFlags = BehaviourFlags(1 << 6);
    /// Conditioning: the velocity clamp acted.
    pub const VELOCITY_CLAMPED: BehaviourFlags = BehaviourFlags(1 << 7);
    /// Conditioning: the soft position limits acted.
    pub const POSITION_LIMITED: BehaviourFlags = BehaviourFlags(1 << 8);
    /// The measured q or qd was not finite: the command decelerates, the virtual robot holds.
    pub const BAD_STATE: BehaviourFlags = BehaviourFlags(1 << 9);
    /// dt was not finite or not in (0, 0.1] s; the nominal period was used.
    pub const BAD_DT: BehaviourFlags = BehaviourFlags(1 << 10);

    pub const fn empty() -> Self {
        BehaviourFlags(0)
    }
    pub const fn contains(self, other: BehaviourFlags) -> bool {
        self.0 & other.0 == other.0
    }
    pub fn insert(&mut self, other: BehaviourFlags) {
        self.0 |= other.0;
    }
    pub fn set(&mut self, other: BehaviourFlags, on: bool) {
        if on {
            self.insert(other);
        }
    }
    pub const fn is_empty(self) -> bool {
        self.0 == 0
    }
}

/// The result of one tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BehaviourOutput {
    /// Velocity interface: the conditioned joint velocity command [rad/s].
    pub qd_cmd: [f64; DOF],
    /// Position interface: the virtual robot's position [rad].
    pub q_v: [f64; DOF],
    pub qd_v: [f64; DOF],
    /// eq. 16.
    pub tau_sum: [f64; DOF],
    /// The controllers' outputs before weighting.
    pub contributions: Contributions,
    pub flags: BehaviourFlags,
}

/// One behaviour: controllers + fusion + resolver + conditioning, with all state preallocated.
#[derive(Debug, Clone)]
pub struct Behaviour {
    dynamics: Dynamics,
    params: BehaviourParams,
    joint: JointControl,
    resolver: Resolver,
    conditioner: Conditioner,
    /// q_i of eq. 15 and the active q_d, fixed at the first tick after a (re)start.
    q_i: [f64; DOF],
    q_d: [f64; DOF],
    anchored: bool,
    /// Per joint, +1 / -1 when its torque or virtual robot was held at its upper / lower limit
    /// in the last period (0 otherwise): the joint controller's integrals do not wind up into it.
    at_limit: [f64; DOF],
}

impl Behaviour {
    /// Builds the behaviour of `params` on `robot`. The virtual robot starts at q = 0; call
    /// [`Behaviour::reset`] with the real robot's state before the first tick.
    pub fn new(robot: &RobotModel, params: BehaviourParams) -> Self {
        Self {
            dynamics: Dynamics::new(robot),
            params,
            joint: JointControl::new(params.gains),
            resolver: Resolver::new(params.resolver),
            conditioner: Conditioner::new(params.limits),
            q_i: [0.0; DOF],
            q_d: [0.0; DOF],
            anchored: false,
            at_limit: [0.0; DOF],
        }
    }

    /// Re-initialises the virtual robot from the real robot's state (on start and after every
    /// fault); the joint controller restarts (t_0, q_i and a default q_d are taken at the next tick).
    pub fn reset(&mut self, q: &[f64; DOF], qd: &[f64; DOF]) {
        self.resolver.reset(q, qd);
        self.conditioner.reset(qd);
        self.restart_reference();
    }

    fn restart_reference(&mut self) {
        self.joint.restart();
        self.anchored = false;
        self.at_limit = [0.0; DOF];
    }

    pub fn params(&self) -> &BehaviourParams {
        &self.params
    }

    pub fn preset(&self) -> Preset {
        self.params.preset
    }

    pub fn dynamics(&self) -> &Dynamics {
        &self.dynamics
    }

    /// Switches the preset at run time: its weights, damping and friction replace the current ones,
    /// the joint controller restarts from the virtual robot's state; the virtual robot and the
    /// command continue without a jump.
    pub fn set_preset(&mut self, preset: Preset) {
        self.params.preset = preset;
        self.params.weights = preset.weights();
        self.params.damping = preset.damping();
        self.params.resolver.friction = preset.friction();
        self.resolver.params.friction = preset.friction();
        self.restart_reference();
    }

    /// New fusion weights (eq. 16). Refused unless the gravity weight is 1 (the virtual robot
    /// carries the whole G(q)) and the others are finite and >= 0, as the config requires.
    pub fn set_weights(&mut self, w: Weights) -> Result<(), String> {
        if w.gravity != 1.0 {
            return Err(format!("gravity weight {}: must be 1", w.gravity));
        }
        if [w.skin, w.joint, w.damping].iter().any(|v| !(v.is_finite() && *v >= 0.0)) {
            return Err(format!("weights {w:?}: skin, joint and damping must be finite and >= 0"));
        }
        self.params.weights = w;
        Ok(())
    }

    pub fn set_damping(&mut self, d: [f64; DOF]) {
        self.params.damping = d;
    }

    pub fn set_friction(&mut self, f: [f64; DOF]) {
        self.params.resolver.friction = f;
        self.resolver.params.friction = f;
    }

    /// New joint-controller gains; the integrals are kept.
    pub fn set_gains(&mut self, g: JointGains) {
        self.params.gains = g;
        self.joint.gains = g;
    }

    /// New fixed q_d (joint-compliant); `None`: the position at the next restart. Refused (and
    /// nothing changes) unless every value is finite; a q_d outside the soft limits is clamped
    /// into them at the restart.
    pub fn set_q_d(&mut self, q_d: Option<[f64; DOF]>) -> Result<(), String> {
        if let Some(v) = q_d.filter(|v| v.iter().any(|x| !x.is_finite())) {
            return Err(format!("q_d {v:?}: every joint must be a finite angle"));
        }
        self.params.q_d = q_d;
        self.restart_reference();
        Ok(())
    }

    /// New spline goal: a new spline from the current virtual position to q_g in t_f. Refused
    /// (and nothing changes) unless q_g is finite and t_f a finite time above 0 (a NaN t_f made
    /// the reference NaN: the virtual robot was reset on every tick and the controller did
    /// nothing, without a fault); q_g is clamped into the soft limits.
    pub fn set_goal(&mut self, q_g: [f64; DOF], t_f: f64) -> Result<(), String> {
        if q_g.iter().any(|x| !x.is_finite()) {
            return Err(format!("q_g {q_g:?}: every joint must be a finite angle"));
        }
        if !(t_f.is_finite() && t_f > 0.0) {
            return Err(format!("t_f {t_f}: must be a time above 0 s"));
        }
        self.params.q_g = Some(q_g);
        self.params.t_f = t_f;
        self.restart_reference();
        Ok(())
    }

    /// The virtual robot's state (q_v, qd_v).
    pub fn virtual_state(&self) -> ([f64; DOF], [f64; DOF]) {
        (self.resolver.q_v, self.resolver.qd_v)
    }

    /// The behaviour's own reference no longer moves at time `t`: no joint controller, or a fixed
    /// q_d, or a spline that has reached its goal (eq. 17-18 at t >= t_f). Only then can a quiet
    /// arm rest (the pipeline's rest, docs/runtime.md).
    pub fn reference_settled(&self, t: f64) -> bool {
        let p = &self.params;
        p.weights.joint == 0.0 || !p.preset.uses_spline() || (self.anchored && self.joint.elapsed(t) >= p.t_f)
    }

    /// The active q_d (after the first tick of a (re)start), for joint-compliant.
    pub fn q_d(&self) -> [f64; DOF] {
        self.q_d
    }

    /// One control period: `t` [s] the time (passed in, any origin), `dt` [s] the period, (q, qd)
    /// the real robot's measured state, `tau_skin` the skin torque (eq. 8). No allocation, no clock.
    pub fn tick(&mut self, t: f64, dt: f64, q: &[f64; DOF], qd: &[f64; DOF], tau_skin: &[f64; DOF]) -> BehaviourOutput {
        let mut flags = BehaviourFlags::empty();
        let dt = if dt.is_finite() && dt > 0.0 && dt <= 0.1 {
            dt
        } else {
            flags.insert(BehaviourFlags::BAD_DT);
            self.params.period
        };
        if q.iter().chain(qd.iter()).any(|v| !v.is_finite()) || !t.is_finite() {
            // Nothing sensible to track: decelerate, keep the virtual robot as it is.
            flags.insert(BehaviourFlags::BAD_STATE);
            let (qd_cmd, c) = self.conditioner.apply(&[f64::NAN; DOF], q, dt);
            flags.set(BehaviourFlags::NON_FINITE, c.non_finite);
            return BehaviourOutput {
                qd_cmd,
                q_v: self.resolver.q_v,
                qd_v: self.resolver.qd_v,
                flags,
                ..Default::default()
            };
        }
        let p = self.params;
        let (q_v, qd_v) = (self.resolver.q_v, self.resolver.qd_v);
        if !self.anchored {
            // Inside the soft limits: an arm that starts in the position_margin band (or a target
            // set past them) would otherwise anchor a reference the virtual robot is held back
            // from, and the joint controller would push against the limit for good.
            let inside = |v: [f64; DOF]| -> [f64; DOF] {
                core::array::from_fn(|j| v[j].clamp(p.limits.q_min[j], p.limits.q_max[j]))
            };
            self.q_i = inside(q_v);
            self.q_d = inside(p.q_d.unwrap_or(q_v));
            self.anchored = true;
        }
        let s = self.dynamics.link_state(&q_v);
        let m: Matrix6<f64> = mass_matrix_at(&self.dynamics, &s);
        let g = rnea_at(&self.dynamics, &s, &[0.0; DOF], &[0.0; DOF], true);
        // h = C(q_v, qd_v) qd_v + G(q_v) for the virtual robot.
        let h = rnea_at(&self.dynamics, &s, &qd_v, &[0.0; DOF], true);

        let mut c = Contributions::default();
        if tau_skin.iter().all(|v| v.is_finite()) {
            c.skin = *tau_skin;
        } else {
            flags.insert(BehaviourFlags::SKIN_NON_FINITE);
        }
        c.gravity = gd::gravity_compensation(&g);
        c.damping = gd::damping(&p.damping, &qd_v);
        let mut d_implicit: [f64; DOF] = core::array::from_fn(|j| p.weights.damping * p.damping[j]);
        if p.weights.joint != 0.0 {
            let reference = if p.preset.uses_spline() {
                let q_g: [f64; DOF] = core::array::from_fn(|j| {
                    p.q_g.map_or(self.q_i[j], |g| g[j].clamp(p.limits.q_min[j], p.limits.q_max[j]))
                });
                let (q_d, qd_d, qdd_d) = spline::quintic(&self.q_i, &q_g, p.t_f, self.joint.elapsed(t));
                JointReference { q_d, qd_d, qdd_d }
            } else {
                JointReference { q_d: self.q_d, ..Default::default() }
            };
            let touched = c.skin.iter().any(|v| (p.weights.skin * v).abs() > p.gains.touch_threshold);
            let (tau_j, _) =
                self.joint.torque(t, dt, &self.dynamics, &s, &m, &q_v, &qd_v, &reference, touched, &self.at_limit);
            c.joint = tau_j;
            for (dj, kd) in d_implicit.iter_mut().zip(p.gains.k_d) {
                *dj += p.weights.joint * kd;
            }
        }
        let mut tau_sum = fuse(&p.weights, &c); // eq. 16
        let mut tau_clamped = [0.0; DOF];
        for (j, tj) in tau_sum.iter_mut().enumerate() {
            let v = tj.clamp(-p.limits.tau_max[j], p.limits.tau_max[j]);
            if v != *tj {
                tau_clamped[j] = (*tj - v).signum();
            }
            *tj = v;
        }
        flags.set(BehaviourFlags::TAU_CLAMPED, tau_clamped.iter().any(|s| *s != 0.0));
        for d in d_implicit.iter_mut() {
            *d = d.max(0.0);
        }
        let report = self.resolver.step(&m, &h, &tau_sum, &d_implicit, &p.limits, dt);
        if report.failed {
            flags.insert(BehaviourFlags::VIRTUAL_RESET);
            self.resolver.reset(q, qd);
            self.restart_reference();
        }
        flags.set(BehaviourFlags::VIRTUAL_LIMITED, report.limited);
        if !report.failed {
            // The virtual robot's limit where it held one, else the torque's.
            self.at_limit = core::array::from_fn(|j| {
                if report.limited_joints[j] != 0.0 { report.limited_joints[j] } else { tau_clamped[j] }
            });
        }
        let (raw, tracking) = self.resolver.velocity_command(q, qd, dt);
        flags.set(BehaviourFlags::TRACKING_ERROR, tracking);
        let (qd_cmd, cond) = self.conditioner.apply(&raw, q, dt);
        flags.set(BehaviourFlags::RATE_LIMITED, cond.rate_limited);
        flags.set(BehaviourFlags::NON_FINITE, cond.non_finite);
        flags.set(BehaviourFlags::VELOCITY_CLAMPED, cond.velocity_clamped);
        flags.set(BehaviourFlags::POSITION_LIMITED, cond.position_limited);
        BehaviourOutput { qd_cmd, q_v: self.resolver.q_v, qd_v: self.resolver.qd_v, tau_sum, contributions: c, flags }
    }
}
