//! Post-training int8 quantisation into the firmware's convention (TFLite / CMSIS-NN,
//! `DESIGN.md` §3):
//!
//! - input: scale 1/252, zero point −126, so 0, ¼, ½, ¾, 1 are exact (−126, −63, 0, 63, 126);
//! - weights: int8, symmetric per output channel, `s_w = max|w| / 127`; fc2's two channels share
//!   one scale (the larger), so the int32 Q-values compare directly;
//! - biases: int32 with scale `s_in · s_w`;
//! - activations after ReLU: `[0, max]` over the calibration states mapped onto −128..=127, i.e.
//!   zero point −128 and scale `max / 255`;
//! - requantisation: `m = s_in · s_w / s_out` as `M · 2^−n` with `M` in [2^30, 2^31) where the
//!   shift range 0..=62 allows it (see `civs_firmware::qnet::requant` for the rounding).

use civs_firmware::config::INPUT_LEN;
use civs_firmware::qnet::arch::{LAYERS, LAYER_COUNT};
use civs_firmware::qnet::format;
use civs_firmware::qnet::TensorQuant;

use crate::network::FloatModel;

/// Input scale: 1/252.
pub const INPUT_SCALE: f32 = 1.0 / 252.0;
/// Input zero point: −126.
pub const INPUT_ZERO_POINT: i32 = -126;
/// Zero point of every ReLU output: real 0 is the lowest int8 value.
pub const RELU_ZERO_POINT: i32 = -128;

/// Why a model could not be quantised or written.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum QuantiseError {
    /// Calibration needs at least one state.
    #[error("calibration needs at least one input state, got none")]
    NoCalibrationStates,
    /// The model's layer count or a layer's parameter count differs from the architecture.
    #[error("{layer} {part}: {found} values, the architecture needs {expected}")]
    WrongLength {
        /// The layer.
        layer: &'static str,
        /// Which parameters.
        part: &'static str,
        /// Values the architecture needs.
        expected: usize,
        /// Values given.
        found: usize,
    },
    /// A weight, bias or calibrated range is NaN or infinite.
    #[error("{layer} {part} holds a NaN or infinite value; the float model has diverged")]
    NonFinite {
        /// The layer.
        layer: &'static str,
        /// Which values.
        part: &'static str,
    },
    /// A requantisation multiplier of 2^31 or more cannot be written.
    #[error("{layer} channel {channel}: requantisation multiplier {value} is >= 2^31")]
    MultiplierTooLarge {
        /// The layer.
        layer: &'static str,
        /// The output channel.
        channel: usize,
        /// The real multiplier.
        value: f64,
    },
}

/// One layer quantised.
#[derive(Clone, Debug, PartialEq)]
pub struct QuantizedLayer {
    /// int8 weights in the float layout.
    pub weights: Vec<i8>,
    /// int32 biases, scale `s_in · s_w`.
    pub bias: Vec<i32>,
    /// Per-output-channel weight scales.
    pub weight_scale: Vec<f32>,
    /// Requantisation multipliers (empty for the last layer).
    pub multiplier: Vec<i32>,
    /// Requantisation right shifts (empty for the last layer).
    pub shift: Vec<i32>,
}

/// A quantised model, with the float model it came from (for the blob's f32 section).
#[derive(Clone, Debug, PartialEq)]
pub struct QuantizedModel {
    /// The input and each requantised layer's output.
    pub activations: [TensorQuant; format::ACTIVATION_COUNT],
    /// The layers in order.
    pub layers: Vec<QuantizedLayer>,
    /// The float model.
    pub float: FloatModel,
}

/// Largest ReLU output of each requantised layer over `states`.
pub fn calibrate(
    model: &FloatModel,
    states: &[[f32; INPUT_LEN]],
) -> Result<[f32; LAYER_COUNT - 1], QuantiseError> {
    if states.is_empty() {
        return Err(QuantiseError::NoCalibrationStates);
    }
    let mut max = [0.0f32; LAYER_COUNT - 1];
    for state in states {
        let trace = model.forward_trace(state);
        for (m, out) in max.iter_mut().zip(&trace) {
            *m = out.iter().fold(*m, |a, &b| a.max(b));
        }
    }
    for (m, shape) in max.iter().zip(&LAYERS) {
        if !m.is_finite() {
            return Err(QuantiseError::NonFinite {
                layer: shape.name,
                part: "activations",
            });
        }
    }
    Ok(max)
}

/// `m` as `(M, n)` with `m ≈ M · 2^−n`, `M` in [2^30, 2^31) when `n` can stay within 0..=62.
pub fn decompose_multiplier(m: f64) -> Option<(i32, i32)> {
    if !(m.is_finite() && m > 0.0) {
        return None;
    }
    // n such that m · 2^n lies in [2^30, 2^31).
    let mut n = 30 - m.log2().floor() as i32;
    let mut scaled = (m * 2f64.powi(n)).round();
    if scaled >= 2f64.powi(31) {
        n -= 1;
        scaled = (m * 2f64.powi(n)).round();
    }
    if n > 62 {
        n = 62;
        scaled = (m * 2f64.powi(n)).round().max(1.0);
    }
    if n < 0 {
        return None;
    }
    Some((scaled as i32, n))
}

fn check_lengths(model: &FloatModel) -> Result<(), QuantiseError> {
    if model.layers.len() != LAYER_COUNT {
        return Err(QuantiseError::WrongLength {
            layer: "model",
            part: "layers",
            expected: LAYER_COUNT,
            found: model.layers.len(),
        });
    }
    for (shape, layer) in LAYERS.iter().zip(&model.layers) {
        let parts = [
            ("weights", shape.weight_len(), &layer.weights),
            ("bias", shape.out_channels, &layer.bias),
        ];
        for (part, expected, values) in parts {
            if values.len() != expected {
                let found = values.len();
                return Err(QuantiseError::WrongLength {
                    layer: shape.name,
                    part,
                    expected,
                    found,
                });
            }
            if values.iter().any(|v| !v.is_finite()) {
                return Err(QuantiseError::NonFinite {
                    layer: shape.name,
                    part,
                });
            }
        }
    }
    Ok(())
}

/// Round half away from zero and clamp.
fn round_clamp(value: f64, limit: f64) -> f64 {
    value.round().clamp(-limit, limit)
}

/// Quantise `model`, calibrating the activation ranges on `states`.
pub fn quantize(
    model: &FloatModel,
    states: &[[f32; INPUT_LEN]],
) -> Result<QuantizedModel, QuantiseError> {
    check_lengths(model)?;
    let max = calibrate(model, states)?;
    let mut activations = [TensorQuant {
        scale: INPUT_SCALE,
        zero_point: INPUT_ZERO_POINT,
    }; format::ACTIVATION_COUNT];
    for (slot, &m) in activations.iter_mut().skip(1).zip(&max) {
        let range = if m > 0.0 { m } else { 1.0 };
        *slot = TensorQuant {
            scale: range / 255.0,
            zero_point: RELU_ZERO_POINT,
        };
    }

    let mut layers = Vec::with_capacity(LAYER_COUNT);
    for (index, (shape, layer)) in LAYERS.iter().zip(&model.layers).enumerate() {
        let taps = shape.taps();
        let mut weight_scale: Vec<f32> = layer
            .weights
            .chunks_exact(taps)
            .map(|row| {
                let peak = row.iter().fold(0.0f32, |a, w| a.max(w.abs()));
                if peak > 0.0 {
                    peak / 127.0
                } else {
                    1.0
                }
            })
            .collect();
        if !format::is_requantised(index) {
            // fc2: one scale for both Q-values, so the raw accumulators are comparable.
            let common = weight_scale.iter().fold(0.0f32, |a, &b| a.max(b));
            weight_scale.iter_mut().for_each(|s| *s = common);
        }
        let weights = layer
            .weights
            .chunks_exact(taps)
            .zip(&weight_scale)
            .flat_map(|(row, &s)| {
                row.iter()
                    .map(move |&w| round_clamp(f64::from(w / s), 127.0) as i8)
            })
            .collect();
        let s_in = activations[index].scale;
        let bias = layer
            .bias
            .iter()
            .zip(&weight_scale)
            .map(|(&b, &s_w)| {
                let limit = f64::from(civs_firmware::qnet::format::MAX_ABS_BIAS);
                round_clamp(f64::from(b) / (f64::from(s_in) * f64::from(s_w)), limit) as i32
            })
            .collect();
        let (mut multiplier, mut shift) = (Vec::new(), Vec::new());
        if format::is_requantised(index) {
            let s_out = activations[index + 1].scale;
            for (channel, &s_w) in weight_scale.iter().enumerate() {
                let value = f64::from(s_in) * f64::from(s_w) / f64::from(s_out);
                let (m, n) =
                    decompose_multiplier(value).ok_or(QuantiseError::MultiplierTooLarge {
                        layer: shape.name,
                        channel,
                        value,
                    })?;
                multiplier.push(m);
                shift.push(n);
            }
        }
        layers.push(QuantizedLayer {
            weights,
            bias,
            weight_scale,
            multiplier,
            shift,
        });
    }
    Ok(QuantizedModel {
        activations,
        layers,
        float: model.clone(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn multipliers_decompose_into_q31() {
        // 0.5 = 2^30 · 2^−31; 0.75 = (3 · 2^29) · 2^−31; 3 = (3 · 2^29) · 2^−29.
        assert_eq!(decompose_multiplier(0.5), Some((1 << 30, 31)));
        assert_eq!(decompose_multiplier(0.75), Some((3 << 29, 31)));
        assert_eq!(decompose_multiplier(3.0), Some((3 << 29, 29)));
        // Just below 1: rounds up to 2^31, so one shift less: 2^30 · 2^−30 = 1.
        assert_eq!(decompose_multiplier(1.0 - 1e-12), Some((1 << 30, 30)));
        // Tiny multipliers hit the shift limit 62 and keep M ≥ 1.
        assert_eq!(decompose_multiplier(1e-30), Some((1, 62)));
        assert_eq!(decompose_multiplier(0.0), None);
        assert_eq!(decompose_multiplier(f64::NAN), None);
        assert_eq!(decompose_multiplier(2f64.powi(31)), None);
    }
}
