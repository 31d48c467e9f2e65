//! The skin joint controller in data mode (Alg. 3 and 4).
//!
//! `on_sample` (Alg. 3) stores F_z,i of a cell and keeps the active list; `update(q)` (Alg. 4)
//! refreshes the kinematics and sums tau_i over the active cells only. Nothing allocates after
//! [`DataController::new`].

use super::active::{ActiveJoints, ActiveSet};
use super::component::JointTerms;
use super::stats::TorqueStats;
use super::table::CellTable;
use super::{Algorithm, Tau};
use crate::model::kinematics::forward_kinematics_into;
use crate::model::{DOF, Frames, RobotModel};
use crate::skin::Fusion;
use crate::skin::{Cell, Gains, Thresholds};

/// Data-mode controller.
#[derive(Debug, Clone)]
pub struct DataController {
    robot: RobotModel,
    fusion: Fusion,
    table: CellTable,
    fz: Vec<f64>,
    active: ActiveSet,
    joints_k: ActiveJoints,
    frames: Frames,
    joints: JointTerms,
    tau: Tau,
    stats: TorqueStats,
}

impl DataController {
    /// From the robot, the cell table (index i = row i), Alg. 1's thresholds and gains.
    pub fn new(
        robot: &RobotModel,
        cells: &[Cell],
        thresholds: &Thresholds,
        gains: &Gains,
        algorithm: Algorithm,
    ) -> Self {
        let n = cells.len();
        Self {
            robot: robot.clone(),
            fusion: Fusion::new(thresholds, gains),
            table: CellTable::new(cells, algorithm),
            fz: vec![0.0; n],
            active: ActiveSet::new(n),
            joints_k: ActiveJoints::default(),
            frames: Frames::default(),
            joints: JointTerms::default(),
            tau: [0.0; DOF],
            stats: TorqueStats { cells: n, ..TorqueStats::default() },
        }
    }

    /// New thresholds and gains (applied by the caller at a tick boundary). Data mode re-fuses
    /// each cell with its next sample, so only Alg. 1's parameters change here.
    pub fn set_params(&mut self, thresholds: &Thresholds, gains: &Gains) {
        self.fusion = Fusion::new(thresholds, gains);
    }

    /// Alg. 3: F_z,i := Alg. 1 (F_c, F_p) for cell index `i` (from [`crate::skin::CellIndex`]).
    /// Returns false (and counts it) for an index out of range.
    #[inline]
    pub fn on_sample(&mut self, i: usize, fc: f64, fp: f64) -> bool {
        let fz = self.fusion.fz(fc, fp); // l. 3
        self.set_fz(i, fz)
    }

    /// Stores an already fused F_z,i (Alg. 3 l. 4). A non-finite or negative value counts as 0.
    #[inline]
    pub fn set_fz(&mut self, i: usize, fz: f64) -> bool {
        let Some(slot) = self.fz.get_mut(i) else {
            self.stats.rejected += 1;
            return false;
        };
        let fz = if fz > 0.0 && fz.is_finite() { fz } else { 0.0 };
        *slot = fz; // l. 4
        let k = self.table.terms[i].k;
        if fz > 0.0 {
            if self.active.insert(i) {
                self.joints_k.add(k);
            }
        } else if self.active.remove(i) {
            self.joints_k.remove(k);
        }
        self.stats.samples += 1;
        true
    }

    /// Alg. 4: tau(q) over the active cells. A q with a non-finite entry is rejected (counted)
    /// and the previous tau returned.
    pub fn update(&mut self, q: &[f64; DOF]) -> Tau {
        if !q.iter().all(|v| v.is_finite()) {
            self.stats.rejected += 1;
            return self.tau;
        }
        self.stats.updates += 1;
        let mut tau = [0.0; DOF]; // l. 1
        forward_kinematics_into(&self.robot, q, &mut self.frames); // l. 2
        if self.table.algorithm == Algorithm::ComponentWise {
            self.joints.update_all(&self.frames); // l. 3-5
        }
        for &i in self.active.as_slice() {
            let i = i as usize;
            let tau_i = self.table.torque(&self.frames, &self.joints, i, self.fz[i]); // l. 7-8
            for (acc, t) in tau.iter_mut().zip(tau_i) {
                *acc += t; // l. 9
            }
        }
        self.tau = tau;
        tau
    }

    /// The tau of the last update.
    pub fn tau(&self) -> Tau {
        self.tau
    }

    /// F_z,i of cell i.
    pub fn fz(&self, i: usize) -> Option<f64> {
        self.fz.get(i).copied()
    }

    /// All F_z,i, index order.
    pub fn fz_all(&self) -> &[f64] {
        &self.fz
    }

    /// The frames ^lT_0 of the last update.
    pub fn frames(&self) -> &Frames {
        &self.frames
    }

    pub fn algorithm(&self) -> Algorithm {
        self.table.algorithm
    }

    pub fn len(&self) -> usize {
        self.table.len()
    }

    pub fn is_empty(&self) -> bool {
        self.table.len() == 0
    }

    /// Status counters.
    pub fn stats(&self) -> TorqueStats {
        TorqueStats {
            active_cells: self.active.len(),
            active_joints: self.joints_k.len(),
            k_max: self.joints_k.k_max(),
            ..self.stats
        }
    }
}
