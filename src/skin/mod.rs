//! Skin cells: raw samples, normalisation with per-cell baseline and scale, Alg. 1 force fusion,
//! and the O(1) cell id -> controller index map.
//!
//! Pipeline for one cell (first paper, Sec. II-C):
//! `RawSample` (10-bit force counts, 16-bit proximity) --[`Calibration::normalise`]--> (F_c, F_p)
//! --[`Fusion::fz`], Alg. 1--> F_z (a cell is active when F_z > 0).

mod fusion;
mod index;
mod sample;

pub use fusion::Fusion;
pub use index::{CellIndex, CellIndexError, MAX_CELLS};
pub use sample::{Calibration, FORCE_FULL_SCALE, PROXIMITY_FULL_SCALE, RawSample};
