//! The model-blob loader: every check, once, in the order `FORMAT.md` gives — the cheap ones
//! (length, magic, version, flags, shapes, length field) before the CRC, the value checks after.

use super::arch::{LayerShape, LAYERS, LAYER_COUNT};
use super::error::{BlobError, QuantIssue};
use super::float::FloatLayer;
use super::format::{self, Span, MAX_ABS_BIAS};
use super::int8::{le_f32, le_i32, Int8Layer};
use super::TensorQuant;
use crate::config::{CELLS, PLANES, WINDOW};
use crate::crc::crc32;

/// Everything the loader extracts; the [`super::Plan`] is built from it.
pub(crate) struct Loaded<'a> {
    pub version: u16,
    pub flags: u16,
    pub crc: u32,
    pub activations: [TensorQuant; format::ACTIVATION_COUNT],
    pub int8: [Int8Layer<'a>; LAYER_COUNT],
    pub float: Option<[FloatLayer<'a>; LAYER_COUNT]>,
}

fn bytes_at<const N: usize>(blob: &[u8], at: usize) -> Result<[u8; N], BlobError> {
    blob.get(at..at + N)
        .and_then(|b| b.try_into().ok())
        .ok_or(BlobError::Truncated {
            needed: at + N,
            found: blob.len(),
        })
}

fn u16_at(blob: &[u8], at: usize) -> Result<u16, BlobError> {
    bytes_at(blob, at).map(u16::from_le_bytes)
}

fn u32_at(blob: &[u8], at: usize) -> Result<u32, BlobError> {
    bytes_at(blob, at).map(u32::from_le_bytes)
}

fn section(blob: &[u8], span: Span) -> Result<&[u8], BlobError> {
    blob.get(span.offset..span.end())
        .ok_or(BlobError::Truncated {
            needed: span.end(),
            found: blob.len(),
        })
}

fn expect_dim(
    layer: &'static str,
    what: &'static str,
    expected: u32,
    found: u16,
) -> Result<(), BlobError> {
    if u32::from(found) == expected {
        Ok(())
    } else {
        Err(BlobError::ShapeMismatch {
            layer,
            what,
            expected,
            found: u32::from(found),
        })
    }
}

/// Header checks: magic, version, flags, every dimension, the length field. Returns the flags.
fn check_header(blob: &[u8]) -> Result<(u16, u16), BlobError> {
    if blob.len() < format::HEADER_LEN {
        return Err(BlobError::Truncated {
            needed: format::HEADER_LEN,
            found: blob.len(),
        });
    }
    let magic: [u8; 4] = bytes_at(blob, format::OFF_MAGIC)?;
    if magic != format::MAGIC {
        return Err(BlobError::BadMagic { found: magic });
    }
    let version = u16_at(blob, format::OFF_VERSION)?;
    if version != format::VERSION {
        return Err(BlobError::UnsupportedVersion { found: version });
    }
    let flags = u16_at(blob, format::OFF_FLAGS)?;
    if flags & !format::KNOWN_FLAGS != 0 {
        return Err(BlobError::UnknownFlags { found: flags });
    }
    let input_dims = [
        ("planes", PLANES),
        ("window", WINDOW),
        ("cells", CELLS),
        ("layer_count", LAYER_COUNT),
    ];
    for (i, (what, expected)) in input_dims.into_iter().enumerate() {
        let found = u16_at(blob, format::OFF_INPUT_DIMS + 2 * i)?;
        expect_dim("input", what, expected as u32, found)?;
    }
    for (l, layer) in LAYERS.iter().enumerate() {
        let base = format::OFF_LAYERS + l * format::DESCRIPTOR_LEN;
        let expected = format::descriptor(layer);
        let fields = format::DESCRIPTOR_FIELDS.iter().zip(expected).enumerate();
        for (i, (&what, expected)) in fields {
            let found = u16_at(blob, base + 2 * i)?;
            expect_dim(layer.name, what, u32::from(expected), found)?;
        }
    }
    let has_float = flags & format::FLAG_FLOAT != 0;
    let expected_len = format::blob_len(has_float);
    let stored_len = u32_at(blob, format::OFF_TOTAL_LEN)?;
    if stored_len as usize != expected_len {
        return Err(BlobError::LengthFieldMismatch {
            stored: stored_len,
            expected: expected_len as u32,
        });
    }
    if blob.len() < expected_len {
        return Err(BlobError::Truncated {
            needed: expected_len,
            found: blob.len(),
        });
    }
    if blob.len() > expected_len {
        return Err(BlobError::TrailingBytes {
            expected: expected_len,
            found: blob.len(),
        });
    }
    Ok((version, flags))
}

fn check_crc(blob: &[u8]) -> Result<u32, BlobError> {
    let body_len = blob.len().saturating_sub(format::CRC_LEN);
    let body = blob.get(..body_len).unwrap_or_default();
    let stored = u32_at(blob, body_len)?;
    let computed = crc32(body);
    if stored == computed {
        Ok(stored)
    } else {
        Err(BlobError::BadCrc { stored, computed })
    }
}

fn check_scale(layer: &'static str, channel: Option<u16>, scale: f32) -> Result<(), BlobError> {
    if scale.is_finite() && scale > 0.0 {
        Ok(())
    } else {
        let issue = QuantIssue::Scale {
            bits: scale.to_bits(),
        };
        Err(BlobError::BadQuantisation {
            layer,
            channel,
            issue,
        })
    }
}

/// The name of activation tensor `i`: `"input"` or the layer whose output it is.
pub(crate) fn activation_name(i: usize) -> &'static str {
    match i.checked_sub(1).and_then(|l| LAYERS.get(l)) {
        Some(layer) => layer.name,
        None => "input",
    }
}

fn read_activations(blob: &[u8]) -> Result<[TensorQuant; format::ACTIVATION_COUNT], BlobError> {
    let mut out = [TensorQuant {
        scale: 1.0,
        zero_point: 0,
    }; format::ACTIVATION_COUNT];
    for (i, slot) in out.iter_mut().enumerate() {
        let at = format::OFF_ACTIVATIONS + i * format::ACTIVATION_RECORD_LEN;
        let scale = f32::from_le_bytes(bytes_at(blob, at)?);
        let zero_point = i32::from_le_bytes(bytes_at(blob, at + 4)?);
        let name = activation_name(i);
        check_scale(name, None, scale)?;
        if !(-128..=127).contains(&zero_point) {
            let issue = QuantIssue::ZeroPoint { found: zero_point };
            return Err(BlobError::BadQuantisation {
                layer: name,
                channel: None,
                issue,
            });
        }
        *slot = TensorQuant { scale, zero_point };
    }
    Ok(out)
}

/// 2^−n as an f32, exact for 0 ≤ n ≤ 126.
fn pow2_neg(n: u32) -> f32 {
    f32::from_bits((127 - n.min(126)) << 23)
}

/// Per-channel checks of one layer: bias range, weight scale, multiplier, shift (for the last
/// layer instead: all weight scales equal), and that
/// `multiplier · 2^−shift` is the real multiplier `s_in · s_w / s_out` to within half a unit of
/// the multiplier's last place (plus 10^−5 relative for the f32 arithmetic of this check).
fn check_layer(
    layer: &LayerShape,
    int8: &Int8Layer<'_>,
    scale_in: f32,
    scale_out: Option<f32>,
) -> Result<(), BlobError> {
    let name = layer.name;
    let biases = int8.bias.chunks_exact(4).map(le_i32);
    let scales = int8.weight_scale.chunks_exact(4).map(le_f32);
    for (c, (bias, w_scale)) in biases.zip(scales).enumerate() {
        let channel = Some(c as u16);
        if !(-MAX_ABS_BIAS..=MAX_ABS_BIAS).contains(&bias) {
            let issue = QuantIssue::Bias { found: bias };
            return Err(BlobError::BadQuantisation {
                layer: name,
                channel,
                issue,
            });
        }
        check_scale(name, channel, w_scale)?;
        let Some(scale_out) = scale_out else {
            // The last layer: one weight scale for all outputs, so `raw` compares directly.
            let first = int8.weight_scale.get(..4).map(le_f32).unwrap_or_default();
            if w_scale.to_bits() != first.to_bits() {
                let issue = QuantIssue::OutputScalesDiffer {
                    first_bits: first.to_bits(),
                    bits: w_scale.to_bits(),
                };
                return Err(BlobError::BadQuantisation {
                    layer: name,
                    channel,
                    issue,
                });
            }
            continue;
        };
        let at = 4 * c;
        let multiplier = int8
            .multiplier
            .get(at..at + 4)
            .map(le_i32)
            .unwrap_or_default();
        let shift = int8.shift.get(at..at + 4).map(le_i32).unwrap_or_default();
        if multiplier <= 0 {
            let issue = QuantIssue::Multiplier { found: multiplier };
            return Err(BlobError::BadQuantisation {
                layer: name,
                channel,
                issue,
            });
        }
        if !(0..=62).contains(&shift) {
            let issue = QuantIssue::Shift { found: shift };
            return Err(BlobError::BadQuantisation {
                layer: name,
                channel,
                issue,
            });
        }
        let unit = pow2_neg(shift as u32);
        let stored = multiplier as f32 * unit;
        let real = scale_in * w_scale / scale_out;
        // Written so that a NaN comparison counts as disagreement.
        let agrees = (stored - real).abs() <= unit + 1e-5 * real;
        if !agrees {
            let issue = QuantIssue::MultiplierDisagrees { multiplier, shift };
            return Err(BlobError::BadQuantisation {
                layer: name,
                channel,
                issue,
            });
        }
    }
    Ok(())
}

fn check_float(layer: &'static str, part: &'static str, bytes: &[u8]) -> Result<(), BlobError> {
    match bytes
        .chunks_exact(4)
        .map(le_f32)
        .position(|v| !v.is_finite())
    {
        None => Ok(()),
        Some(index) => Err(BlobError::NonFiniteFloat {
            layer,
            part,
            index: index as u32,
        }),
    }
}

/// Validate a blob and borrow its sections.
pub(crate) fn load(blob: &[u8]) -> Result<Loaded<'_>, BlobError> {
    let (version, flags) = check_header(blob)?;
    let crc = check_crc(blob)?;
    let activations = read_activations(blob)?;
    let empty = Int8Layer {
        weights: &[],
        bias: &[],
        weight_scale: &[],
        multiplier: &[],
        shift: &[],
    };
    let mut int8 = [empty; LAYER_COUNT];
    let layouts = LAYERS.iter().zip(format::INT8.iter()).zip(int8.iter_mut());
    for (index, ((shape, spans), slot)) in layouts.enumerate() {
        *slot = Int8Layer {
            weights: section(blob, spans.weights)?,
            bias: section(blob, spans.bias)?,
            weight_scale: section(blob, spans.weight_scale)?,
            multiplier: section(blob, spans.multiplier)?,
            shift: section(blob, spans.shift)?,
        };
        let scale_in = activations.get(index).map_or(1.0, |a| a.scale);
        let scale_out = if format::is_requantised(index) {
            activations.get(index + 1).map(|a| a.scale)
        } else {
            None
        };
        check_layer(shape, slot, scale_in, scale_out)?;
    }
    let float = if flags & format::FLAG_FLOAT != 0 {
        let mut layers = [FloatLayer {
            weights: &[],
            bias: &[],
        }; LAYER_COUNT];
        let layouts = LAYERS
            .iter()
            .zip(format::FLOAT.iter())
            .zip(layers.iter_mut());
        for ((shape, spans), slot) in layouts {
            *slot = FloatLayer {
                weights: section(blob, spans.weights)?,
                bias: section(blob, spans.bias)?,
            };
            check_float(shape.name, "weights", slot.weights)?;
            check_float(shape.name, "bias", slot.bias)?;
        }
        Some(layers)
    } else {
        None
    };
    Ok(Loaded {
        version,
        flags,
        crc,
        activations,
        int8,
        float,
    })
}
