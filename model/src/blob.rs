//! The blob writer: a [`QuantizedModel`] into the bytes `civs_firmware::qnet::FORMAT.md`
//! describes. Every section is written at the span [`civs_firmware::qnet::format`] gives, the
//! same table the loader reads, so the writer and the loader cannot drift apart.

use civs_firmware::config::{CELLS, PLANES, WINDOW};
use civs_firmware::crc::crc32;
use civs_firmware::qnet::arch::{LAYERS, LAYER_COUNT};
use civs_firmware::qnet::format::{self, Span};

use crate::quantize::{QuantiseError, QuantizedModel};

fn put(blob: &mut [u8], at: usize, bytes: &[u8]) {
    blob[at..at + bytes.len()].copy_from_slice(bytes);
}

/// Write `values` (already little-endian bytes each) into `span`, checking the count.
fn put_all<const N: usize>(
    blob: &mut [u8],
    span: Span,
    values: impl ExactSizeIterator<Item = [u8; N]>,
    layer: &'static str,
    part: &'static str,
) -> Result<(), QuantiseError> {
    let expected = span.len / N;
    if values.len() != expected {
        return Err(QuantiseError::WrongLength {
            layer,
            part,
            expected,
            found: values.len(),
        });
    }
    for (chunk, value) in blob[span.offset..span.end()]
        .chunks_exact_mut(N)
        .zip(values)
    {
        chunk.copy_from_slice(&value);
    }
    Ok(())
}

/// Recompute the trailing CRC-32 of a blob in place (for tools and tests that edit a blob).
pub fn seal_crc(blob: &mut [u8]) {
    let body = blob.len().saturating_sub(format::CRC_LEN);
    let crc = crc32(&blob[..body]);
    blob[body..].copy_from_slice(&crc.to_le_bytes());
}

impl QuantizedModel {
    /// The model blob, with the f32 section of [`QuantizedModel::float`] when `with_float`.
    pub fn to_blob(&self, with_float: bool) -> Result<Vec<u8>, QuantiseError> {
        if self.layers.len() != LAYER_COUNT || self.float.layers.len() != LAYER_COUNT {
            return Err(QuantiseError::WrongLength {
                layer: "model",
                part: "layers",
                expected: LAYER_COUNT,
                found: self.layers.len().min(self.float.layers.len()),
            });
        }
        let len = format::blob_len(with_float);
        let mut blob = vec![0u8; len];
        put(&mut blob, format::OFF_MAGIC, &format::MAGIC);
        put(
            &mut blob,
            format::OFF_VERSION,
            &format::VERSION.to_le_bytes(),
        );
        let flags = if with_float { format::FLAG_FLOAT } else { 0 };
        put(&mut blob, format::OFF_FLAGS, &flags.to_le_bytes());
        put(
            &mut blob,
            format::OFF_TOTAL_LEN,
            &(len as u32).to_le_bytes(),
        );
        let dims = [PLANES, WINDOW, CELLS, LAYER_COUNT];
        for (i, d) in dims.iter().enumerate() {
            put(
                &mut blob,
                format::OFF_INPUT_DIMS + 2 * i,
                &(*d as u16).to_le_bytes(),
            );
        }
        for (l, shape) in LAYERS.iter().enumerate() {
            for (i, v) in format::descriptor(shape).iter().enumerate() {
                let at = format::OFF_LAYERS + l * format::DESCRIPTOR_LEN + 2 * i;
                put(&mut blob, at, &v.to_le_bytes());
            }
        }
        for (i, a) in self.activations.iter().enumerate() {
            let at = format::OFF_ACTIVATIONS + i * format::ACTIVATION_RECORD_LEN;
            put(&mut blob, at, &a.scale.to_le_bytes());
            put(&mut blob, at + 4, &a.zero_point.to_le_bytes());
        }
        for ((shape, spans), q) in LAYERS.iter().zip(&format::INT8).zip(&self.layers) {
            let name = shape.name;
            let weights = q.weights.iter().map(|w| w.to_le_bytes());
            put_all(&mut blob, spans.weights, weights, name, "int8 weights")?;
            put_all(
                &mut blob,
                spans.bias,
                q.bias.iter().map(|b| b.to_le_bytes()),
                name,
                "bias",
            )?;
            let scales = q.weight_scale.iter().map(|s| s.to_le_bytes());
            put_all(&mut blob, spans.weight_scale, scales, name, "weight scales")?;
            let multipliers = q.multiplier.iter().map(|m| m.to_le_bytes());
            put_all(
                &mut blob,
                spans.multiplier,
                multipliers,
                name,
                "multipliers",
            )?;
            put_all(
                &mut blob,
                spans.shift,
                q.shift.iter().map(|s| s.to_le_bytes()),
                name,
                "shifts",
            )?;
        }
        if with_float {
            for ((shape, spans), f) in LAYERS.iter().zip(&format::FLOAT).zip(&self.float.layers) {
                let name = shape.name;
                let weights = f.weights.iter().map(|w| w.to_le_bytes());
                put_all(&mut blob, spans.weights, weights, name, "f32 weights")?;
                let bias = f.bias.iter().map(|b| b.to_le_bytes());
                put_all(&mut blob, spans.bias, bias, name, "f32 bias")?;
            }
        }
        seal_crc(&mut blob);
        Ok(blob)
    }
}
