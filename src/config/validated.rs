//! [`Config`]: a configuration that passed every check, and the core's parameter types built
//! from it. Only [`super::load`], [`super::parse`] and [`super::parse_with`] make one, and its
//! validating `with_*` methods derive an edited one.

use std::path::{Path, PathBuf};

use super::schema::{CellEntry, ConfigFile, ControlGains, ControlSection, ControlWeights};
use crate::control::behaviour::{BehaviourParams, JointGains, Limits, Preset, ResolverParams, Weights};
use crate::model::{DhJoint, JointLimits, LinkInertial, RobotModel};
use crate::pipeline::PipelineParams;
use crate::pipeline::supervisor::SupervisorConfig;
use crate::rtde::RtdeParams;
use crate::runtime::params::RuntimeParams;
use crate::skin::{Cell, Gains, SkinParams, Thresholds, pose_from};

/// A validated configuration. Its fields are private: it is read through accessors that return
/// the core's parameter types, and changed only through [`Config::with_edits`] and
/// [`Config::with_cells`], which check the result again.
#[derive(Debug, Clone, PartialEq)]
pub struct Config {
    path: PathBuf,
    /// The deserialised file.
    file: ConfigFile,
    /// The cell rows the table was built from: the file's inline rows or its cells file's.
    rows: Vec<CellEntry>,
    robot: RobotModel,
    skin: SkinParams,
    rtde: RtdeParams,
    runtime: RuntimeParams,
    behaviour: BehaviourParams,
}

impl Config {
    /// Builds the core's parameters of a checked `file` and its cell `rows`.
    pub(super) fn build(path: PathBuf, file: ConfigFile, rows: Vec<CellEntry>) -> Self {
        let robot = robot_model(&file);
        let first_box = file.skin.boxes.first().map_or(0, |b| b.id);
        let cells = rows
            .iter()
            .map(|c| Cell {
                id: c.id,
                link: c.link as usize,
                box_id: c.box_id.unwrap_or(first_box),
                pose: pose_from(c.translation, c.rotation),
                baseline: c.baseline,
                scale: c.scale,
            })
            .collect();
        let skin = SkinParams {
            mode: file.skin.mode,
            sample_rate_hz: file.skin.sample_rate_hz,
            event_delta_force: file.skin.event_delta_force,
            event_delta_proximity: file.skin.event_delta_proximity,
            boxes: file.skin.boxes.iter().map(Into::into).collect(),
            cells,
        };
        let behaviour = behaviour_params(&file.control, &robot, file.runtime.period_us as f64 * 1e-6);
        Self { rtde: (&file.rtde).into(), runtime: (&file.runtime).into(), path, robot, skin, behaviour, rows, file }
    }

    /// The file it was read from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The deserialised file, for tools that write values back and for [`Config::with_edits`].
    pub fn file(&self) -> &ConfigFile {
        &self.file
    }

    /// The cell rows the cell table was built from (inline or from the cells file).
    pub fn cell_rows(&self) -> &[CellEntry] {
        &self.rows
    }

    pub fn robot(&self) -> &RobotModel {
        &self.robot
    }

    /// The boxes and the resolved cell table (index i is the controller's cell index).
    pub fn skin(&self) -> &SkinParams {
        &self.skin
    }

    /// Alg. 1's thresholds (`[thresholds]`).
    pub fn thresholds(&self) -> Thresholds {
        self.file.thresholds
    }

    /// Alg. 1's gains (`[gains]`).
    pub fn gains(&self) -> Gains {
        self.file.gains
    }

    /// `[rtde]`.
    pub fn rtde(&self) -> &RtdeParams {
        &self.rtde
    }

    /// `[runtime]`.
    pub fn runtime(&self) -> &RuntimeParams {
        &self.runtime
    }

    /// The behaviour and its controllers (`[control]`, the robot's limits, the control period).
    pub fn behaviour(&self) -> BehaviourParams {
        self.behaviour
    }

    /// The supervisor's checks (`[runtime]`, `[rtde] stale_after_ms`).
    pub fn supervisor(&self) -> SupervisorConfig {
        supervisor_config(&self.runtime, &self.rtde)
    }

    /// Everything the control pipeline is built from.
    pub fn pipeline(&self) -> PipelineParams {
        let rt = &self.runtime;
        PipelineParams {
            robot: self.robot.clone(),
            skin: self.skin.clone(),
            thresholds: self.thresholds(),
            gains: self.gains(),
            behaviour: self.behaviour,
            supervisor: self.supervisor(),
            period_us: rt.period_us,
            fault_deceleration: rt.fault_deceleration,
            skin_silence_ms: rt.skin_silence_ms,
            stale_after_ms: self.rtde.stale_after_ms,
            rest_period_ms: rt.rest_period_ms,
            rest_after_ms: rt.rest_after_ms,
            rest_velocity: rt.rest_velocity,
        }
    }
}

/// The robot of `[robot]`: a built-in model or the custom DH table.
fn robot_model(file: &ConfigFile) -> RobotModel {
    match file.robot.model.as_str() {
        "ur5e" => RobotModel::ur5e(),
        "custom" => {
            let j = &file.robot.joints;
            RobotModel {
                name: "custom".into(),
                dh: core::array::from_fn(|l| DhJoint {
                    a: j[l].a,
                    d: j[l].d,
                    alpha: j[l].alpha,
                    theta_offset: j[l].theta_offset,
                }),
                links: core::array::from_fn(|l| LinkInertial { mass: j[l].mass, com: j[l].com, inertia: j[l].inertia }),
                limits: core::array::from_fn(|l| JointLimits {
                    q_min: j[l].q_min,
                    q_max: j[l].q_max,
                    qd_max: j[l].qd_max,
                    tau_max: j[l].tau_max,
                }),
                gravity: [0.0, 0.0, -9.81],
            }
        }
        _ => RobotModel::ur5(),
    }
}

/// The behaviour's parameters of a `[control]` table on `robot` with control period `period`
/// [s]: the preset's values where the table leaves them unset, the velocity clamp held to the
/// robot's, the soft limits of [`super::schema::ControlLimits::soft_position_limits`]. An unknown
/// behaviour name (impossible after validation) falls back to `reactive`.
pub fn behaviour_params(c: &ControlSection, robot: &RobotModel, period: f64) -> BehaviourParams {
    let preset = Preset::from_name(&c.behaviour).unwrap_or(Preset::Reactive);
    let g = &c.gains;
    let r = &c.resolver;
    let l = &c.limits;
    let soft = l.soft_position_limits(core::array::from_fn(|j| (robot.limits[j].q_min, robot.limits[j].q_max)));
    BehaviourParams {
        preset,
        weights: merged(preset.weights(), &c.weights),
        damping: g.damping.unwrap_or(preset.damping()),
        gains: JointGains::from(g),
        q_d: c.q_d,
        q_g: c.q_g,
        t_f: c.t_f,
        resolver: ResolverParams {
            friction: r.friction.unwrap_or(preset.friction()),
            armature: r.armature,
            kp_v: r.kp_v,
            ki_v: r.ki_v,
            estimator_hz: r.estimator_hz,
            i_limit: r.i_limit,
            tracking_error_max: r.tracking_error_max,
        },
        limits: Limits {
            filter_hz: l.filter_hz,
            accel_max: l.accel_max,
            qd_max: core::array::from_fn(|j| l.qd_max[j].min(robot.limits[j].qd_max)),
            q_min: soft.0,
            q_max: soft.1,
            tau_max: core::array::from_fn(|j| robot.limits[j].tau_max),
            lag_periods: l.lag_periods,
        },
        period,
    }
}

/// The preset's weights with the table's overrides.
fn merged(preset: Weights, o: &ControlWeights) -> Weights {
    Weights {
        skin: o.skin.unwrap_or(preset.skin),
        joint: o.joint.unwrap_or(preset.joint),
        gravity: o.gravity.unwrap_or(preset.gravity),
        damping: o.damping.unwrap_or(preset.damping),
    }
}

impl From<&ControlGains> for JointGains {
    /// The joint controller's gains from the `[control.gains]` table.
    fn from(g: &ControlGains) -> Self {
        Self {
            k_d: g.k_d,
            k_i1: g.k_i1,
            k_i2: g.k_i2,
            mu: g.mu,
            epsilon: g.epsilon,
            delta: g.delta,
            kappa: g.kappa,
            t_b: g.t_b,
            kp_min: g.kp_min,
            touch_threshold: g.touch_threshold,
        }
    }
}

/// The supervisor's checks from the `[runtime]` and `[rtde]` parameters: the resting link
/// publishes a state only every [`RtdeParams::hold_exchange_period`], which the staleness check
/// allows on top while resting.
pub fn supervisor_config(rt: &RuntimeParams, rtde: &RtdeParams) -> SupervisorConfig {
    SupervisorConfig::new(
        rt.skin_silence_ms,
        rt.heartbeat_timeout_ms,
        rtde.stale_after_ms,
        rtde.hold_exchange_period(rt.rest_period_ms),
        rt.recovery,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::Recovery;

    const MS: u64 = 1_000_000;

    #[test]
    fn supervisor_config_from_the_default_sections() {
        let c = supervisor_config(&RuntimeParams::default(), &RtdeParams::default());
        assert_eq!((c.skin_silence_ns, c.heartbeat_timeout_ns, c.stale_robot_ns), (100 * MS, 500 * MS, 50 * MS));
        assert_eq!(c.recovery, Recovery::Auto);
        assert_eq!(c.rest_stale_slack_ns, 100 * MS, "half of the default 200 ms rest period");
    }

    #[test]
    fn an_edit_is_checked_again() {
        let config = super::super::load(concat!(env!("CARGO_MANIFEST_DIR"), "/config/minimal.toml")).unwrap();
        let edited = config.with_edits(|f| f.rtde.port = 9).unwrap();
        assert_eq!(edited.rtde().port, 9);
        assert_eq!(edited.skin(), config.skin());
        let errs = config.with_edits(|f| f.runtime.period_us = 0).unwrap_err();
        assert_eq!(
            errs.to_string(),
            format!(
                "error: {}: `runtime.period_us`: the control period must be positive, in 100..=100000 us, got 0",
                config.path().display()
            )
        );
        assert!(config.with_cells(Vec::new()).is_err(), "a skin without cells");
    }
}
