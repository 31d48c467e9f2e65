//! Skin cells: raw samples, normalisation with per-cell baseline and scale, Alg. 1 force fusion,
//! the O(1) cell id -> controller index map, and the skin's parameters (cells, boxes, thresholds).
//!
//! Pipeline for one cell (first paper, Sec. II-C):
//! `RawSample` (10-bit force counts, 16-bit proximity) --[`Calibration::normalise`]--> (F_c, F_p)
//! --[`Fusion::fz`], Alg. 1--> F_z (a cell is active when F_z > 0).

mod fusion;
mod index;
mod params;
mod sample;

pub use fusion::Fusion;
pub use index::{CellIndex, CellIndexError, MAX_CELLS};
pub use params::{
    Cell, Gains, InterfaceBox, MAX_EVENT_DELTA_FORCE, MAX_EVENT_DELTA_PROXIMITY, SkinMode, SkinParams, Thresholds,
    Transport, pose_from,
};
pub use sample::{Calibration, FORCE_FULL_SCALE, PROXIMITY_FULL_SCALE, RawSample};
