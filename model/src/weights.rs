//! The float network's weights as a file (`weights.bin`): what training checkpoints and resumes
//! from, and what the quantiser reads.
//!
//! Layout, little-endian: the 8 bytes `CIVSWT01`, a u32 layer count, then per layer a u32 weight
//! count, the weights as f32, a u32 bias count, the biases as f32.

use crate::network::{FloatLayer, FloatModel};

const MAGIC: &[u8; 8] = b"CIVSWT01";

/// Why weights could not be read.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum WeightsError {
    /// Not a weights file.
    #[error("not a CIVS weights file (it does not start with CIVSWT01)")]
    Magic,
    /// The file ends inside a count or a value list.
    #[error("truncated at byte {at}: a weights file of this header needs more")]
    Truncated {
        /// Where the bytes ran out.
        at: usize,
    },
    /// Bytes follow the last layer.
    #[error("{extra} bytes after the last layer")]
    Trailing {
        /// How many.
        extra: usize,
    },
}

impl FloatModel {
    /// The weights file of this model.
    pub fn to_weights_bytes(&self) -> Vec<u8> {
        let mut out = MAGIC.to_vec();
        out.extend_from_slice(&(self.layers.len() as u32).to_le_bytes());
        for layer in &self.layers {
            for values in [&layer.weights, &layer.bias] {
                out.extend_from_slice(&(values.len() as u32).to_le_bytes());
                for v in values.iter() {
                    out.extend_from_slice(&v.to_le_bytes());
                }
            }
        }
        out
    }

    /// A model from a weights file (its shapes are checked later, by the consumer).
    pub fn from_weights_bytes(bytes: &[u8]) -> Result<Self, WeightsError> {
        if bytes.get(..8) != Some(MAGIC.as_slice()) {
            return Err(WeightsError::Magic);
        }
        let mut at = 8;
        let u32_at = |at: &mut usize| -> Result<u32, WeightsError> {
            let b = bytes
                .get(*at..*at + 4)
                .ok_or(WeightsError::Truncated { at: *at })?;
            *at += 4;
            Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        };
        let layers = u32_at(&mut at)?;
        let mut model = FloatModel { layers: Vec::new() };
        for _ in 0..layers.min(64) {
            let mut lists = [Vec::new(), Vec::new()];
            for list in &mut lists {
                let n = u32_at(&mut at)? as usize;
                let end = at
                    .checked_add(n.saturating_mul(4))
                    .filter(|&e| e <= bytes.len())
                    .ok_or(WeightsError::Truncated { at })?;
                *list = bytes[at..end]
                    .chunks_exact(4)
                    .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                    .collect();
                at = end;
            }
            let [weights, bias] = lists;
            model.layers.push(FloatLayer { weights, bias });
        }
        if at != bytes.len() {
            return Err(WeightsError::Trailing {
                extra: bytes.len() - at,
            });
        }
        Ok(model)
    }
}
