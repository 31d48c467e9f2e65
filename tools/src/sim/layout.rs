//! Deterministic skin cell layouts: hexagonal cells on cylinders fitted to the links of a UR5.
//!
//! A [`Patch`] is a cylinder in the DH frame of one link: an axis (origin + direction), a radius,
//! a length along the axis and an angular coverage. Cells are hexagons of flat-to-flat width
//! `cell_size`, packed in rings around the axis: neighbouring rings are `cell_size * sqrt(3)/2`
//! apart along the axis and every other ring is turned by half a cell, which is the hexagonal
//! packing of the real skin patches. Each cell's frame has z = the outward surface normal
//! (radial), x = the cylinder axis and y = z x x, so frames are right-handed.
//!
//! Nothing here is random: the same patches give the same table, cell for cell, so layouts for
//! other arms or densities (1260 or 10,000 cells) come from the same routine.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use skind::config::CellEntry;

/// A cylindrical skin patch on one link.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Patch {
    /// Link k (1..=6) whose DH frame the patch is given in.
    pub link: u8,
    /// A point on the cylinder axis, link frame [m].
    pub origin: [f64; 3],
    /// Axis direction, link frame (normalised here).
    pub axis: [f64; 3],
    /// Direction of the angle 0 on the surface, perpendicular to the axis (orthogonalised here).
    pub reference: [f64; 3],
    pub radius: f64,
    /// Length covered along the axis from `origin` [m].
    pub length: f64,
    /// Angular coverage [rad], starting at `reference`; 2 pi = all around.
    pub coverage: f64,
}

/// Default per-cell baseline written into generated tables ([force x3, proximity], normalised).
/// The skin's untouched force reads about 0.003-0.005 of full scale; `skinctl tune` measures the
/// real values.
pub const DEFAULT_BASELINE: [f64; 4] = [0.004, 0.004, 0.004, 0.01];

/// Hexagonal cell width of the real skin [m].
pub const CELL_SIZE: f64 = 0.025;

/// The patches of the TOMM right arm: upper arm (link 2), forearm (link 3) and the two wrist
/// housings (links 4, 5), fitted to the UR5's DH frames. 120 + 99 + 20 + 14 = 253 cells.
pub fn tomm_right_arm_patches() -> Vec<Patch> {
    use core::f64::consts::PI;
    vec![
        // Upper arm: frame 2 sits at the elbow; the tube runs back along +x2 to the shoulder,
        // its centre line offset along z2 (UR5 shoulder offset), radius 6 cm.
        Patch {
            link: 2,
            origin: [0.07, 0.0, 0.125],
            axis: [1.0, 0.0, 0.0],
            reference: [0.0, 0.0, 1.0],
            radius: 0.06,
            length: 8.0 * CELL_SIZE * 0.866_025_403_784_438_6,
            coverage: 2.0 * PI,
        },
        // Forearm: frame 3 sits at wrist 1; the tube runs back along +x3 to the elbow.
        Patch {
            link: 3,
            origin: [0.05, 0.0, 0.016],
            axis: [1.0, 0.0, 0.0],
            reference: [0.0, 0.0, 1.0],
            radius: 0.045,
            length: 9.0 * CELL_SIZE * 0.866_025_403_784_438_6,
            coverage: 2.0 * PI,
        },
        // Wrist 1 housing, around the wrist-2 axis z4.
        Patch {
            link: 4,
            origin: [0.0, 0.0, -0.02],
            axis: [0.0, 0.0, 1.0],
            reference: [1.0, 0.0, 0.0],
            radius: 0.04,
            length: 2.0 * CELL_SIZE * 0.866_025_403_784_438_6,
            coverage: 2.0 * PI,
        },
        // Wrist 2 housing, around the wrist-3 axis z5, leaving the cable side free.
        Patch {
            link: 5,
            origin: [0.0, 0.0, -0.03],
            axis: [0.0, 0.0, 1.0],
            reference: [1.0, 0.0, 0.0],
            radius: 0.04,
            length: 2.0 * CELL_SIZE * 0.866_025_403_784_438_6,
            coverage: 7.0 / 10.0 * 2.0 * PI,
        },
    ]
}

/// Cells of one patch at `cell_size`, ids starting at `first_id`, in ring order.
pub fn cover(patch: &Patch, cell_size: f64, first_id: u16) -> Vec<CellEntry> {
    let axis = Vector3::from(patch.axis).normalize();
    let r0 = Vector3::from(patch.reference);
    let e1 = (r0 - axis * axis.dot(&r0)).normalize();
    let e2 = axis.cross(&e1);
    let origin = Vector3::from(patch.origin);
    let circumference = patch.radius * patch.coverage;
    let per_ring = ((circumference / cell_size) + 1e-9).floor().max(1.0) as usize;
    let full_circle = (patch.coverage - 2.0 * core::f64::consts::PI).abs() < 1e-9;
    // Angular pitch: spread the ring evenly over a full circle, else keep the cell width.
    let pitch = if full_circle { patch.coverage / per_ring as f64 } else { cell_size / patch.radius };
    let ring_gap = cell_size * 3f64.sqrt() / 2.0;
    let rings = ((patch.length / ring_gap) + 1e-9).floor().max(1.0) as usize;
    let mut out = Vec::with_capacity(rings * per_ring);
    let mut id = first_id;
    for ring in 0..rings {
        let s = (ring as f64 + 0.5) * ring_gap;
        let stagger = if ring % 2 == 1 { 0.5 } else { 0.0 };
        for j in 0..per_ring {
            let phi = (j as f64 + 0.5 + if full_circle { stagger } else { 0.0 }) * pitch;
            let normal = e1 * phi.cos() + e2 * phi.sin();
            let position = origin + axis * s + normal * patch.radius;
            let y = normal.cross(&axis);
            let rot = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[axis, y, normal]));
            let q = UnitQuaternion::from_rotation_matrix(&rot);
            out.push(CellEntry {
                id,
                link: patch.link,
                translation: [round(position.x, 1e6), round(position.y, 1e6), round(position.z, 1e6)],
                rotation: [round(q.w, 1e12), round(q.i, 1e12), round(q.j, 1e12), round(q.k, 1e12)],
                box_id: None,
                baseline: DEFAULT_BASELINE,
                scale: [1.0; 4],
            });
            id += 1;
        }
    }
    out
}

/// `v` rounded to `1 / per_unit` (nearest double to k / per_unit, so it prints short).
fn round(v: f64, per_unit: f64) -> f64 {
    let r = (v * per_unit).round() / per_unit;
    if r == 0.0 { 0.0 } else { r }
}

/// All patches at `cell_size`, ids 1, 2, 3, ... in patch order.
pub fn cover_all(patches: &[Patch], cell_size: f64) -> Vec<CellEntry> {
    let mut cells = Vec::new();
    for p in patches {
        let next = cells.len() as u16 + 1;
        cells.extend(cover(p, cell_size, next));
    }
    cells
}

/// The TOMM right arm: 253 cells of 2.5 cm.
pub fn tomm_right_arm() -> Vec<CellEntry> {
    cover_all(&tomm_right_arm_patches(), CELL_SIZE)
}

/// A denser layout of exactly `n` cells (up to 16382) over the same link surfaces: the patches
/// are lengthened to the whole link and the cell size shrinks until at least `n` cells fit; the
/// first `n` in table order are kept. For benchmarks and humanoid-scale tests (1260, 10,000).
pub fn dense_arm(n: usize) -> Vec<CellEntry> {
    let mut patches = tomm_right_arm_patches();
    // Whole-link lengths [m] for a dense cover.
    for (p, len) in patches.iter_mut().zip([0.30, 0.30, 0.06, 0.06]) {
        p.length = len;
        p.coverage = 2.0 * core::f64::consts::PI;
    }
    let mut size = CELL_SIZE;
    loop {
        let cells = cover_all(&patches, size);
        if cells.len() >= n || size < 1e-4 {
            let mut cells = cells;
            cells.truncate(n);
            return cells;
        }
        size *= 0.98;
    }
}

/// A cells file (`[[cell]]` rows) for `cells`, with a header comment.
pub fn to_cells_toml(cells: &[CellEntry], header: &str) -> String {
    let file = skind::config::schema::CellsFile { cells: cells.to_vec() };
    let body = toml::to_string(&file).unwrap_or_default();
    let mut out = String::new();
    for line in header.lines() {
        out.push_str("# ");
        out.push_str(line);
        out.push('\n');
    }
    out.push('\n');
    out.push_str(&body);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tomm_arm_has_253_cells_with_unique_ids_and_outward_normals() {
        let cells = tomm_right_arm();
        assert_eq!(cells.len(), 253);
        let per_link = |k| cells.iter().filter(|c| c.link == k).count();
        assert_eq!([per_link(2), per_link(3), per_link(4), per_link(5)], [120, 99, 20, 14]);
        let mut ids: Vec<u16> = cells.iter().map(|c| c.id).collect();
        ids.dedup();
        assert_eq!(ids, (1..=253).collect::<Vec<_>>());
        for c in &cells {
            let [w, x, y, z] = c.rotation;
            assert!(((w * w + x * x + y * y + z * z).sqrt() - 1.0).abs() < 1e-9);
        }
    }

    #[test]
    fn normals_point_away_from_the_patch_axis() {
        for p in tomm_right_arm_patches() {
            let axis = Vector3::from(p.axis).normalize();
            for c in cover(&p, CELL_SIZE, 1) {
                let [w, x, y, z] = c.rotation;
                let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
                let n = q * Vector3::z();
                let t = Vector3::from(c.translation) - Vector3::from(p.origin);
                let radial = t - axis * axis.dot(&t);
                assert!((radial.norm() - p.radius).abs() < 1e-5, "cell on the surface");
                assert!(n.dot(&radial.normalize()) > 1.0 - 1e-9, "normal is outward radial");
            }
        }
    }

    #[test]
    fn dense_layouts_have_the_requested_size() {
        assert_eq!(dense_arm(1260).len(), 1260);
        assert_eq!(dense_arm(10_000).len(), 10_000);
    }

    #[test]
    fn layout_is_deterministic() {
        assert_eq!(tomm_right_arm(), tomm_right_arm());
    }
}
