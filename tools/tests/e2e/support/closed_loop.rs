//! Shared harness for the closed-loop behaviour tests: a simulated UR velocity interface and a
//! one-point skin contact computed with J^T f from forward kinematics.
#![allow(clippy::needless_range_loop)] // joint-indexed math

use nalgebra::{Vector3, Vector4};
use skind::config::{Config, ControlSection};
use skind::control::behaviour::{Behaviour, BehaviourOutput};
use skind::model::{DOF, forward_kinematics};

pub const DT: f64 = 0.002;

/// The paper's joint-compliant start pose q(t_0) = [161, -116, -82, -38, -58, 10] deg.
pub fn q0() -> [f64; DOF] {
    [161.0f64, -116.0, -82.0, -38.0, -58.0, 10.0].map(f64::to_radians)
}

pub fn config() -> Config {
    skind::config::load(concat!(env!("CARGO_MANIFEST_DIR"), "/../config/minimal.toml")).expect("minimal.toml loads")
}

pub fn behaviour(control: &ControlSection) -> Behaviour {
    let cfg = config();
    Behaviour::new(cfg.robot(), skind::config::behaviour_params(control, cfg.robot(), DT))
}

pub fn section(name: &str) -> ControlSection {
    ControlSection { behaviour: name.into(), ..Default::default() }
}

/// The UR speedj interface: first-order lag towards the command, bounded acceleration.
pub struct UrSim {
    pub q: [f64; DOF],
    pub qd: [f64; DOF],
    pub lag: f64,
    pub accel: f64,
}

impl UrSim {
    pub fn new(q: [f64; DOF]) -> Self {
        Self { q, qd: [0.0; DOF], lag: 0.03, accel: 8.0 }
    }
    pub fn step(&mut self, qd_cmd: &[f64; DOF], dt: f64) {
        for j in 0..DOF {
            let a = ((qd_cmd[j] - self.qd[j]) / self.lag).clamp(-self.accel, self.accel);
            self.qd[j] += a * dt;
            self.q[j] += self.qd[j] * dt;
        }
    }
}

/// A skin cell: link k (1..=6), position and outward normal in DH frame k.
#[derive(Clone, Copy)]
pub struct CellPoint {
    pub link: usize,
    pub t: Vector3<f64>,
    pub n: Vector3<f64>,
}

impl CellPoint {
    /// Cell 1 of config/minimal.toml: forearm (link 3), normal +z of frame 3.
    pub fn forearm() -> Self {
        Self { link: 3, t: Vector3::new(-0.20, 0.0, 0.06), n: Vector3::new(0.0, 0.0, 1.0) }
    }

    /// Position and outward normal in the base frame at q.
    pub fn world(&self, cfg: &Config, q: &[f64; DOF]) -> (Vector3<f64>, Vector3<f64>) {
        let f = forward_kinematics(cfg.robot(), q);
        let t = f.t[self.link];
        let p = t * Vector4::new(self.t.x, self.t.y, self.t.z, 1.0);
        let n = t.fixed_view::<3, 3>(0, 0) * self.n;
        (p.xyz(), n)
    }

    /// tau = J^T f for a force `f` (base frame) at the cell (first paper eq. 2-4; moment 0).
    pub fn torque(&self, cfg: &Config, q: &[f64; DOF], f: &Vector3<f64>) -> [f64; DOF] {
        let frames = forward_kinematics(cfg.robot(), q);
        let (p, _) = self.world(cfg, q);
        core::array::from_fn(|l| if l < self.link { frames.z(l).cross(&(p - frames.origin(l))).dot(f) } else { 0.0 })
    }

    /// A push of `magnitude` newtons into the surface (along -normal).
    pub fn push(&self, cfg: &Config, q: &[f64; DOF], magnitude: f64) -> [f64; DOF] {
        let (_, n) = self.world(cfg, q);
        self.torque(cfg, q, &(-n * magnitude))
    }
}

/// One closed-loop step: behaviour tick on the measured state, then the simulated robot.
pub fn step(b: &mut Behaviour, robot: &mut UrSim, t: f64, tau_skin: &[f64; DOF]) -> BehaviourOutput {
    let cmd = b.tick(t, DT, &robot.q, &robot.qd, tau_skin);
    robot.step(&cmd.qd_cmd, DT);
    cmd
}

pub fn max_abs(v: &[f64; DOF]) -> f64 {
    v.iter().fold(0.0, |m, x| m.max(x.abs()))
}

pub fn diff(a: &[f64; DOF], b: &[f64; DOF]) -> [f64; DOF] {
    core::array::from_fn(|j| a[j] - b[j])
}
