//! Shared helpers of the torque tests (tests/core/torque_*.rs): a seeded generator, random cell
//! tables and configurations.
#![allow(dead_code)]

use nalgebra::{Matrix4, UnitQuaternion, Vector3};
use skind::model::DOF;
use skind::skin::{Cell, Gains, Thresholds};

/// SplitMix64: small, seeded, good enough for test stimuli.
pub struct Rng(pub u64);

impl Rng {
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    pub fn f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.f64()
    }
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }
    pub fn q(&mut self) -> [f64; DOF] {
        core::array::from_fn(|_| self.range(-3.1, 3.1))
    }
}

/// ^iT_k with a random unit rotation and a translation within +-0.15 m.
pub fn random_pose(rng: &mut Rng) -> Matrix4<f64> {
    let axis = Vector3::new(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), rng.range(-1.0, 1.0));
    let rot = UnitQuaternion::from_scaled_axis(axis * 3.0);
    let mut m = rot.to_homogeneous();
    let t = Vector3::new(rng.range(-0.15, 0.15), rng.range(-0.15, 0.15), rng.range(-0.15, 0.15));
    m.fixed_view_mut::<3, 1>(0, 3).copy_from(&t);
    m
}

/// `n` random cells on links 1..=6, ids 1..=n.
pub fn random_cells(rng: &mut Rng, n: usize) -> Vec<Cell> {
    (0..n)
        .map(|i| Cell {
            id: (i + 1) as u16,
            link: 1 + rng.below(DOF),
            box_id: 1,
            pose: random_pose(rng),
            baseline: [0.0; 4],
            scale: [1.0; 4],
        })
        .collect()
}

pub fn zero_thresholds() -> Thresholds {
    Thresholds { f_c_th: 0.0, f_p_th: 0.0, f_z_th: 0.0, f_z_e_th: 0.0, q_e_th: 0.0 }
}

pub fn gains() -> Gains {
    Gains { alpha_c: 40.0, alpha_p: 5.0 }
}

/// max_l |a_l - b_l|.
pub fn max_diff(a: &[f64; DOF], b: &[f64; DOF]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

/// max_l |a_l|.
pub fn max_abs(a: &[f64; DOF]) -> f64 {
    a.iter().map(|x| x.abs()).fold(0.0, f64::max)
}
