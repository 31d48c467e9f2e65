//! What a reading can reach: the largest F_c and F_p (Alg. 1) that any cell of the table can
//! report, so that a threshold no reading can exceed is refused instead of silently disabling the
//! skin (`f_c_th = 15`, counts written where normalised units belong).
//!
//! A channel is normalised as `(raw / full_scale - baseline) * scale`, negatives clamped to 0
//! (`skin::sample`). Baselines change at run time (`skinctl tune --apply`) and are >= 0, so the
//! bound takes the largest raw value with a zero baseline: F_c <= sum of the three force scales
//! times 1023/1024, F_p <= the proximity scale times 65535/65536.

use super::schema::CellEntry;
use crate::skin::Thresholds;

/// Largest raw force count (10 bits) and its full scale.
const FORCE_MAX: f64 = 1023.0;
const FORCE_FULL_SCALE: f64 = 1024.0;
/// Largest raw proximity count (16 bits) and its full scale.
const PROXIMITY_MAX: f64 = 65535.0;
const PROXIMITY_FULL_SCALE: f64 = 65536.0;

/// The largest F_c and F_p over the cells of a table (normalised units).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FusionReach {
    pub f_c_max: f64,
    pub f_p_max: f64,
}

impl FusionReach {
    /// Over the channel scales `[force1, force2, force3, proximity]` of every cell; `None` without
    /// cells (no bound to check).
    pub fn of_scales(scales: impl IntoIterator<Item = [f64; 4]>) -> Option<Self> {
        scales.into_iter().fold(None, |acc: Option<Self>, s| {
            let f_c = s[..3].iter().map(|v| v.max(0.0)).sum::<f64>() * FORCE_MAX / FORCE_FULL_SCALE;
            let f_p = s[3].max(0.0) * PROXIMITY_MAX / PROXIMITY_FULL_SCALE;
            Some(match acc {
                Some(a) => Self { f_c_max: a.f_c_max.max(f_c), f_p_max: a.f_p_max.max(f_p) },
                None => Self { f_c_max: f_c, f_p_max: f_p },
            })
        })
    }

    /// Over the rows of a cell table.
    pub fn of_cells(cells: &[CellEntry]) -> Option<Self> {
        Self::of_scales(cells.iter().map(|c| c.scale))
    }

    /// The thresholds of Alg. 1 (l. 1-6) that no reading can reach, as (key, message). Alg. 1 keeps
    /// a value at its threshold, so a threshold equal to the maximum is allowed.
    pub fn check(&self, t: &Thresholds) -> Vec<(&'static str, String)> {
        let mut out = Vec::new();
        if t.f_c_th > self.f_c_max {
            out.push((
                "f_c_th",
                format!(
                    "F_c,th = {} is above the largest F_c any cell can report ({:.4}: the sum of its three \
                     normalised force channels, raw / 1024 times the cell's scales), so no contact would ever \
                     be detected; thresholds are normalised units, not counts",
                    t.f_c_th, self.f_c_max
                ),
            ));
        }
        if t.f_p_th > self.f_p_max {
            out.push((
                "f_p_th",
                format!(
                    "F_p,th = {} is above the largest F_p any cell can report ({:.4}: raw / 65536 times the \
                     cell's proximity scale), so no proximity would ever be detected; thresholds are \
                     normalised units, not counts",
                    t.f_p_th, self.f_p_max
                ),
            ));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn th(f_c_th: f64, f_p_th: f64) -> Thresholds {
        Thresholds { f_c_th, f_p_th, f_z_th: 0.2, f_z_e_th: 0.05, q_e_th: 0.0005 }
    }

    #[test]
    fn unit_scales_reach_just_below_three_and_one() {
        let r = FusionReach::of_scales([[1.0; 4], [1.0; 4]]).unwrap();
        assert_eq!(r.f_c_max, 3.0 * 1023.0 / 1024.0);
        assert_eq!(r.f_p_max, 65535.0 / 65536.0);
        assert!(r.check(&th(0.015, 0.05)).is_empty());
        assert!(r.check(&th(r.f_c_max, r.f_p_max)).is_empty(), "a threshold a full reading meets is allowed");
        let keys: Vec<_> = r.check(&th(15.0, 1.5)).into_iter().map(|(k, _)| k).collect();
        assert_eq!(keys, ["f_c_th", "f_p_th"]);
    }

    #[test]
    fn the_most_sensitive_cell_sets_the_bound() {
        let r = FusionReach::of_scales([[1.0; 4], [2.0, 4.0, 4.0, 3.0]]).unwrap();
        assert_eq!(r.f_c_max, 10.0 * 1023.0 / 1024.0);
        assert_eq!(r.f_p_max, 3.0 * 65535.0 / 65536.0);
        assert!(r.check(&th(9.0, 2.5)).is_empty());
        assert_eq!(FusionReach::of_scales([]), None);
    }
}
