//! The skin torque core (first paper): cell-wise (Alg. 2) and component-wise (eq. 11-20) torque,
//! data-mode (Alg. 3-4) and event-mode (Alg. 5-6) controllers.
//!
//! Sign convention (docs/skin-torque.md): a cell's z axis is its **outward** surface normal
//! (^iz_k, as in the TUM code). Alg. 1 gives the magnitude F_z,i >= 0 of a touch. Whatever
//! touches the cell pushes *into* the surface, so the force the controller maps through J_i^T is
//! the contact force `f_i = (0, 0, -F_z,i)^T` in the cell frame, i.e. `-F_z,i ^iz_0` in the base
//! frame. The sign enters in exactly one place, [`contact_force`], used by both algorithms: Alg. 2
//! l. 10 and eq. 20 multiply by `contact_force(F_z,i)` instead of `F_z,i`. The paper's
//! J_{l,i}(q) of eq. 20 is kept as published. The resulting tau moves the touched point along
//! -^iz_0, away from whatever touches it (tests/core/torque_direction.rs).
//!
//! Everything here is sans-IO: no clock, no IO, no allocation after construction.

mod active;
mod cellwise;
mod component;
mod data;
mod event;
mod stats;
mod sum;
mod table;

pub use active::{ActiveJoints, ActiveSet};
pub use cellwise::{cell_torque_cellwise, cellwise_torque};
pub use component::{CellTerms, JointTerms, cell_torque_componentwise};
pub use data::DataController;
pub use event::{CellEvent, EventController};
pub use stats::TorqueStats;
pub use sum::TorqueSum;

use crate::model::DOF;

/// A torque vector, one entry per joint.
pub type Tau = [f64; DOF];

/// The signed force along the cell's outward normal that a touch of magnitude `fz` (Alg. 1)
/// exerts on the cell: `-fz` (it pushes into the surface). The only place the sign enters.
#[inline(always)]
pub fn contact_force(fz: f64) -> f64 {
    -fz
}

/// Which per-cell torque computation a controller uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Algorithm {
    /// Alg. 2: ^iT_0 = ^kT_0 ^iT_k, explicit J_i^T(q) (eq. 2-5) applied to the cell's wrench.
    CellWise,
    /// Eq. 11-20: static per-cell parts, per-joint parts, tau_{l,i} = J_{l,i} F_{z,i}.
    #[default]
    ComponentWise,
}
