//! Whether a visible object is detected, and how noisily: the stand-in for YOLOv3 on the CARLA
//! camera images the paper used.
//!
//! Detection probability (Eq. D1, ours):
//!
//! `p(d, v) = p_max · clamp(1 − d / d_max, 0, 1)^k · v^m`
//!
//! with `d` the distance from the sensor to the object's centre and `v` its visible share (visible
//! outline corners / corners). Why this shape: a detector's recall drops as the object shrinks in
//! the image (distance) and as it is cut by occluders (share); the power law lets the two be
//! tuned separately, and `p` reaches zero at `d_max` so nothing is ever seen beyond it. Defaults
//! `p_max = 0.99`, `d_max = 100 m`, `k = 0.2`, `m = 0.5` give a fully visible car 0.947 at 20 m,
//! 0.862 at 50 m and 0.750 at 75 m; one corner of four visible halves it.
//!
//! Noise (Gaussian, zero mean), growing linearly with distance: position `σ = σ₀ + σ₁·d` on each
//! of ahead/left, heading `σ_h = σ_h0 + σ_h1·d`, speed `σ_v = σ_v0 + σ_v1·d`.

use rand::Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use super::validate::{check, SensorConfigError};

/// Parameters of the detection probability, Eq. D1.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DetectionModel {
    /// Probability of detecting a fully visible object at the sensor, `p_max` (0..=1).
    pub p_max: f32,
    /// Distance at which the probability reaches zero, `d_max`, metres.
    pub d_max_m: f32,
    /// Distance exponent `k`: small values keep `p` high until close to `d_max`.
    pub distance_exponent: f32,
    /// Visible-share exponent `m`: 0 ignores occlusion, 1 makes `p` proportional to the share.
    pub share_exponent: f32,
}

impl Default for DetectionModel {
    fn default() -> Self {
        DetectionModel {
            p_max: 0.99,
            d_max_m: 100.0,
            distance_exponent: 0.2,
            share_exponent: 0.5,
        }
    }
}

impl DetectionModel {
    /// Eq. D1: the probability of detecting an object `distance_m` away with `visible_share`
    /// of its outline corners in line of sight (0 when nothing is visible).
    pub fn probability(&self, distance_m: f32, visible_share: f32) -> f32 {
        if visible_share <= 0.0 {
            return 0.0;
        }
        let closeness = (1.0 - distance_m / self.d_max_m).clamp(0.0, 1.0);
        let p = self.p_max
            * closeness.powf(self.distance_exponent)
            * visible_share.min(1.0).powf(self.share_exponent);
        p.clamp(0.0, 1.0)
    }

    pub(super) fn validate(&self) -> Result<(), SensorConfigError> {
        check(
            "detection.p_max",
            self.p_max,
            (0.0..=1.0).contains(&self.p_max),
            "0 <= p_max <= 1",
        )?;
        check(
            "detection.d_max_m",
            self.d_max_m,
            self.d_max_m > 0.0,
            "d_max_m > 0",
        )?;
        check(
            "detection.distance_exponent",
            self.distance_exponent,
            self.distance_exponent >= 0.0 && self.distance_exponent.is_finite(),
            ">= 0",
        )?;
        check(
            "detection.share_exponent",
            self.share_exponent,
            self.share_exponent >= 0.0 && self.share_exponent.is_finite(),
            ">= 0",
        )
    }
}

/// Standard deviations of the measurement noise, each `base + per_m · distance`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NoiseModel {
    /// Position σ at the sensor, metres (applied to ahead and to left).
    pub position_sigma_m: f32,
    /// Growth of the position σ per metre of distance (0.01: 1 m at 100 m).
    pub position_sigma_per_m: f32,
    /// Heading σ at the sensor, degrees.
    pub heading_sigma_deg: f32,
    /// Growth of the heading σ per metre of distance, degrees.
    pub heading_sigma_per_m_deg: f32,
    /// Speed σ at the sensor, m/s.
    pub speed_sigma_mps: f32,
    /// Growth of the speed σ per metre of distance, m/s.
    pub speed_sigma_per_m: f32,
}

impl Default for NoiseModel {
    fn default() -> Self {
        NoiseModel {
            position_sigma_m: 0.1,
            position_sigma_per_m: 0.01,
            heading_sigma_deg: 1.0,
            heading_sigma_per_m_deg: 0.05,
            speed_sigma_mps: 0.1,
            speed_sigma_per_m: 0.005,
        }
    }
}

/// One noise draw for a detection: offsets to add to the true values.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NoiseDraw {
    /// Metres, along the observer's heading.
    pub ahead_m: f32,
    /// Metres, to the observer's left.
    pub left_m: f32,
    /// Radians.
    pub heading_rad: f32,
    /// m/s.
    pub speed_mps: f32,
}

impl NoiseModel {
    /// Position σ at `distance_m`, metres.
    pub fn position_sigma(&self, distance_m: f32) -> f32 {
        self.position_sigma_m + self.position_sigma_per_m * distance_m
    }

    /// Heading σ at `distance_m`, radians.
    pub fn heading_sigma(&self, distance_m: f32) -> f32 {
        (self.heading_sigma_deg + self.heading_sigma_per_m_deg * distance_m).to_radians()
    }

    /// Speed σ at `distance_m`, m/s.
    pub fn speed_sigma(&self, distance_m: f32) -> f32 {
        self.speed_sigma_mps + self.speed_sigma_per_m * distance_m
    }

    /// Draws the noise of one detection at `distance_m` (four standard normals, in the order
    /// ahead, left, heading, speed).
    pub fn draw(&self, distance_m: f32, rng: &mut impl Rng) -> NoiseDraw {
        let (n1, n2) = standard_normal_pair(rng);
        let (n3, n4) = standard_normal_pair(rng);
        let s = self.position_sigma(distance_m);
        NoiseDraw {
            ahead_m: s * n1,
            left_m: s * n2,
            heading_rad: self.heading_sigma(distance_m) * n3,
            speed_mps: self.speed_sigma(distance_m) * n4,
        }
    }

    pub(super) fn validate(&self) -> Result<(), SensorConfigError> {
        let fields = [
            ("noise.position_sigma_m", self.position_sigma_m),
            ("noise.position_sigma_per_m", self.position_sigma_per_m),
            ("noise.heading_sigma_deg", self.heading_sigma_deg),
            (
                "noise.heading_sigma_per_m_deg",
                self.heading_sigma_per_m_deg,
            ),
            ("noise.speed_sigma_mps", self.speed_sigma_mps),
            ("noise.speed_sigma_per_m", self.speed_sigma_per_m),
        ];
        for (key, value) in fields {
            check(
                key,
                value,
                value >= 0.0 && value.is_finite(),
                "finite and >= 0",
            )?;
        }
        Ok(())
    }
}

/// Two independent standard normal draws from `rng`, by `rand_distr`'s ziggurat sampler (most
/// draws take one 64-bit number and a table lookup, where Box–Muller takes a logarithm, a
/// square root, a sine and a cosine).
pub fn standard_normal_pair(rng: &mut impl Rng) -> (f32, f32) {
    let a: f64 = rng.sample(StandardNormal);
    let b: f64 = rng.sample(StandardNormal);
    (a as f32, b as f32)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn default_probabilities_match_the_documented_values() {
        let m = DetectionModel::default();
        // 0.99 · 0.8^0.2 = 0.99 · 0.95635 = 0.94678
        assert!((m.probability(20.0, 1.0) - 0.946_78).abs() < 1e-4);
        // 0.99 · 0.25^0.2 = 0.99 · 0.75786 = 0.75028
        assert!((m.probability(75.0, 1.0) - 0.750_28).abs() < 1e-4);
        // One corner of four: × 0.25^0.5 = × 0.5
        assert!((m.probability(20.0, 0.25) - 0.473_39).abs() < 1e-4);
        assert_eq!(m.probability(100.0, 1.0), 0.0);
        assert_eq!(m.probability(20.0, 0.0), 0.0);
    }

    #[test]
    fn normal_draws_have_unit_variance() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let n = 20_000;
        let (mut sum, mut sq) = (0.0f64, 0.0f64);
        for _ in 0..n / 2 {
            let (a, b) = standard_normal_pair(&mut rng);
            for x in [a as f64, b as f64] {
                sum += x;
                sq += x * x;
            }
        }
        let mean = sum / n as f64;
        let var = sq / n as f64 - mean * mean;
        // Standard errors: mean 1/sqrt(n) = 0.007, variance sqrt(2/n) = 0.01; 5 σ bounds.
        assert!(mean.abs() < 0.035, "mean {mean}");
        assert!((var - 1.0).abs() < 0.05, "variance {var}");
    }

    #[test]
    fn sigmas_grow_linearly_with_distance() {
        let n = NoiseModel::default();
        assert!((n.position_sigma(50.0) - 0.6).abs() < 1e-6);
        assert!((n.heading_sigma(20.0) - 2.0_f32.to_radians()).abs() < 1e-6);
        assert!((n.speed_sigma(100.0) - 0.6).abs() < 1e-6);
    }
}
