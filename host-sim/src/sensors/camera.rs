//! The roof cameras: where they look, how far, and the sensor configuration as a whole.

use serde::{Deserialize, Serialize};

use super::detection::{DetectionModel, NoiseModel};
use super::geometry::wrap_angle;
use super::validate::{check, SensorConfigError};

/// One roof camera, mounted at the vehicle centre.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Camera {
    /// Direction of the optical axis, degrees counter-clockwise from the vehicle's heading.
    pub yaw_deg: f32,
    /// Horizontal field of view, degrees (the camera sees `yaw ± fov/2`, edges included).
    pub fov_deg: f32,
    /// Farthest distance at which it can see a corner of an outline, metres.
    pub range_m: f32,
}

impl Camera {
    /// Whether a point at `bearing` radians from the vehicle heading (counter-clockwise) and
    /// `distance` metres away lies in this camera's view.
    #[inline]
    pub fn sees(&self, bearing: f32, distance: f32) -> bool {
        let half = self.fov_deg.to_radians() * 0.5;
        distance <= self.range_m && wrap_angle(bearing - self.yaw_deg.to_radians()).abs() <= half
    }
}

/// The camera rig and the detection model of every connected vehicle.
///
/// Default: three cameras of 60° at yaw −60°, 0°, +60°, together the half-plane ahead (180°,
/// `DESIGN.md` §1), each seeing 100 m (beyond the projection's 75 m so objects entering the
/// evaluation radius are already tracked).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraConfig {
    /// The cameras.
    pub cameras: Vec<Camera>,
    /// Detection probability (the stand-in for YOLOv3).
    pub detection: DetectionModel,
    /// Measurement noise on what is detected.
    pub noise: NoiseModel,
}

impl Default for CameraConfig {
    fn default() -> Self {
        let camera = |yaw_deg| Camera {
            yaw_deg,
            fov_deg: 60.0,
            range_m: 100.0,
        };
        CameraConfig {
            cameras: vec![camera(-60.0), camera(0.0), camera(60.0)],
            detection: DetectionModel::default(),
            noise: NoiseModel::default(),
        }
    }
}

impl CameraConfig {
    /// The farthest any camera sees, metres.
    pub fn max_range_m(&self) -> f32 {
        self.cameras.iter().map(|c| c.range_m).fold(0.0, f32::max)
    }

    /// Whether a point at `bearing` (radians from the heading) and `distance` is seen by some camera.
    #[inline]
    pub fn sees(&self, bearing: f32, distance: f32) -> bool {
        self.cameras.iter().any(|c| c.sees(bearing, distance))
    }

    /// Checks every parameter; the error names the first bad key and its allowed values.
    pub fn validate(&self) -> Result<(), SensorConfigError> {
        if self.cameras.is_empty() {
            return Err(SensorConfigError::NoCameras);
        }
        for (i, c) in self.cameras.iter().enumerate() {
            check(
                &format!("cameras[{i}].yaw_deg"),
                c.yaw_deg,
                c.yaw_deg.is_finite(),
                "finite",
            )?;
            check(
                &format!("cameras[{i}].fov_deg"),
                c.fov_deg,
                c.fov_deg > 0.0 && c.fov_deg <= 360.0,
                "0 < fov_deg <= 360",
            )?;
            check(
                &format!("cameras[{i}].range_m"),
                c.range_m,
                c.range_m > 0.0 && c.range_m <= 1000.0,
                "0 < range_m <= 1000",
            )?;
        }
        self.detection.validate()?;
        self.noise.validate()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_rig_covers_exactly_the_half_plane_ahead() {
        let cfg = CameraConfig::default();
        let deg = |d: f32| d.to_radians();
        assert!(cfg.sees(deg(0.0), 50.0));
        assert!(cfg.sees(deg(89.9), 50.0));
        assert!(cfg.sees(deg(-89.9), 50.0));
        assert!(!cfg.sees(deg(90.5), 50.0));
        assert!(!cfg.sees(deg(180.0), 1.0));
        assert!(cfg.sees(0.0, 100.0));
        assert!(!cfg.sees(0.0, 100.1));
        assert_eq!(cfg.max_range_m(), 100.0);
        assert_eq!(cfg.validate(), Ok(()));
    }

    #[test]
    fn validation_names_the_bad_key() {
        let mut cfg = CameraConfig::default();
        cfg.cameras[1].fov_deg = 0.0;
        let err = cfg.validate().unwrap_err();
        assert_eq!(
            err.to_string(),
            "sensors.cameras[1].fov_deg = 0 is invalid: allowed 0 < fov_deg <= 360"
        );
        cfg.cameras.clear();
        assert_eq!(cfg.validate(), Err(SensorConfigError::NoCameras));
    }

    #[test]
    fn toml_with_an_unknown_key_is_refused() {
        let bad =
            toml::from_str::<CameraConfig>("[[cameras]]\nyaw_deg = 0\nfov = 90\nrange_m = 50\n");
        assert!(bad.unwrap_err().to_string().contains("unknown field `fov`"));
        let good: CameraConfig =
            toml::from_str("[[cameras]]\nyaw_deg = 0\nfov_deg = 90\nrange_m = 50\n").unwrap();
        assert_eq!(
            good.cameras,
            vec![Camera {
                yaw_deg: 0.0,
                fov_deg: 90.0,
                range_m: 50.0
            }]
        );
        assert_eq!(good.detection, DetectionModel::default());
    }
}
