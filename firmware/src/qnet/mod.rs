//! The paper's Q-network: model blob, validated plan, int8 and f32 forward passes.
//!
//! CONTRACT (kept by the `policy` module and the Cortex-M image; the bodies are being written):
//! - [`Plan::from_blob`] validates a blob once; a [`Plan`] is immutable afterwards.
//! - [`Plan::forward_i8`] / [`Plan::forward_f32`] read the input tensor (planes × time × cells,
//!   `index = (plane * WINDOW + t) * CELLS + cell`, values in [0, 1]) and write into an [`Arena`].

use crate::config::INPUT_LEN;

/// Why a model blob was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum BlobError {
    /// Placeholder until the loader lands.
    Unimplemented,
}

/// Q-values from the int8 path: the last layer's int32 accumulators and their real values.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct QValuesI8 {
    /// `[Q(Transmit), Q(Discard)]` as int32 accumulators (bias scale).
    pub raw: [i32; 2],
    /// The same, dequantised.
    pub q: [f32; 2],
}

/// The f32 path needs the blob's optional float section.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct NoFloatWeights;

/// Scratch memory of the forward passes, sized from the architecture.
pub struct Arena {
    _private: (),
}

impl Arena {
    /// A zeroed arena.
    pub const fn new() -> Self {
        Arena { _private: () }
    }
}

impl Default for Arena {
    fn default() -> Self {
        Self::new()
    }
}

/// A validated, immutable execution plan borrowing the blob.
#[derive(Clone, Copy, Debug)]
pub struct Plan<'a> {
    _blob: &'a [u8],
}

impl<'a> Plan<'a> {
    /// Validate a blob.
    pub fn from_blob(blob: &'a [u8]) -> Result<Self, BlobError> {
        let _ = blob;
        Err(BlobError::Unimplemented)
    }

    /// Whether the blob carries the f32 weights.
    pub fn has_float(&self) -> bool {
        false
    }

    /// The int8 forward pass.
    pub fn forward_i8(&self, input: &[f32; INPUT_LEN], arena: &mut Arena) -> QValuesI8 {
        let _ = (input, arena);
        QValuesI8 { raw: [0, 0], q: [0.0, 0.0] }
    }

    /// The f32 forward pass.
    pub fn forward_f32(
        &self,
        input: &[f32; INPUT_LEN],
        arena: &mut Arena,
    ) -> Result<[f32; 2], NoFloatWeights> {
        let _ = (input, arena);
        Err(NoFloatWeights)
    }
}
