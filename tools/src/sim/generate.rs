//! Closed-loop generation on virtual time: skin-sim's sans-IO core ([`SkinSim::step`]) samples
//! the skin at the simulated arm's joint positions, the [`Replayer`] ticks the pipeline, and the
//! arm follows the newest command as the UR's speedj does (acceleration-limited, the same
//! [`Arm::speedj_step`] as ur-sim). The loop is closed, so the reactive behaviour moves the arm
//! away from the stimulus. Everything the pipeline saw is recorded, so replaying the
//! [`Recording`] open-loop must give the same [`CommandStream`].
//!
//! Virtual time runs on a 1 ms grid (skin-sim's step). At each step t: the robot cycle (every
//! `robot_period_ns`) moves the arm with the newest command and publishes a state arriving at t;
//! the skin is sampled at the arm's q and its frames arrive at t + `skin_latency_ns`; a tick
//! (every control period, `period_us`) runs at t with everything that has arrived.

use nalgebra::Vector3;

use crate::sim::skinsim::{Outbox, Scenario, SimError, SimOptions, SkinSim};
use crate::sim::ursim::Arm;
use skind::model::{DOF, RobotModel, forward_kinematics};
use skind::pipeline::{PipelineParams, RobotInput};
use skind::replay::{CommandStream, Recording, ReplayCounters, Replayer, Timed};
use skind::rtde::RtdeParams;
use skind::skin::{SkinMode, SkinParams};

/// The simulated arm: speedj with this acceleration [rad/s^2], stepped every `period_ns`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmModel {
    pub acceleration: f64,
    pub period_ns: u64,
}

/// How to generate.
#[derive(Debug, Clone)]
pub struct GenerateOptions {
    pub mode: SkinMode,
    /// Virtual seconds to run.
    pub duration_s: f64,
    pub sim: SimOptions,
    /// None: the arm stays at the scenario's q (open loop).
    pub arm: Option<ArmModel>,
    /// Frame transit time box -> PC [ns] (below 1 ms).
    pub skin_latency_ns: u64,
    /// The cell whose truth is kept per tick (None: none kept).
    pub watch_cell: Option<u16>,
}

impl GenerateOptions {
    /// The UR's RTDE rate (500 Hz) and the config's speedj acceleration (`rtde`), skin-sim's
    /// defaults.
    pub fn closed_loop(rtde: &RtdeParams, mode: SkinMode, duration_s: f64) -> Self {
        Self {
            mode,
            duration_s,
            sim: SimOptions { mode: Some(mode), ..SimOptions::default() },
            arm: Some(ArmModel { acceleration: rtde.acceleration, period_ns: (1e9 / rtde.frequency).round() as u64 }),
            skin_latency_ns: 100_000,
            watch_cell: None,
        }
    }
}

/// One closed-loop step of the watched cell: where it is and what it feels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CellTrace {
    pub t_ns: u64,
    pub position: Vector3<f64>,
    pub force_n: f64,
    pub distance_m: Option<f64>,
}

/// A finished generation.
pub struct Generated {
    pub recording: Recording,
    pub commands: CommandStream,
    pub counters: ReplayCounters,
    /// Joint positions of the arm per tick.
    pub q: Vec<[f64; DOF]>,
    /// The cell that felt the largest force over the run, and that force [N].
    pub peak_cell: Option<(u16, f64)>,
    /// The watched cell's truth per tick.
    pub cell_trace: Vec<CellTrace>,
    /// Frames the simulator produced.
    pub frames_sent: u64,
    /// Active cells per tick (the torque controller's count).
    pub active_cells: Vec<usize>,
}

/// The closed-loop generator (see the module documentation).
pub struct ClosedLoop;

impl ClosedLoop {
    /// Runs `scenario` for `opts.duration_s` virtual seconds. See the module documentation.
    pub fn run(params: &PipelineParams, scenario: Scenario, opts: &GenerateOptions) -> Result<Generated, SimError> {
        let q0 = scenario.q_at(0.0);
        let mut sim = SkinSim::from_params(&params.robot, &params.skin, scenario, opts.sim.clone())?;
        let mut replayer = Replayer::new(params, opts.mode);
        let mut recording = Recording::default();
        let mut commands = CommandStream::default();
        let mut arm = Arm { q: q0, qd: [0.0; DOF] };
        let mut last_cmd = [0.0; DOF];
        let mut out = Outbox::new();
        let step_ns = 1_000_000u64;
        let period_ns = params.period_us * 1000;
        let steps = (opts.duration_s * 1e9 / step_ns as f64).round() as u64;
        let ids: Vec<u16> = params.skin.cells.iter().map(|c| c.id).collect();
        let mut q_trace = Vec::new();
        let mut active = Vec::new();
        let watch = opts.watch_cell;
        let mut peak: Option<(u16, f64)> = None;
        let mut cell_trace: Vec<CellTrace> = Vec::new();
        let mut frames_sent = 0u64;
        for k in 0..steps {
            let t = k * step_ns;
            if let Some(a) = opts.arm
                && t % a.period_ns == 0
            {
                if k > 0 {
                    arm.speedj_step(&last_cmd, a.acceleration, 1.0, a.period_ns as f64 * 1e-9);
                }
                let state =
                    RobotInput { stamp_ns: t, q: arm.q, qd: arm.qd, safety_normal: true, program_playing: true };
                recording.items.push(Timed::Robot(state));
                replayer.push(Timed::Robot(state));
            } else if opts.arm.is_none() && t % period_ns == 0 {
                let state =
                    RobotInput { stamp_ns: t, q: arm.q, qd: [0.0; DOF], safety_normal: true, program_playing: true };
                recording.items.push(Timed::Robot(state));
                replayer.push(Timed::Robot(state));
            }
            out.clear();
            sim.step(t, &arm.q, &mut out);
            for (_, f) in out.iter() {
                frames_sent += 1;
                let item = Timed::Skin { arrival_ns: t + opts.skin_latency_ns, bytes: f.to_vec() };
                recording.items.push(item.clone());
                replayer.push(item);
            }
            for id in &ids {
                if let Some(tr) = sim.truth(*id)
                    && tr.force_n > peak.map_or(0.0, |p| p.1)
                {
                    peak = Some((*id, tr.force_n));
                }
            }
            if t % period_ns == 0 {
                let s = replayer.tick(t);
                last_cmd = s.qd_cmd;
                commands.samples.push(s);
                q_trace.push(arm.q);
                active.push(replayer.pipeline().status().torque.active_cells);
                if let Some(tr) = watch.and_then(|id| sim.truth(id)) {
                    cell_trace.push(CellTrace {
                        t_ns: t,
                        position: tr.position,
                        force_n: tr.force_n,
                        distance_m: tr.distance_m,
                    });
                }
            }
        }
        Ok(Generated {
            recording,
            commands,
            counters: replayer.counters(),
            q: q_trace,
            peak_cell: peak,
            cell_trace,
            frames_sent,
            active_cells: active,
        })
    }
}

/// Position and outward normal of cell `index` of `skin`'s table on `robot` in the base frame at
/// `q`.
pub fn cell_pose(robot: &RobotModel, skin: &SkinParams, index: usize, q: &[f64; DOF]) -> (Vector3<f64>, Vector3<f64>) {
    let c = &skin.cells[index];
    let f = forward_kinematics(robot, q);
    let t = f.t[c.link] * c.pose;
    (t.fixed_view::<3, 1>(0, 3).into_owned(), t.fixed_view::<3, 1>(0, 2).into_owned())
}
