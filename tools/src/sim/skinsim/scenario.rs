//! Scenario files (`config/scenarios/*.toml`): the robot's joint positions (fixed or scripted),
//! stimuli on scripted trajectories (spheres, capsules, whole-skin pressure fields), simulated
//! cell faults and a documented timeline of phases.
//!
//! ```toml
//! name = "paper-push"
//! duration_s = 13.0
//! [robot]
//! q = [0.0, -1.5708, 1.5708, -1.5708, -1.5708, 0.0]    # fixed q, or [[robot.waypoint]] t, q
//! [[object]]
//! shape = "sphere"          # sphere | capsule (then half_length, axis)
//! radius = 0.03
//! anchor_link = 3           # waypoints in DH frame 3 at the first q (fixed in space after); 0 = base
//! [[object.waypoint]]
//! t = 0.0
//! p = [0.12, 0.0, 0.25]
//! [[field]]                 # pressure on every cell of `links`: force_n * w(t), proximity * w(t)
//! [[fault]]                 # cell = 17, kind = "stuck-max" | "stuck-zero" | "frozen" | "dead"
//! [[phase]]                 # name, start, end, description (documentation and tests)
//! ```
//! Trajectories hold the first waypoint before it and the last after it; between waypoints the
//! motion is a smoothstep (3u^2 - 2u^3), so velocity is zero at every waypoint.

use std::path::Path;

use nalgebra::Vector3;
use serde::Deserialize;
use skind::model::DOF;

use super::sensor::SensorOverrides;

/// Why a scenario file was rejected.
#[derive(Debug, Clone, PartialEq)]
pub struct ScenarioError(pub String);

impl std::fmt::Display for ScenarioError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}
impl std::error::Error for ScenarioError {}

/// A whole scenario.
#[derive(Debug, Clone, Deserialize, PartialEq, Default)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    #[serde(default)]
    pub name: String,
    #[serde(default)]
    pub description: String,
    /// Length of the scripted part [s]; the simulator runs on after it (everything holds).
    #[serde(default)]
    pub duration_s: f64,
    #[serde(default)]
    pub robot: RobotScript,
    #[serde(default, rename = "object")]
    pub objects: Vec<Object>,
    #[serde(default, rename = "field")]
    pub fields: Vec<Field>,
    #[serde(default, rename = "fault")]
    pub faults: Vec<CellFault>,
    #[serde(default, rename = "phase")]
    pub phases: Vec<Phase>,
    /// Sensor-model overrides (see [`super::sensor::SensorModel`]).
    #[serde(default)]
    pub sensor: SensorOverrides,
}

/// `[robot]`: fixed `q` or `[[robot.waypoint]]` rows.
#[derive(Debug, Clone, Deserialize, PartialEq, Default)]
#[serde(deny_unknown_fields)]
pub struct RobotScript {
    #[serde(default)]
    pub q: Option<[f64; DOF]>,
    #[serde(default, rename = "waypoint")]
    pub waypoints: Vec<JointWaypoint>,
}

#[derive(Debug, Clone, Copy, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct JointWaypoint {
    pub t: f64,
    pub q: [f64; DOF],
}

/// Shape kinds of `[[object]]`.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "lowercase")]
pub enum ShapeKind {
    #[default]
    Sphere,
    Capsule,
}

/// `[[object]]`: a rigid stimulus on a scripted path.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Object {
    #[serde(default)]
    pub name: String,
    #[serde(default)]
    pub shape: ShapeKind,
    pub radius: f64,
    /// Capsule: half the segment length [m].
    #[serde(default)]
    pub half_length: f64,
    /// Capsule: segment direction in the anchor frame.
    #[serde(default = "default_axis")]
    pub axis: [f64; 3],
    /// 0: waypoints in the base frame; k: in DH frame k at the first joint positions stepped.
    #[serde(default)]
    pub anchor_link: usize,
    /// Contact stiffness [N/m]; default from the sensor model.
    #[serde(default)]
    pub stiffness: Option<f64>,
    /// Surface temperature [degC]; touched cells warm towards it. None: no heat exchange.
    #[serde(default)]
    pub temperature_c: Option<f64>,
    #[serde(rename = "waypoint")]
    pub waypoints: Vec<PointWaypoint>,
}

fn default_axis() -> [f64; 3] {
    [1.0, 0.0, 0.0]
}

#[derive(Debug, Clone, Copy, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PointWaypoint {
    pub t: f64,
    pub p: [f64; 3],
}

/// `[[field]]`: a pressure and proximity wave over every cell of some links, for load tests.
/// Cell i (table index) feels w_i(t) = 0.5 - 0.5 cos(2 pi (f t + waves * i / n)).
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Field {
    /// Links whose cells feel it; empty = all.
    #[serde(default)]
    pub links: Vec<usize>,
    /// Peak normal force per cell [N].
    #[serde(default)]
    pub force_n: f64,
    /// Peak normalised proximity (0..=1).
    #[serde(default)]
    pub proximity: f64,
    pub frequency_hz: f64,
    /// Phase lag spread over the cell table, in periods.
    #[serde(default)]
    pub waves: f64,
    #[serde(default)]
    pub start: f64,
    #[serde(default = "forever")]
    pub end: f64,
}

fn forever() -> f64 {
    f64::INFINITY
}

/// Fault kinds of `[[fault]]` (and [`super::SimOptions::faults`]).
#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum FaultKind {
    /// Force and proximity read 0 (a broken taxel).
    StuckZero,
    /// Force and proximity read full scale.
    StuckMax,
    /// Every channel repeats the value it had when the fault started: zero noise.
    Frozen,
    /// The cell sends nothing (it is offline; STATUS counts it missing).
    Dead,
}

/// `[[fault]]`: one cell misbehaving from `start` on.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CellFault {
    pub cell: u16,
    pub kind: FaultKind,
    #[serde(default)]
    pub start: f64,
}

/// `[[phase]]`: a named interval of the timeline (Table I of the first paper for paper-push).
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Phase {
    pub name: String,
    pub start: f64,
    pub end: f64,
    #[serde(default)]
    pub description: String,
}

impl Scenario {
    /// Reads and validates a scenario file.
    pub fn load(path: impl AsRef<Path>) -> Result<Scenario, ScenarioError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path)
            .map_err(|e| ScenarioError(format!("{}: cannot read the file: {e}", path.display())))?;
        Scenario::parse(&text).map_err(|e| ScenarioError(format!("{}: {}", path.display(), e.0)))
    }

    /// Parses and validates scenario text.
    pub fn parse(text: &str) -> Result<Scenario, ScenarioError> {
        let s: Scenario = toml::from_str(text).map_err(|e| ScenarioError(e.to_string()))?;
        s.validate()?;
        Ok(s)
    }

    /// Nothing touches the arm; q = 0.
    pub fn idle() -> Scenario {
        Scenario {
            name: "idle".into(),
            robot: RobotScript { q: Some([0.0; DOF]), waypoints: vec![] },
            ..Default::default()
        }
    }

    fn validate(&self) -> Result<(), ScenarioError> {
        let err = |m: String| Err(ScenarioError(m));
        if self.robot.q.is_some() && !self.robot.waypoints.is_empty() {
            return err("[robot]: give either q or [[robot.waypoint]] rows, not both".into());
        }
        if self.robot.q.is_some_and(|q| q.iter().any(|v| !v.is_finite())) {
            return err("[robot]: q must be finite".into());
        }
        let m = super::sensor::SensorModel::default().with(&self.sensor);
        let positive = [m.prox_d_max_m, m.prox_d_sat_m, m.force_full_scale_n, m.stiffness_n_per_m];
        let non_negative = [
            m.noise_force,
            m.noise_proximity,
            m.noise_accel,
            m.noise_temperature_c,
            m.drift_force,
            m.drift_proximity,
            m.drift_temperature_c,
        ];
        if positive.iter().any(|v| !(v.is_finite() && *v > 0.0))
            || non_negative.iter().any(|v| !(v.is_finite() && *v >= 0.0))
            || m.prox_d_sat_m >= m.prox_d_max_m
            || !m.ambient_c.is_finite()
        {
            return err("[sensor]: distances, full scale and stiffness > 0, noise and drift >= 0, \
                        prox_d_sat_m < prox_d_max_m"
                .into());
        }
        if !sorted(self.robot.waypoints.iter().map(|w| w.t)) {
            return err("[[robot.waypoint]]: t must be finite and increasing".into());
        }
        if self.robot.waypoints.iter().any(|w| w.q.iter().any(|v| !v.is_finite())) {
            return err("[[robot.waypoint]]: q must be finite".into());
        }
        for (i, o) in self.objects.iter().enumerate() {
            let at = format!("[[object]] {} ({})", i + 1, o.name);
            if !(o.radius.is_finite() && o.radius > 0.0) {
                return err(format!("{at}: radius must be > 0 m"));
            }
            if o.shape == ShapeKind::Capsule && !(o.half_length.is_finite() && o.half_length > 0.0) {
                return err(format!("{at}: a capsule needs half_length > 0 m"));
            }
            if Vector3::from(o.axis).norm() < 1e-9 {
                return err(format!("{at}: axis must not be zero"));
            }
            if o.anchor_link > DOF {
                return err(format!("{at}: anchor_link must be 0 (base) ..= {DOF}"));
            }
            if o.stiffness.is_some_and(|k| !(k.is_finite() && k > 0.0)) {
                return err(format!("{at}: stiffness must be > 0 N/m"));
            }
            if o.waypoints.is_empty() {
                return err(format!("{at}: needs at least one [[object.waypoint]]"));
            }
            if !sorted(o.waypoints.iter().map(|w| w.t))
                || o.waypoints.iter().any(|w| w.p.iter().any(|v| !v.is_finite()))
            {
                return err(format!("{at}: waypoint t must be increasing and p finite"));
            }
        }
        for (i, f) in self.fields.iter().enumerate() {
            let at = format!("[[field]] {}", i + 1);
            if f.links.iter().any(|&k| k == 0 || k > DOF) {
                return err(format!("{at}: links are 1..={DOF}"));
            }
            if !(f.frequency_hz.is_finite() && f.frequency_hz >= 0.0 && (0.0..=1.0).contains(&f.proximity)) {
                return err(format!("{at}: frequency_hz >= 0 and proximity in 0..=1"));
            }
            if !(f.force_n.is_finite() && f.force_n >= 0.0) || f.start.is_nan() || f.end.is_nan() {
                return err(format!("{at}: force_n >= 0 and start/end numbers"));
            }
        }
        for p in &self.phases {
            if !(p.start.is_finite() && p.end.is_finite() && p.start <= p.end) {
                return err(format!("[[phase]] {}: start <= end", p.name));
            }
        }
        Ok(())
    }

    /// Joint positions at time `t` [s] (0 when the scenario gives none).
    pub fn q_at(&self, t: f64) -> [f64; DOF] {
        if let Some(q) = self.robot.q {
            return q;
        }
        let w = &self.robot.waypoints;
        match segment(w.len(), |i| w[i].t, t) {
            None => [0.0; DOF],
            Some((i, j, s)) => core::array::from_fn(|l| w[i].q[l] + (w[j].q[l] - w[i].q[l]) * s),
        }
    }

    /// True when q changes over time.
    pub fn q_is_scripted(&self) -> bool {
        self.robot.q.is_none() && self.robot.waypoints.len() > 1
    }

    /// The phase containing `t`, if any.
    pub fn phase_at(&self, t: f64) -> Option<&Phase> {
        self.phases.iter().find(|p| t >= p.start && t < p.end)
    }
}

impl Object {
    /// Position in the anchor frame at `t` [s].
    pub fn position_at(&self, t: f64) -> Vector3<f64> {
        let w = &self.waypoints;
        match segment(w.len(), |i| w[i].t, t) {
            None => Vector3::zeros(),
            Some((i, j, s)) => Vector3::from(w[i].p) + (Vector3::from(w[j].p) - Vector3::from(w[i].p)) * s,
        }
    }
}

impl Field {
    /// Weight of cell `index` of `n` at `t`: 0..=1.
    #[inline]
    pub fn weight(&self, t: f64, index: usize, n: usize) -> f64 {
        if t < self.start || t >= self.end {
            return 0.0;
        }
        let phase = self.frequency_hz * (t - self.start) + self.waves * index as f64 / n.max(1) as f64;
        0.5 - 0.5 * (core::f64::consts::TAU * phase).cos()
    }

    /// True when the field acts on link `k`.
    pub fn covers(&self, k: usize) -> bool {
        self.links.is_empty() || self.links.contains(&k)
    }
}

fn sorted(mut ts: impl Iterator<Item = f64>) -> bool {
    let mut prev = f64::NEG_INFINITY;
    ts.all(|t| {
        let ok = t.is_finite() && t > prev;
        prev = t;
        ok
    })
}

/// Waypoint pair around `t` (waypoint i has time `time(i)`) and the smoothstep fraction between them.
fn segment(n: usize, time: impl Fn(usize) -> f64, t: f64) -> Option<(usize, usize, f64)> {
    if n == 0 {
        return None;
    }
    if t <= time(0) {
        return Some((0, 0, 0.0));
    }
    for i in 0..n - 1 {
        let (a, b) = (time(i), time(i + 1));
        if t < b {
            let u = ((t - a) / (b - a)).clamp(0.0, 1.0);
            return Some((i, i + 1, u * u * (3.0 - 2.0 * u)));
        }
    }
    Some((n - 1, n - 1, 0.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trajectories_hold_and_smoothstep() {
        let s = Scenario::parse(
            r#"
            [[object]]
            radius = 0.02
            [[object.waypoint]]
            t = 1.0
            p = [0.0, 0.0, 0.0]
            [[object.waypoint]]
            t = 3.0
            p = [0.0, 0.0, 2.0]
            "#,
        )
        .unwrap();
        let o = &s.objects[0];
        assert_eq!(o.position_at(0.0).z, 0.0);
        assert!((o.position_at(2.0).z - 1.0).abs() < 1e-12);
        assert_eq!(o.position_at(5.0).z, 2.0);
        assert!(o.position_at(1.1).z < 0.1 * 2.0 * 0.5, "smoothstep starts slowly");
    }

    #[test]
    fn rejects_bad_files_with_messages() {
        assert!(Scenario::parse("[[object]]\nradius = -1.0\n[[object.waypoint]]\nt=0.0\np=[0.0,0.0,0.0]").is_err());
        assert!(Scenario::parse("bogus = 1").unwrap_err().0.contains("bogus"));
        assert!(Scenario::parse("[sensor]\nprox_d_sat_m = 0.2").unwrap_err().0.contains("prox_d_sat_m"));
        assert!(Scenario::parse("[robot]\nq = [0.0, 0.0, 0.0, 0.0, 0.0, nan]").is_err());
        let e = Scenario::parse("[[fault]]\ncell = 3\nkind = \"melted\"").unwrap_err();
        assert!(e.0.contains("melted") || e.0.contains("variant"), "{e}");
    }
}
