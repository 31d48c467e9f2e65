//! Skin calibration from an idle skin: per-cell noise statistics and the threshold proposal of
//! `skinctl tune`.
//!
//! [`NoiseCollector`] is a pure accumulator. The daemon feeds it every raw cell sample it decodes
//! (`[force1, force2, force3]` as 10-bit counts, proximity as a 16-bit count) while a collection
//! runs; [`NoiseCollector::report`] turns it into a serialisable [`NoiseReport`], which travels
//! through the control socket. [`propose`] turns a report into baselines, thresholds and
//! broken-cell flags.
//!
//! # The proposal rule (after iCub's skinManager)
//!
//! iCub calibrates for 5 s with nothing touching the skin: baseline = mean, touch threshold =
//! 95th percentile minus the baseline (at least 1 count), and touch when `raw - baseline >
//! threshold + margin`. skind maps that onto Alg. 1 of the first paper:
//!
//! - per cell i and channel c: `baseline[i][c] = mean[i][c] / full_scale[c]` (normalised units,
//!   the `baseline` of the cell table; force full scale 1024 counts, proximity 65536);
//! - Alg. 1 compares `F_c` (the sum of the three baseline-removed normalised forces) with one
//!   global `F_c,th`. So the collector also accumulates the per-sample sum of the three force counts
//!   (channel [`FC_SUM`]); the cell's force noise is `d_i = max(P95(sum_i) - mean(sum_i), 1 count)`,
//!   in counts, times the largest of the cell's three force scales;
//! - `F_c,th = max over healthy cells of (max(d_i, 3 D_f s_i) + margin_force) / 1024`, D_f the
//!   proposed force send-on-delta threshold and s_i the largest force scale (see below);
//! - likewise `F_p,th = max over healthy cells of (max(P95(p_i) - mean(p_i), 1 count) * scale_p +
//!   margin_proximity) / 65536`;
//! - broken cells (see [`CellFlag`]) are reported and excluded from the maxima (a stuck or
//!   saturated cell must not drive the global threshold). `F_z,th`, `F_z,e,th` and `q_e,th` are
//!   not proposed.
//!
//! Percentiles come from a per-channel fixed-bin histogram ([`CountHistogram`]): 256 bins, one count
//! wide for forces and [`PROXIMITY_BIN_WIDTH`] counts for proximity, placed once, after the first
//! 32 samples, so that their median lies in bin 64; the window never moves or widens. A sample
//! outside it is counted exactly as under- or overflow. So a glitch as the first sample cannot
//! place the window above the noise (it does not move a median of 32), and a later touch (one
//! cell brushed once) does not coarsen the bins: a glitch or a touch costs neither resolution nor
//! the percentile, and F_c,th stays what it is without it. A P95 is the upper edge of the bin
//! that holds it (exact for one-count bins); when more than 5 % of a channel's samples lie
//! outside the window (a skin touched for much of the collection, or at its start) its P95 is
//! unknown and the cell is flagged [`CellFlag::Touched`] (left out of the maxima: a touch must not
//! become the whole skin's threshold). The thresholds also lie above the residual send-on-delta
//! can leave after a release in event mode (three force channels' `event_delta_force`, one
//! proximity `event_delta_proximity`, times the cell's scale).

mod collector;
mod histogram;
mod propose;

pub use collector::{CHANNELS, CellNoise, ChannelStats, FC_SUM, NoiseCollector, NoiseReport, PROXIMITY};
pub use histogram::{BINS, CountHistogram};
pub use propose::{CellFlag, CellProposal, Proposal, Rail, Rule, propose};

/// Full scale of a force channel [counts] (10 bits: raw 0..=1023, normalised = raw / 1024).
pub const FORCE_FULL_SCALE: f64 = 1024.0;
/// Full scale of the proximity channel [counts] (16 bits).
pub const PROXIMITY_FULL_SCALE: f64 = 65536.0;
/// Largest raw force count.
pub const FORCE_MAX: u16 = 1023;
/// Largest raw proximity count.
pub const PROXIMITY_MAX: u16 = u16::MAX;
/// Histogram bin width of the proximity channel [counts].
pub const PROXIMITY_BIN_WIDTH: u32 = 16;
