//! Why a sensor configuration cannot be used, and the one check every parameter goes through
//! (`[sensors]` of a run's TOML: the cameras in `camera.rs`, detection and noise in
//! `detection.rs`).

/// Why a [`CameraConfig`](super::CameraConfig) cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SensorConfigError {
    /// There is no camera at all.
    #[error("sensors.cameras is empty: at least one camera is needed")]
    NoCameras,
    /// A parameter is outside its allowed range.
    #[error("sensors.{key} = {value} is invalid: allowed {allowed}")]
    InvalidParameter {
        /// The key, e.g. `cameras[1].fov_deg` or `detection.p_max`.
        key: String,
        /// The value given.
        value: f32,
        /// The allowed values.
        allowed: &'static str,
    },
}

/// `Ok` when `ok`, else the named parameter error.
pub(super) fn check(
    key: &str,
    value: f32,
    ok: bool,
    allowed: &'static str,
) -> Result<(), SensorConfigError> {
    if ok {
        Ok(())
    } else {
        Err(SensorConfigError::InvalidParameter {
            key: key.to_string(),
            value,
            allowed,
        })
    }
}
