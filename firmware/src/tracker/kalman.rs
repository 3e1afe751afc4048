//! The constant-velocity Kalman filter of one track, in the world frame.
//!
//! State `s = [x, y, vx, vy]` (metres, m/s), covariance `P` (4 × 4). Between two ticks `dt`
//! seconds apart (Bar-Shalom, Li, Kirubarajan, *Estimation with Applications to Tracking and
//! Navigation*, §6.3.2, the discretised white-noise-acceleration model):
//!
//! ```text
//! predict:  s ← F s,   P ← F P Fᵀ + Q
//!           F = [1 0 dt 0; 0 1 0 dt; 0 0 1 0; 0 0 0 1]
//!           Q = σa² [dt⁴/4 0 dt³/2 0; 0 dt⁴/4 0 dt³/2; dt³/2 0 dt² 0; 0 dt³/2 0 dt²]
//! update:   z = [x, y, vx, vy] measured, H = I, R = diag(σp², σp², σv², σv²)
//!           S = P + R,  K = P S⁻¹,  s ← s + K (z − s),
//!           P ← (I − K) P (I − K)ᵀ + K R Kᵀ      (Joseph form: stays symmetric in f32)
//! gate:     d² = νᵀ S_pp⁻¹ ν on the position innovation ν (the 2 × 2 position block of S)
//! ```
//!
//! Every operation is a plain `+ − × ÷` on `f32` (nalgebra's small fixed-size products and
//! closed-form inverses, no fused multiply-add), so the host and the Cortex-M4F compute the
//! same bits.

use nalgebra::{Matrix2, Matrix4, Vector2, Vector4};

/// One measurement in the world frame, with its standard deviations.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Measurement {
    /// Position east, north, metres.
    pub position: Vector2<f32>,
    /// Velocity east, north, m/s.
    pub velocity: Vector2<f32>,
    /// Standard deviation of each position coordinate, metres (> 0).
    pub position_sigma: f32,
    /// Standard deviation of each velocity coordinate, m/s (> 0).
    pub velocity_sigma: f32,
}

impl Measurement {
    /// `z = [x, y, vx, vy]`.
    fn vector(&self) -> Vector4<f32> {
        Vector4::new(
            self.position.x,
            self.position.y,
            self.velocity.x,
            self.velocity.y,
        )
    }

    /// `R = diag(σp², σp², σv², σv²)`.
    fn covariance(&self) -> Matrix4<f32> {
        let p = self.position_sigma * self.position_sigma;
        let v = self.velocity_sigma * self.velocity_sigma;
        Matrix4::from_diagonal(&Vector4::new(p, p, v, v))
    }
}

/// A constant-velocity estimate: state and covariance.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CvFilter {
    /// `[x, y, vx, vy]`.
    pub state: Vector4<f32>,
    /// Its covariance.
    pub covariance: Matrix4<f32>,
}

impl CvFilter {
    /// A filter started at a measurement: state = z, covariance = R.
    pub fn start(z: &Measurement) -> Self {
        CvFilter {
            state: z.vector(),
            covariance: z.covariance(),
        }
    }

    /// Position `(x, y)`.
    pub fn position(&self) -> Vector2<f32> {
        Vector2::new(self.state.x, self.state.y)
    }

    /// Velocity `(vx, vy)`.
    pub fn velocity(&self) -> Vector2<f32> {
        Vector2::new(self.state.z, self.state.w)
    }

    /// Move the estimate `dt_s` seconds on, with white acceleration noise of standard deviation
    /// `accel_sigma` (m/s²).
    pub fn predict(&mut self, dt_s: f32, accel_sigma: f32) {
        let f = transition(dt_s);
        self.state = f * self.state;
        self.covariance = f * self.covariance * f.transpose() + process_noise(dt_s, accel_sigma);
    }

    /// The position innovation `z − s` and its squared Mahalanobis distance; `None` when the
    /// position block of `S` cannot be inverted (only with non-positive sigmas, which the
    /// configuration refuses) or the distance is not finite.
    pub fn gate_distance(&self, z: &Measurement) -> Option<f32> {
        let nu = z.position - self.position();
        let r = z.position_sigma * z.position_sigma;
        let p = &self.covariance;
        let s = Matrix2::new(p.m11 + r, p.m12, p.m21, p.m22 + r);
        let inverse = s.try_inverse()?;
        let d2 = (nu.transpose() * inverse * nu).x;
        d2.is_finite().then_some(d2)
    }

    /// Fold in a measurement; returns `false` (and leaves the estimate as it was) when `S` cannot
    /// be inverted or the result is not finite.
    pub fn update(&mut self, z: &Measurement) -> bool {
        let r = z.covariance();
        let p = self.covariance;
        let Some(s_inverse) = (p + r).try_inverse() else {
            return false;
        };
        let gain = p * s_inverse;
        let innovation = z.vector() - self.state;
        let state = self.state + gain * innovation;
        let keep = Matrix4::identity() - gain;
        let covariance = keep * p * keep.transpose() + gain * r * gain.transpose();
        if !(state.iter().all(|v| v.is_finite()) && covariance.iter().all(|v| v.is_finite())) {
            return false;
        }
        self.state = state;
        self.covariance = covariance;
        true
    }
}

/// `F` for a step of `dt` seconds.
fn transition(dt: f32) -> Matrix4<f32> {
    let mut f = Matrix4::identity();
    f.m13 = dt;
    f.m24 = dt;
    f
}

/// `Q` for a step of `dt` seconds and acceleration noise `sigma` (m/s²).
fn process_noise(dt: f32, sigma: f32) -> Matrix4<f32> {
    let q = sigma * sigma;
    let dt2 = dt * dt;
    let a = q * dt2 * dt2 / 4.0;
    let b = q * dt2 * dt / 2.0;
    let c = q * dt2;
    Matrix4::new(
        a, 0.0, b, 0.0, //
        0.0, a, 0.0, b, //
        b, 0.0, c, 0.0, //
        0.0, b, 0.0, c,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn measurement(x: f32, y: f32, vx: f32, vy: f32, sp: f32, sv: f32) -> Measurement {
        Measurement {
            position: Vector2::new(x, y),
            velocity: Vector2::new(vx, vy),
            position_sigma: sp,
            velocity_sigma: sv,
        }
    }

    #[test]
    fn prediction_moves_the_state_at_its_velocity() {
        let mut f = CvFilter::start(&measurement(1.0, 2.0, 10.0, -5.0, 1.0, 1.0));
        f.predict(0.5, 0.0);
        assert_eq!(f.position(), Vector2::new(6.0, -0.5));
        // Without process noise: P_xx = σp² + dt²·σv² = 1 + 0.25.
        assert_eq!(f.covariance.m11, 1.25);
        assert_eq!(f.covariance.m13, 0.5);
    }

    #[test]
    fn process_noise_matches_the_white_acceleration_model() {
        // σa = 2, dt = 1: Q = 4·[1/4, 1/2, 1] = [1, 2, 4].
        let q = process_noise(1.0, 2.0);
        assert_eq!(
            (q.m11, q.m13, q.m33, q.m22, q.m24, q.m44),
            (1.0, 2.0, 4.0, 1.0, 2.0, 4.0)
        );
        assert_eq!(q.m12, 0.0);
    }

    #[test]
    fn equal_uncertainty_update_lands_halfway() {
        // P = R: K = ½ I, the estimate moves halfway and its variance halves.
        let mut f = CvFilter::start(&measurement(0.0, 0.0, 0.0, 0.0, 2.0, 1.0));
        assert!(f.update(&measurement(4.0, -2.0, 1.0, 0.0, 2.0, 1.0)));
        assert_eq!(f.position(), Vector2::new(2.0, -1.0));
        assert_eq!(f.velocity(), Vector2::new(0.5, 0.0));
        assert_eq!(f.covariance.m11, 2.0);
        assert_eq!(f.covariance.m33, 0.5);
    }

    #[test]
    fn gate_distance_is_the_squared_innovation_over_the_variance() {
        // P_pos = 1, R_pos = 3: S = 4 per axis; ν = (2, 2) → d² = 4/4 + 4/4 = 2.
        let f = CvFilter::start(&measurement(0.0, 0.0, 0.0, 0.0, 1.0, 1.0));
        let d2 = f.gate_distance(&measurement(2.0, 2.0, 0.0, 0.0, 3f32.sqrt(), 1.0));
        assert!((d2.unwrap() - 2.0).abs() < 1e-6);
    }

    #[test]
    fn a_singular_update_is_refused() {
        let mut f = CvFilter::start(&measurement(0.0, 0.0, 0.0, 0.0, 0.0, 0.0));
        let before = f;
        assert!(!f.update(&measurement(1.0, 1.0, 0.0, 0.0, 0.0, 0.0)));
        assert_eq!(f, before);
        assert!(f
            .gate_distance(&measurement(1.0, 1.0, 0.0, 0.0, 0.0, 0.0))
            .is_none());
    }
}
