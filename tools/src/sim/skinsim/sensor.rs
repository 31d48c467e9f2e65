//! The sensor model of one skin cell: physical stimulus -> raw channel values at the hardware's
//! resolutions (force 10 bit, proximity 16 bit, acceleration 1/256 g, temperature 0.5 degC).
//!
//! Curves (docs/skin-sim.md plots them):
//! - Proximity from the distance d along the cell's normal ray to the nearest object surface:
//!   `p(d) = clamp(ln(d_max / d) / ln(d_max / d_sat), 0, 1)`: 0 beyond `d_max`, rising
//!   logarithmically, saturating at 1 for d <= d_sat (contact). It is the exact inverse of the
//!   TUM distance model `d = d_max exp(k (p - p_offset))` with `k = -ln(d_max / d_sat)` and
//!   `p_offset = 0`, so a controller using that model recovers d. Reading:
//!   `baseline + (1 - baseline) p(d)`, in 1/65536 of full scale.
//! - Force from the penetration depth delta of the cell's centre into the object:
//!   `F = k delta cos(theta)` [N] (k the contact stiffness, theta between the cell normal and the
//!   object's surface normal), split over the 3 capacitive taxels by where the contact lies:
//!   `w_j ~ max(0, 1 + 2 (o . u_j) / r_taxel)`, sum w_j = 1, with o the contact's offset in the cell
//!   plane and u_j the taxel directions (90, 210, 330 deg). Channel j reads
//!   `baseline_j + w_j F / force_full_scale_n` in 1/1024 of full scale; the three channels sum to
//!   F / 40 N by default, which the shipped alpha_c = 40 N maps back to F (Alg. 1).
//! - Acceleration: the specific force `R_0i^T (a_i - g)` (gravity rotated into the cell frame plus
//!   the cell's own acceleration a_i, a second difference of its positions), in 1/256 g, +-2 g.
//! - Temperature: per-cell ambient; touching an object with a temperature relaxes towards it
//!   (first order, `thermal_tau_s`). 0.5 degC steps.
//! - Per cell, seeded: baseline offsets (uniform within the spreads), bounded noise
//!   (Irwin-Hall(3), +-3 sigma) and a slow sinusoidal drift (period 120..600 s, random phase).

use serde::Deserialize;

/// Acceleration of one g [m/s^2] (the accelerometer's unit).
pub const G0: f64 = 9.80665;

/// Channel order used for thresholds: force 0..2, proximity, accel x, y, z, temperature 0, 1.
pub const CHANNELS: usize = 9;

/// Parameters of the sensor model. Defaults are documented in docs/skin-sim.md.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorModel {
    /// Proximity reads 0 at and beyond this distance [m].
    pub prox_d_max_m: f64,
    /// Proximity saturates (reads 1) at and below this distance [m].
    pub prox_d_sat_m: f64,
    /// Normal force that makes the three force channels sum to full scale [N].
    pub force_full_scale_n: f64,
    /// Default contact stiffness of objects [N/m].
    pub stiffness_n_per_m: f64,
    /// Radius of the three taxels' positions from the cell centre [m].
    pub taxel_radius_m: f64,
    /// Noise standard deviations: force [counts], proximity [counts], accel [counts], temperature [degC].
    pub noise_force: f64,
    pub noise_proximity: f64,
    pub noise_accel: f64,
    pub noise_temperature_c: f64,
    /// Drift amplitudes: force [counts], proximity [counts], temperature [degC].
    pub drift_force: f64,
    pub drift_proximity: f64,
    pub drift_temperature_c: f64,
    /// Drift periods are drawn uniformly in this range [s].
    pub drift_period_s: [f64; 2],
    /// Per-cell baseline offsets, uniform in +-spread: force and proximity [fraction of full scale].
    pub baseline_spread_force: f64,
    pub baseline_spread_proximity: f64,
    /// Ambient temperature of the cells [degC] and its per-cell spread.
    pub ambient_c: f64,
    pub ambient_spread_c: f64,
    /// Thermal time constant of a touched cell [s].
    pub thermal_tau_s: f64,
    /// Default send-on-delta thresholds, raw units: force, proximity, accel, temperature.
    pub thresholds: [u16; 4],
}

impl Default for SensorModel {
    fn default() -> Self {
        Self {
            prox_d_max_m: 0.05,
            prox_d_sat_m: 0.001,
            force_full_scale_n: 40.0,
            stiffness_n_per_m: 2000.0,
            taxel_radius_m: 0.008,
            noise_force: 0.5,
            noise_proximity: 8.0,
            noise_accel: 0.5,
            noise_temperature_c: 0.05,
            drift_force: 0.5,
            drift_proximity: 16.0,
            drift_temperature_c: 0.25,
            drift_period_s: [120.0, 600.0],
            baseline_spread_force: 0.001,
            baseline_spread_proximity: 0.002,
            ambient_c: 28.0,
            ambient_spread_c: 1.0,
            thermal_tau_s: 3.0,
            thresholds: [5, 96, 4, 2],
        }
    }
}

/// `[sensor]` table of a scenario: any subset of [`SensorModel`]'s fields.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Default)]
#[serde(deny_unknown_fields)]
pub struct SensorOverrides {
    pub prox_d_max_m: Option<f64>,
    pub prox_d_sat_m: Option<f64>,
    pub force_full_scale_n: Option<f64>,
    pub stiffness_n_per_m: Option<f64>,
    pub noise_force: Option<f64>,
    pub noise_proximity: Option<f64>,
    pub noise_accel: Option<f64>,
    pub noise_temperature_c: Option<f64>,
    pub drift_force: Option<f64>,
    pub drift_proximity: Option<f64>,
    pub drift_temperature_c: Option<f64>,
    pub ambient_c: Option<f64>,
    pub thresholds: Option<[u16; 4]>,
}

impl SensorModel {
    /// This model with a scenario's overrides applied.
    pub fn with(mut self, o: &SensorOverrides) -> Self {
        macro_rules! set {
            ($($f:ident),*) => { $( if let Some(v) = o.$f { self.$f = v; } )* };
        }
        set!(
            prox_d_max_m,
            prox_d_sat_m,
            force_full_scale_n,
            stiffness_n_per_m,
            noise_force,
            noise_proximity,
            noise_accel,
            noise_temperature_c,
            drift_force,
            drift_proximity,
            drift_temperature_c,
            ambient_c,
            thresholds
        );
        self
    }

    /// Normalised proximity p(d) in 0..=1 for the distance `d` [m] along the normal (None: no object).
    #[inline]
    pub fn proximity(&self, d: Option<f64>) -> f64 {
        match d {
            None => 0.0,
            Some(d) if d <= self.prox_d_sat_m => 1.0,
            Some(d) if d >= self.prox_d_max_m => 0.0,
            Some(d) => ((self.prox_d_max_m / d).ln() / (self.prox_d_max_m / self.prox_d_sat_m).ln()).clamp(0.0, 1.0),
        }
    }

    /// Inverse of [`Self::proximity`]: the TUM model d = d_max exp(k p), k = -ln(d_max / d_sat).
    pub fn distance_of(&self, p: f64) -> f64 {
        let k = -(self.prox_d_max_m / self.prox_d_sat_m).ln();
        self.prox_d_max_m * (k * p).exp()
    }

    /// Largest change between two samples of an untouched, unmoving cell, in raw units per
    /// modality (force, proximity, accel, temperature): 2 (3 sigma + drift) + 1 quantisation step.
    /// A send-on-delta threshold at or above it keeps an idle skin silent.
    pub fn quiet_delta(&self) -> [u16; 4] {
        let q = |sigma: f64, drift: f64| (2.0 * (3.0 * sigma + drift) + 1.0).floor() as u16;
        [
            q(self.noise_force, self.drift_force),
            q(self.noise_proximity, self.drift_proximity),
            q(self.noise_accel, 0.0),
            q(self.noise_temperature_c / 0.5, self.drift_temperature_c / 0.5),
        ]
    }
}

/// Quantise a fraction of full scale to `bits` (1/2^bits steps), clamped to the range.
#[inline]
pub fn quantise_fraction(fraction_counts: f64, max: u16) -> u16 {
    if fraction_counts.is_nan() {
        return 0;
    }
    fraction_counts.round().clamp(0.0, f64::from(max)) as u16
}

/// Taxel weights for a contact offset (x, y) in the cell plane [m]; they sum to 1.
#[inline]
pub fn taxel_weights(offset: [f64; 2], taxel_radius: f64) -> [f64; 3] {
    // Taxel directions at 90, 210, 330 degrees.
    const U: [[f64; 2]; 3] = [[0.0, 1.0], [-0.866_025_403_784_438_6, -0.5], [0.866_025_403_784_438_6, -0.5]];
    let mut w = [0.0; 3];
    let mut sum = 0.0;
    for j in 0..3 {
        let proj = offset[0] * U[j][0] + offset[1] * U[j][1];
        w[j] = (1.0 + 2.0 * proj / taxel_radius).max(0.0);
        sum += w[j];
    }
    if sum <= 0.0 {
        return [1.0 / 3.0; 3];
    }
    w.map(|v| v / sum)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn proximity_curve_saturates_and_inverts_the_tum_model() {
        let m = SensorModel::default();
        assert_eq!(m.proximity(None), 0.0);
        assert_eq!(m.proximity(Some(0.0)), 1.0);
        assert_eq!(m.proximity(Some(0.0005)), 1.0);
        assert_eq!(m.proximity(Some(0.06)), 0.0);
        let mut prev = 0.0;
        for i in (1..50).rev() {
            let p = m.proximity(Some(i as f64 * 0.001));
            assert!(p >= prev, "monotonic as the object approaches");
            prev = p;
        }
        for d in [0.002, 0.01, 0.03] {
            assert!((m.distance_of(m.proximity(Some(d))) - d).abs() < 1e-12);
        }
    }

    #[test]
    fn taxel_weights_sum_to_one_and_follow_the_contact() {
        let w = taxel_weights([0.0, 0.0], 0.008);
        assert!(w.iter().all(|&v| (v - 1.0 / 3.0).abs() < 1e-12));
        let w = taxel_weights([0.0, 0.004], 0.008);
        assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        assert!(w[0] > w[1] && w[0] > w[2]);
    }

    #[test]
    fn default_thresholds_keep_an_idle_skin_quiet() {
        let m = SensorModel::default();
        let q = m.quiet_delta();
        for k in 0..4 {
            assert!(m.thresholds[k] >= q[k], "modality {k}: threshold {} < quiet delta {}", m.thresholds[k], q[k]);
        }
    }
}
