//! The skin joint controller in event mode (Alg. 5 and 6).
//!
//! `on_event` (Alg. 5) fuses a force or proximity event into F_z,i, ignores changes below
//! F_z,e,th, keeps the active-joint list K and k_max, brings the per-joint terms of a newly
//! active joint up to date and updates tau incrementally by -tau_i + tau_i'. `update(q)` (Alg. 6)
//! returns tau at once unless some |q_p,l - q_l| > q_e,th (a joint event); then it recomputes the
//! kinematics, the terms of joints 1..=k_max and k in K, every active tau_i, and re-sums tau.
//!
//! Deviation from Alg. 5 l. 13: an event that turns a cell on or off is applied whatever its size
//! (else a release could be lost for good), and `on_state` sets a cell's whole state (keyframes)
//! exactly; see docs/skin-torque.md.
//!
//! Drift: tau is a compensated sum ([`TorqueSum`]) between joint events, a fresh re-sum of the
//! tau_i at every joint event, and an exact 0 whenever no cell is active.
//!
//! Until the first `update(q)`, events are mapped at q = 0; the first update is always a joint
//! event (q_p starts as NaN).

use super::active::{ActiveJoints, ActiveSet};
use super::component::JointTerms;
use super::stats::TorqueStats;
use super::sum::TorqueSum;
use super::table::CellTable;
use super::{Algorithm, Tau};
use crate::model::kinematics::forward_kinematics_into;
use crate::model::{DOF, Frames, RobotModel};
use crate::skin::Fusion;
use crate::skin::{Cell, Gains, Thresholds};

/// A skin cell event carrying a new normalised value (Alg. 5 l. 6-11). Other event types
/// (acceleration, temperature) never reach the torque controller (Alg. 5 l. 1-3).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CellEvent {
    /// New F_c (normalised sum of the 3 force channels).
    Force(f64),
    /// New F_p (normalised proximity).
    Proximity(f64),
}

/// Event-mode controller.
#[derive(Debug, Clone)]
pub struct EventController {
    robot: RobotModel,
    fusion: Fusion,
    f_z_e_th: f64,
    q_e_th: f64,
    table: CellTable,
    fc: Vec<f64>,
    fp: Vec<f64>,
    fz: Vec<f64>,
    tau_i: Vec<Tau>,
    active: ActiveSet,
    k_list: ActiveJoints,
    /// ^{l-1}c_0 and ^{l-1}z_0 are current for l <= `axis_fresh`.
    axis_fresh: usize,
    /// ^kA_0, ^kB_0, ^kR_0 are current for joint k.
    link_fresh: [bool; DOF],
    q_p: [f64; DOF],
    frames: Frames,
    joints: JointTerms,
    tau: TorqueSum,
    stats: TorqueStats,
}

impl EventController {
    /// From the robot, the cells (index i = row i), thresholds (including F_z,e,th and q_e,th)
    /// and gains.
    pub fn new(
        robot: &RobotModel,
        cells: &[Cell],
        thresholds: &Thresholds,
        gains: &Gains,
        algorithm: Algorithm,
    ) -> Self {
        let n = cells.len();
        let mut frames = Frames::default();
        forward_kinematics_into(robot, &[0.0; DOF], &mut frames);
        Self {
            robot: robot.clone(),
            fusion: Fusion::new(thresholds, gains),
            f_z_e_th: thresholds.f_z_e_th,
            q_e_th: thresholds.q_e_th,
            table: CellTable::new(cells, algorithm),
            fc: vec![0.0; n],
            fp: vec![0.0; n],
            fz: vec![0.0; n],
            tau_i: vec![[0.0; DOF]; n],
            active: ActiveSet::new(n),
            k_list: ActiveJoints::default(),
            axis_fresh: 0,
            link_fresh: [false; DOF],
            q_p: [f64::NAN; DOF],
            frames,
            joints: JointTerms::default(),
            tau: TorqueSum::default(),
            stats: TorqueStats { cells: n, ..TorqueStats::default() },
        }
    }

    /// New thresholds and gains (applied by the caller at a tick boundary). Every cell's F_z,i is
    /// fused again from its last F_c and F_p with the new Alg. 1 parameters, so a changed
    /// threshold takes effect at once instead of at the cell's next event; O(cells), once.
    pub fn set_params(&mut self, thresholds: &Thresholds, gains: &Gains) {
        self.fusion = Fusion::new(thresholds, gains);
        self.f_z_e_th = thresholds.f_z_e_th;
        self.q_e_th = thresholds.q_e_th;
        for i in 0..self.fz.len() {
            let fz = self.fusion.fz(self.fc[i], self.fp[i]);
            if fz != self.fz[i] {
                self.apply(i, fz);
            }
        }
    }

    /// Alg. 5 for cell index `i`. Returns true when the event changed F_z,i (and tau); false
    /// when it was below F_z,e,th (and neither turned the cell on nor off) or rejected (index
    /// out of range).
    pub fn on_event(&mut self, i: usize, event: CellEvent) -> bool {
        if i >= self.fz.len() {
            self.stats.rejected += 1;
            return false;
        }
        match event {
            CellEvent::Force(v) => self.fc[i] = v,     // l. 7
            CellEvent::Proximity(v) => self.fp[i] = v, // l. 10
        }
        let fz = self.fusion.fz(self.fc[i], self.fp[i]); // l. 12
        // l. 13-15 (both values are finite; F_z,e,th = 0 applies every event), except for an event
        // that turns the cell on or off: that one is always applied. The paper's test alone drops
        // the release of a cell whose stored F_z,i is below F_z,e,th (possible whenever F_z,e,th >
        // F_z,th), and send-on-delta sends nothing more for a released cell: it would stay active,
        // its torque in tau for ever (docs/skin-torque.md).
        let switches = (fz > 0.0) != (self.fz[i] > 0.0);
        if !switches && (self.fz[i] - fz).abs() < self.f_z_e_th {
            self.stats.events_ignored += 1;
            return false;
        }
        self.apply(i, fz);
        self.stats.events_applied += 1;
        true
    }

    /// A cell's whole state (a keyframe, a data sample, or the seed on a mode switch or a new
    /// baseline): F_c,i and F_p,i are replaced and F_z,i is set to their fusion (Alg. 1) whenever it
    /// differs, without the F_z,e,th test of Alg. 5 l. 13: the state is the box's truth, not a
    /// change, and it is what repairs a lost event. Returns true when F_z,i (and tau) changed;
    /// false when it did not or `i` is out of range (counted as rejected).
    pub fn on_state(&mut self, i: usize, fc: f64, fp: f64) -> bool {
        if i >= self.fz.len() {
            self.stats.rejected += 1;
            return false;
        }
        self.fc[i] = fc;
        self.fp[i] = fp;
        let fz = self.fusion.fz(fc, fp);
        if fz == self.fz[i] {
            return false;
        }
        self.apply(i, fz);
        true
    }

    /// Alg. 5 l. 16-36 with an already fused F_z: stores it, maintains K and k_max, updates tau.
    fn apply(&mut self, i: usize, fz: f64) {
        let was_active = self.fz[i] > 0.0;
        self.fz[i] = fz; // l. 16
        let k = self.table.terms[i].k;
        let now_active = fz > 0.0;
        if now_active && !was_active {
            self.active.insert(i);
            if self.k_list.add(k) {
                // l. 17-25: joint k becomes active; bring its terms to the current frames.
                for l in self.axis_fresh + 1..=self.k_list.k_max() {
                    self.joints.update_axis(&self.frames, l); // l. 22
                }
                self.axis_fresh = self.axis_fresh.max(self.k_list.k_max());
                if !self.link_fresh[k - 1] {
                    self.joints.update_link(&self.frames, k); // l. 24
                    self.link_fresh[k - 1] = true;
                }
            }
        } else if was_active && !now_active {
            self.active.remove(i);
            self.k_list.remove(k); // l. 26-29
        }
        self.tau.sub(&self.tau_i[i]); // l. 30
        self.tau_i[i] = [0.0; DOF]; // l. 31
        if now_active {
            self.tau_i[i] = self.table.torque(&self.frames, &self.joints, i, fz); // l. 32-35
            self.tau.add(&self.tau_i[i]); // l. 36
        }
        if self.active.is_empty() {
            self.tau.clear(); // no active cell: tau is exactly 0
        }
    }

    /// Alg. 6: the skin torque for joint position q. A q with a non-finite entry is rejected
    /// (counted) and the current tau returned.
    pub fn update(&mut self, q: &[f64; DOF]) -> Tau {
        if !q.iter().all(|v| v.is_finite()) {
            self.stats.rejected += 1;
            return self.tau.value();
        }
        self.stats.updates += 1;
        // l. 1-10; the NaN q_p of a fresh controller always flags.
        let flag = self.q_p.iter().zip(q).any(|(p, q)| p.is_nan() || (p - q).abs() > self.q_e_th);
        if !flag {
            return self.tau.value();
        }
        self.joint_event(q);
        self.tau.value()
    }

    fn joint_event(&mut self, q: &[f64; DOF]) {
        self.stats.joint_events += 1;
        self.q_p = *q;
        forward_kinematics_into(&self.robot, q, &mut self.frames); // l. 11
        let k_max = self.k_list.k_max();
        for l in 1..=k_max {
            self.joints.update_axis(&self.frames, l); // l. 12
        }
        self.axis_fresh = k_max;
        for k in 1..=DOF {
            let in_k = self.k_list.contains(k);
            if in_k {
                self.joints.update_link(&self.frames, k); // l. 13-14
            }
            self.link_fresh[k - 1] = in_k;
        }
        // l. 15-20, as a fresh re-sum of the new tau_i (no drift carried over; a plain sum, as
        // accurate as the data-mode tick).
        let mut tau = [0.0; DOF];
        for &i in self.active.as_slice() {
            let i = i as usize;
            let tau_i = self.table.torque(&self.frames, &self.joints, i, self.fz[i]);
            for (acc, t) in tau.iter_mut().zip(&tau_i) {
                *acc += t;
            }
            self.tau_i[i] = tau_i;
        }
        self.tau.set(&tau);
    }

    /// The current tau (what `update` returns without a joint event).
    pub fn tau(&self) -> Tau {
        self.tau.value()
    }

    /// tau recomputed from scratch as a plain sum of the stored tau_i (for checks).
    pub fn tau_resummed(&self) -> Tau {
        let mut tau = [0.0; DOF];
        for &i in self.active.as_slice() {
            for (acc, t) in tau.iter_mut().zip(&self.tau_i[i as usize]) {
                *acc += t;
            }
        }
        tau
    }

    /// F_z,i of cell i as stored (the last applied event).
    pub fn fz(&self, i: usize) -> Option<f64> {
        self.fz.get(i).copied()
    }

    /// All stored F_z,i, index order.
    pub fn fz_all(&self) -> &[f64] {
        &self.fz
    }

    /// q_p: the joint position of the last joint event (NaN before the first).
    pub fn q_p(&self) -> [f64; DOF] {
        self.q_p
    }

    /// The frames ^lT_0(q_p).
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
            active_joints: self.k_list.len(),
            k_max: self.k_list.k_max(),
            ..self.stats
        }
    }
}
