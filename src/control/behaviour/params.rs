//! Behaviour presets and the resolved parameters of every controller (`config` builds them
//! from `[control]`).

use crate::model::DOF;

/// A behaviour of the second paper (Sec. IV, Fig. 5), as a named preset.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Preset {
    /// First paper: skin torque + G & D; moves away from contact and comes to rest.
    Reactive,
    /// Skin + joint control (eq. 9-14) + G & D; yields to touch, returns to q_d when released.
    JointCompliant,
    /// Skin + spline joint control (eq. 15) + G & D; follows a spline to q_g, yields to touch.
    JointSpline,
    /// Skin + G & D only; moves while pushed, stays where released.
    Kinesthetic,
}

impl Preset {
    pub const ALL: [Preset; 4] = [Preset::Reactive, Preset::JointCompliant, Preset::JointSpline, Preset::Kinesthetic];

    /// The config name (`[control] behaviour`).
    pub fn name(self) -> &'static str {
        match self {
            Preset::Reactive => "reactive",
            Preset::JointCompliant => "joint-compliant",
            Preset::JointSpline => "joint-spline",
            Preset::Kinesthetic => "kinesthetic",
        }
    }

    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|p| p.name() == name)
    }

    /// Whether the joint controller follows the spline of eq. 15 (else a fixed q_d).
    pub fn uses_spline(self) -> bool {
        self == Preset::JointSpline
    }

    /// Fusion weights of eq. 16.
    pub fn weights(self) -> Weights {
        match self {
            Preset::Reactive => Weights { skin: 2.0, joint: 0.0, gravity: 1.0, damping: 1.0 },
            Preset::JointCompliant | Preset::JointSpline => {
                Weights { skin: 1.0, joint: 1.0, gravity: 1.0, damping: 1.0 }
            }
            Preset::Kinesthetic => Weights { skin: 1.0, joint: 0.0, gravity: 1.0, damping: 1.0 },
        }
    }

    /// Diagonal of D of the D control [N m s/rad].
    pub fn damping(self) -> [f64; DOF] {
        match self {
            Preset::Reactive => [30.0, 40.0, 15.0, 3.0, 3.0, 1.5],
            Preset::JointCompliant | Preset::JointSpline => [4.0, 4.0, 2.0, 0.4, 0.4, 0.2],
            Preset::Kinesthetic => [40.0, 50.0, 20.0, 3.0, 3.0, 1.5],
        }
    }

    /// The virtual robot's extra viscous friction [N m s/rad].
    pub fn friction(self) -> [f64; DOF] {
        match self {
            Preset::Reactive => [10.0, 10.0, 5.0, 1.0, 1.0, 0.5],
            _ => [0.0; DOF],
        }
    }
}

impl std::str::FromStr for Preset {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Preset::from_name(s)
            .ok_or_else(|| format!("unknown behaviour `{s}`; allowed: {}", Preset::ALL.map(Preset::name).join(", ")))
    }
}

/// w_s and w_k of eq. 16.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Weights {
    pub skin: f64,
    pub joint: f64,
    pub gravity: f64,
    pub damping: f64,
}

/// Gains of the second-order sliding-mode joint controller (eq. 9-13), diagonal matrices as arrays.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointGains {
    pub k_d: [f64; DOF],
    pub k_i1: [f64; DOF],
    pub k_i2: [f64; DOF],
    pub mu: f64,
    pub epsilon: f64,
    pub delta: f64,
    pub kappa: f64,
    pub t_b: f64,
    /// Floor on K_p(t) [1/s]. Eq. 12 gives K_p = 0 once xi-dot = 0 (t >= t_b), which leaves no
    /// position feedback; the floor makes S_delta = 0 at rest imply q = q_d. 0 gives eq. 12 exactly.
    pub kp_min: f64,
    /// Integrals held while |w_s tau_skin| exceeds this [N m].
    pub touch_threshold: f64,
}

/// The virtual robot and inner velocity loop (Fig. 4).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ResolverParams {
    pub friction: [f64; DOF],
    pub armature: [f64; DOF],
    pub kp_v: f64,
    pub ki_v: f64,
    pub estimator_hz: f64,
    pub i_limit: f64,
    pub tracking_error_max: f64,
}

/// Output conditioning limits, per joint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    pub filter_hz: f64,
    pub accel_max: [f64; DOF],
    pub qd_max: [f64; DOF],
    pub q_min: [f64; DOF],
    pub q_max: [f64; DOF],
    /// |tau_sum| bound (the robot's torque limits) [N m].
    pub tau_max: [f64; DOF],
    /// Periods the measured q trails the arm's commanded motion (`[control.limits] lag_periods`):
    /// the soft-limit stage counts that many more commands as in flight.
    pub lag_periods: usize,
}

/// Everything a [`super::Behaviour`] needs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BehaviourParams {
    pub preset: Preset,
    pub weights: Weights,
    pub damping: [f64; DOF],
    pub gains: JointGains,
    /// Fixed q_d of joint-compliant; `None`: q(t_0).
    pub q_d: Option<[f64; DOF]>,
    /// Goal q_g of the spline; `None`: q(t_0) (no motion).
    pub q_g: Option<[f64; DOF]>,
    pub t_f: f64,
    pub resolver: ResolverParams,
    pub limits: Limits,
    /// Nominal control period [s].
    pub period: f64,
}
