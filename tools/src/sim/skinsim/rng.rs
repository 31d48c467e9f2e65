//! Seeded, deterministic random numbers: SplitMix64 streams, one per cell and purpose, so that
//! changing one cell's mode or rate never changes another cell's noise.

/// SplitMix64 (Steele, Lea, Flood 2014): 64-bit state, one multiply-xorshift per draw.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Rng(u64);

impl Rng {
    /// A stream for `(seed, key, purpose)`; different keys give unrelated streams.
    pub fn stream(seed: u64, key: u64, purpose: u64) -> Rng {
        let mut r = Rng(seed ^ 0x9E37_79B9_7F4A_7C15);
        let a = r.next_u64() ^ key.wrapping_mul(0xD1B5_4A32_D192_ED03);
        let mut r = Rng(a);
        let b = r.next_u64() ^ purpose.wrapping_mul(0x8CB9_2BA7_2F3D_8DD7);
        Rng(b)
    }

    /// Next 64 random bits.
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    #[inline]
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in [-1, 1).
    #[inline]
    pub fn symmetric(&mut self) -> f64 {
        2.0 * self.uniform() - 1.0
    }

    /// Three bell-shaped noise values from one draw: Irwin-Hall(3) (sum of three uniforms, centred)
    /// scaled to unit standard deviation. Bounded at +-3 sigma exactly, so a quiet channel stays
    /// provably below its send-on-delta threshold (see `sensor::SensorModel::quiet_delta`).
    #[inline]
    pub fn noise3(&mut self) -> [f64; 3] {
        let x = self.next_u64();
        let mut out = [0.0; 3];
        for (j, o) in out.iter_mut().enumerate() {
            let mut s = 0.0;
            for k in 0..3 {
                // 7 bits per uniform, 9 uniforms from 63 bits.
                let bits = (x >> (21 * j + 7 * k)) & 0x7F;
                s += (bits as f64 + 0.5) / 128.0;
            }
            // Sum of three U(0,1) has mean 1.5 and sigma 0.5; bounded by +-1.5 = 3 sigma.
            *o = (s - 1.5) * 2.0;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_are_deterministic_and_distinct() {
        let a: Vec<u64> = (0..4).scan(Rng::stream(7, 1, 0), |r, _| Some(r.next_u64())).collect();
        let b: Vec<u64> = (0..4).scan(Rng::stream(7, 1, 0), |r, _| Some(r.next_u64())).collect();
        let c: Vec<u64> = (0..4).scan(Rng::stream(7, 2, 0), |r, _| Some(r.next_u64())).collect();
        assert_eq!(a, b);
        assert_ne!(a, c);
    }

    #[test]
    fn noise_is_bounded_at_three_sigma_with_unit_variance() {
        let mut r = Rng::stream(1, 2, 3);
        let (mut sum, mut sq, mut max) = (0.0, 0.0, 0.0f64);
        let n = 30_000;
        for _ in 0..n {
            for v in r.noise3() {
                sum += v;
                sq += v * v;
                max = max.max(v.abs());
            }
        }
        let m = sum / (3 * n) as f64;
        let var = sq / (3 * n) as f64 - m * m;
        assert!(m.abs() < 0.02, "mean {m}");
        assert!((var - 1.0).abs() < 0.05, "variance {var}");
        assert!(max <= 3.0, "bound {max}");
    }
}
