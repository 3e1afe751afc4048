//! The paper's Q-network: model blob, validated plan, int8 and f32 forward passes.
//!
//! - [`arch`]: the layers and the padding we chose, with the shapes they give;
//! - [`format`]: the blob layout (`FORMAT.md` beside this file), shared with `civs-model`'s writer;
//! - [`Plan::from_blob`] validates a blob once; a [`Plan`] is immutable afterwards and borrows
//!   the blob (no weight is copied);
//! - [`Plan::forward_i8`] / [`Plan::forward_f32`] read the input tensor (planes × time × cells,
//!   `index = (plane * WINDOW + t) * CELLS + cell`, values in [0, 1]) and use an [`Arena`] as
//!   scratch; the int8 path is pure integer arithmetic after the input quantisation, so the host
//!   and a Cortex-M4F give the same bits;
//! - [`PackedPlan`] (hosts): a plan with its weights prepared once for the host's scatter
//!   kernels, shared by any number of decisions; the same bits as [`Plan::forward_i8`].
//!
//! Because the loader refuses any blob whose architecture differs from [`arch::LAYERS`], every
//! loop bound of the forward passes is a compile-time constant and every section the kernels
//! read has been checked to have its exact length.

pub mod arch;
mod conv1_rows;
mod error;
mod float;
pub mod format;
mod int8;
mod int8_m4;
mod int8_wide;
mod loader;
mod packed;
mod patch;
pub mod requant;

use core::fmt;

use crate::config::INPUT_LEN;
use arch::{ACTIONS, CONV1, CONV2, CONV3, FC1, FC2, MAX_TAPS};
pub use error::{BlobError, QuantIssue};
use float::FloatLayer;
use int8::{le_f32, Int8Layer};
pub use packed::PackedPlan;

/// Quantisation of one activation tensor: `real = scale · (q − zero_point)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TensorQuant {
    /// Real value of one int8 step.
    pub scale: f32,
    /// The int8 value that stands for real 0.
    pub zero_point: i32,
}

/// Q-values from the int8 path: the last layer's int32 accumulators and their real values.
///
/// `raw[a]` has the scale `s_in(fc2) · s_w(fc2)`: the loader requires both fc2 channels to share
/// one weight scale, so comparing `raw` and comparing `q` pick the same action.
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

impl fmt::Display for NoFloatWeights {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "the model blob has no f32 section; export it with the float weights"
        )
    }
}

impl core::error::Error for NoFloatWeights {}

/// int8 ping-pong buffer A: the quantised input, conv2's and fc1's outputs.
const I8_A_LEN: usize = max(CONV1.input_len(), max(CONV2.output_len(), FC1.output_len()));
/// int8 ping-pong buffer B: conv1's and conv3's outputs.
const I8_B_LEN: usize = max(CONV1.output_len(), CONV3.output_len());
/// f32 buffer A: conv1's and conv3's outputs (conv1 reads the caller's input directly).
const F32_A_LEN: usize = max(CONV1.output_len(), CONV3.output_len());
/// f32 buffer B: conv2's and fc1's outputs.
const F32_B_LEN: usize = max(CONV2.output_len(), FC1.output_len());

const fn max(a: usize, b: usize) -> usize {
    if a > b {
        a
    } else {
        b
    }
}

/// Scratch memory of the forward passes, sized from the architecture: int8 and f32 ping-pong
/// activation buffers and one im2col patch for each path.
pub struct Arena {
    i8_a: [i8; I8_A_LEN],
    i8_b: [i8; I8_B_LEN],
    patch_i16: [i16; MAX_TAPS],
    packed: [i32; 2 * MAX_TAPS],
    padded: [i8; int8_m4::MAX_PADDED],
    wide: int8_wide::WideScratch,
    f32_a: [f32; F32_A_LEN],
    f32_b: [f32; F32_B_LEN],
    patch_f32: [f32; MAX_TAPS],
}

/// Size of an [`Arena`] in bytes: on 32-bit Arm 27 000 (int8 2100 + 1120, i16 patch 1792; for
/// [`Int8Kernel::PackedPairs`] the packed patches of four positions 7168 and the zero-padded
/// input 4704; f32 4480 + 2048, f32 patch 3584; padding); elsewhere 401 152, with the 374 152
/// bytes of [`Int8Kernel::Wide`]'s prepared weights (every requantised layer transposed, and
/// its requantisation parameters, and conv1's row sums) and the number of the plan they came from.
pub const ARENA_BYTES: usize = core::mem::size_of::<Arena>();

const _: () = assert!(
    ARENA_BYTES
        == if cfg!(target_arch = "arm") {
            27_000
        } else {
            401_152
        }
);

/// Which kernels compute the int8 forward pass. All give the same bits (integer sums are exact
/// in any order; `model/tests/forward_paths.rs` and the proptests check it); they differ in speed
/// per target.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Int8Kernel {
    /// One plain dot product per output: the oracle the others are tested against.
    Reference,
    /// Two MACs per 64-bit multiply-accumulate (`SMLAL`) on packed operands: the Cortex-M4F's
    /// kernels (`int8_m4.rs`).
    PackedPairs,
    /// Every layer scattered from its nonzero inputs on weights prepared into the arena (the
    /// kernels of [`PackedPlan`]): the host's kernels (`int8_wide.rs`, `packed.rs`). Where there
    /// are no 64-bit atomics to number plans with, the reference kernels.
    Wide,
}

impl Int8Kernel {
    /// The kernels [`Plan::forward_i8`] uses on this target: [`Int8Kernel::PackedPairs`] on
    /// 32-bit Arm (Cortex-M), [`Int8Kernel::Wide`] elsewhere.
    pub const NATIVE: Int8Kernel = if cfg!(target_arch = "arm") {
        Int8Kernel::PackedPairs
    } else {
        Int8Kernel::Wide
    };
}

impl Arena {
    /// A zeroed arena.
    pub const fn new() -> Self {
        Arena {
            i8_a: [0; I8_A_LEN],
            i8_b: [0; I8_B_LEN],
            patch_i16: [0; MAX_TAPS],
            packed: [0; 2 * MAX_TAPS],
            padded: [0; int8_m4::MAX_PADDED],
            wide: int8_wide::WideScratch::new(),
            f32_a: [0.0; F32_A_LEN],
            f32_b: [0.0; F32_B_LEN],
            patch_f32: [0.0; MAX_TAPS],
        }
    }
}

impl Default for Arena {
    fn default() -> Self {
        Self::new()
    }
}

/// The first `len` elements of a buffer; `len` is an architecture constant no larger than the
/// buffer (the `const` sizes above), so the fallback is never taken.
fn prefix<T>(buffer: &[T], len: usize) -> &[T] {
    buffer.get(..len).unwrap_or_default()
}

fn prefix_mut<T>(buffer: &mut [T], len: usize) -> &mut [T] {
    buffer.get_mut(..len).unwrap_or_default()
}

/// What the header of a validated blob says.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BlobHeader {
    /// Format version.
    pub version: u16,
    /// Flag bits ([`format::FLAG_FLOAT`]).
    pub flags: u16,
    /// Total length in bytes.
    pub len: usize,
    /// The stored (and verified) CRC-32.
    pub crc: u32,
    /// Quantisation of the input and of each requantised layer's output.
    pub activations: [TensorQuant; format::ACTIVATION_COUNT],
}

/// A validated, immutable execution plan borrowing the blob.
#[derive(Clone, Copy)]
pub struct Plan<'a> {
    header: BlobHeader,
    int8: [Int8Layer<'a>; arch::LAYER_COUNT],
    float: Option<[FloatLayer<'a>; arch::LAYER_COUNT]>,
    /// This validation's number (`int8_wide.rs`): an [`Arena`] keeps weights prepared for it.
    /// Only where there are 64-bit atomics (not on a Cortex-M4F).
    #[cfg(target_has_atomic = "64")]
    id: u64,
}

impl fmt::Debug for Plan<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Plan")
            .field("header", &self.header)
            .finish_non_exhaustive()
    }
}

impl<'a> Plan<'a> {
    /// Validate a blob (see `FORMAT.md` for the checks and their order).
    pub fn from_blob(blob: &'a [u8]) -> Result<Self, BlobError> {
        let loaded = loader::load(blob)?;
        Ok(Plan {
            header: BlobHeader {
                version: loaded.version,
                flags: loaded.flags,
                len: blob.len(),
                crc: loaded.crc,
                activations: loaded.activations,
            },
            int8: loaded.int8,
            float: loaded.float,
            #[cfg(target_has_atomic = "64")]
            id: int8_wide::next_plan_id(),
        })
    }

    /// Whether `other` reads the very same weights (the same blob in memory), so that both give
    /// the same results on every input.
    pub fn same_weights(&self, other: &Plan<'_>) -> bool {
        self.int8
            .iter()
            .zip(&other.int8)
            .all(|(a, b)| core::ptr::eq(a.weights, b.weights) && core::ptr::eq(a.bias, b.bias))
            && self.header == other.header
    }

    /// Whether the blob carries the f32 weights.
    pub fn has_float(&self) -> bool {
        self.float.is_some()
    }

    /// What the blob's header says.
    pub fn header(&self) -> &BlobHeader {
        &self.header
    }

    /// Weight scale of fc2's output channel `action` (the scale of `raw[action]` is this times
    /// the fc2 input scale).
    fn fc2_weight_scale(&self, action: usize) -> f32 {
        let [.., fc2] = &self.int8;
        fc2.weight_scale
            .chunks_exact(4)
            .nth(action)
            .map_or(0.0, le_f32)
    }

    /// The int8 forward pass: quantise the input, three convolutions and fc1 on int8
    /// activations, fc2's int32 accumulators dequantised into `q`. Runs the target's fastest
    /// kernels ([`Int8Kernel::NATIVE`]).
    pub fn forward_i8(&self, input: &[f32; INPUT_LEN], arena: &mut Arena) -> QValuesI8 {
        self.forward_i8_with(Int8Kernel::NATIVE, input, arena)
    }

    /// The int8 forward pass with the chosen kernels; every choice gives the same bits.
    pub fn forward_i8_with(
        &self,
        kernel: Int8Kernel,
        input: &[f32; INPUT_LEN],
        arena: &mut Arena,
    ) -> QValuesI8 {
        if kernel == Int8Kernel::Wide {
            if let Some(q) = arena.wide.forward_i8(self, input) {
                return q;
            }
        }
        let [a0, a1, a2, a3, a4] = self.header.activations;
        let [l1, l2, l3, l4, l5] = &self.int8;
        let Arena {
            i8_a,
            i8_b,
            patch_i16,
            packed,
            padded,
            ..
        } = arena;

        for (q, &x) in i8_a.iter_mut().zip(input.iter()) {
            *q = requant::quantize_input(x, a0.scale, a0.zero_point);
        }
        let (z0, z1, z2, z3, z4) = (
            a0.zero_point,
            a1.zero_point,
            a2.zero_point,
            a3.zero_point,
            a4.zero_point,
        );
        let conv = |shape: &arch::LayerShape,
                    layer: &Int8Layer<'_>,
                    (zero_in, zero_out): (i32, i32),
                    input: &[i8],
                    patch: &mut [i16],
                    scratch: (&mut [i8], &mut [i32]),
                    output: &mut [i8]| match kernel {
            // `Wide` comes here only where nothing can be prepared (no 64-bit atomics).
            Int8Kernel::Reference | Int8Kernel::Wide => {
                int8::conv(shape, layer, zero_in, zero_out, input, patch, output)
            }
            Int8Kernel::PackedPairs => {
                int8_m4::conv(shape, layer, zero_in, zero_out, input, scratch, output)
            }
        };
        let b1 = prefix_mut(i8_b, CONV1.output_len());
        conv(
            &CONV1,
            l1,
            (z0, z1),
            prefix(i8_a, CONV1.input_len()),
            patch_i16,
            (padded.as_mut_slice(), packed.as_mut_slice()),
            b1,
        );
        let a2_out = prefix_mut(i8_a, CONV2.output_len());
        conv(
            &CONV2,
            l2,
            (z1, z2),
            prefix(i8_b, CONV2.input_len()),
            patch_i16,
            (padded.as_mut_slice(), packed.as_mut_slice()),
            a2_out,
        );
        let b3 = prefix_mut(i8_b, CONV3.output_len());
        conv(
            &CONV3,
            l3,
            (z2, z3),
            prefix(i8_a, CONV3.input_len()),
            patch_i16,
            (padded.as_mut_slice(), packed.as_mut_slice()),
            b3,
        );
        let a4_out = prefix_mut(i8_a, FC1.output_len());
        let fc1_in = prefix(i8_b, FC1.input_len());
        match kernel {
            Int8Kernel::Reference => int8::dense(&FC1, l4, z3, z4, fc1_in, patch_i16, a4_out),
            Int8Kernel::PackedPairs => {
                int8_m4::dense::<{ FC1.in_channels }>(&FC1, l4, z3, z4, fc1_in, patch_i16, a4_out)
            }
            Int8Kernel::Wide => int8::dense(&FC1, l4, z3, z4, fc1_in, patch_i16, a4_out),
        }
        let fc2_in = prefix(i8_a, FC2.input_len());
        let raw: [i32; ACTIONS] = match kernel {
            Int8Kernel::Reference => int8::dense_accumulators(&FC2, l5, z4, fc2_in, patch_i16),
            Int8Kernel::PackedPairs => int8_m4::dense_accumulators::<{ FC2.in_channels }, ACTIONS>(
                &FC2, l5, z4, fc2_in, patch_i16,
            ),
            Int8Kernel::Wide => int8::dense_accumulators(&FC2, l5, z4, fc2_in, patch_i16),
        };

        let q = core::array::from_fn(|a| {
            let value = raw.get(a).copied().unwrap_or_default() as f32;
            value * (a4.scale * self.fc2_weight_scale(a))
        });
        QValuesI8 { raw, q }
    }

    /// The f32 forward pass on the blob's float section: `[Q(Transmit), Q(Discard)]`.
    pub fn forward_f32(
        &self,
        input: &[f32; INPUT_LEN],
        arena: &mut Arena,
    ) -> Result<[f32; 2], NoFloatWeights> {
        let [l1, l2, l3, l4, l5] = self.float.as_ref().ok_or(NoFloatWeights)?;
        let Arena {
            f32_a,
            f32_b,
            patch_f32,
            ..
        } = arena;
        float::conv(
            &CONV1,
            l1,
            input,
            patch_f32,
            prefix_mut(f32_a, CONV1.output_len()),
        );
        let b2 = prefix_mut(f32_b, CONV2.output_len());
        float::conv(&CONV2, l2, prefix(f32_a, CONV2.input_len()), patch_f32, b2);
        let a3 = prefix_mut(f32_a, CONV3.output_len());
        float::conv(&CONV3, l3, prefix(f32_b, CONV3.input_len()), patch_f32, a3);
        float::dense(
            &FC1,
            l4,
            prefix(f32_a, FC1.input_len()),
            prefix_mut(f32_b, FC1.output_len()),
        );
        let mut q = [0.0f32; ACTIONS];
        float::dense(&FC2, l5, prefix(f32_b, FC2.input_len()), &mut q);
        Ok(q)
    }
}
