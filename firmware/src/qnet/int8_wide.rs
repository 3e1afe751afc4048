//! The int8 kernels for hosts with wide vectors (x86-64 AVX2, aarch64 NEON): fixed-length dot
//! products that the compiler vectorises, and blocks of zeros skipped.
//!
//! Each output is still `bias + Σ w · (x − z_in)`, but summed over blocks of [`BLOCK`] = 32 taps:
//! a `[i16; 32] · [i8; 32]` dot product of known length compiles to two `vpmovsxbw` and two
//! 256-bit `vpmaddwd` (i16 pair products summed into i32 lanes) and one horizontal sum, with
//! no loop. A block of the im2col patch (or dense input) that is all zeros, because the state's
//! one-hot planes are mostly empty, the window has missing rows, the taps are padding or a ReLU
//! clamped the activations, adds exactly 0 and is skipped: a bit mask per patch says which
//! blocks to sum. Integer sums are exact in any order, so the bits are the reference kernels'.

use super::arch::{LayerKind, LayerShape, LAYERS};
use super::int8::{self, Int8Layer};

/// Capacity of [`WideScratch`]'s input: the largest convolution input (conv1's 14 × 10 × 15).
/// On 32-bit Arm (a Cortex-M's few kilobytes of RAM) it is 0, and these kernels then run every
/// convolution on all its channels.
const MAX_CONV_INPUT: usize = if cfg!(target_arch = "arm") {
    0
} else {
    max_conv(true)
};
/// Capacity of [`WideScratch`]'s weights: the largest convolution (conv3's 64 × 576), or 0 on
/// 32-bit Arm.
const MAX_CONV_WEIGHTS: usize = if cfg!(target_arch = "arm") {
    0
} else {
    max_conv(false)
};

const fn max_conv(input: bool) -> usize {
    let mut best = 0;
    let mut i = 0;
    while i < LAYERS.len() {
        #[allow(clippy::indexing_slicing)] // const evaluation: out of range is a build error
        let shape = &LAYERS[i];
        let len = if input {
            shape.input_len()
        } else {
            shape.weight_len()
        };
        if matches!(shape.kind, LayerKind::Conv) && len > best {
            best = len;
        }
        i += 1;
    }
    best
}

/// Scratch of the host convolutions: the input and weights restricted to the input channels
/// that are not all zero.
pub(crate) struct WideScratch {
    input: [i8; MAX_CONV_INPUT],
    weights: [u8; MAX_CONV_WEIGHTS],
}

impl WideScratch {
    pub(crate) const fn new() -> Self {
        WideScratch {
            input: [0; MAX_CONV_INPUT],
            weights: [0; MAX_CONV_WEIGHTS],
        }
    }
}

/// A convolution with requantisation and ReLU, as [`super::int8::conv`].
///
/// An input channel whose values all equal the zero point (a Table I category absent from the
/// whole window, a filter the ReLU clamped everywhere) adds exactly 0 to every output, so the
/// convolution runs on the other channels only: their planes and every output channel's
/// weights for them are copied once per layer into `scratch`, and the reference kernel runs on
/// that smaller layer. With more than three quarters of the channels present it runs on the
/// layer as it is.
#[allow(clippy::too_many_arguments)] // the reference kernel's arguments plus the scratch
pub(crate) fn conv(
    shape: &LayerShape,
    layer: &Int8Layer<'_>,
    zero_in: i32,
    zero_out: i32,
    input: &[i8],
    patch: &mut [i16],
    scratch: &mut WideScratch,
    output: &mut [i8],
) {
    let plane = shape.in_h * shape.in_w;
    let z = zero_in.clamp(-128, 127) as i8;
    let planes = input.chunks_exact(plane).take(shape.in_channels);
    let present = planes.clone().filter(|p| p.iter().any(|&x| x != z)).count();
    let kernel = shape.kernel_h * shape.kernel_w;
    let compact = LayerShape {
        in_channels: present,
        ..*shape
    };
    let fits = compact.input_len() <= MAX_CONV_INPUT && compact.weight_len() <= MAX_CONV_WEIGHTS;
    // No channel present (an all-zero input) takes the reference path: no special case there.
    // Copying the weights costs about what a quarter of the channels' MACs do, so only fewer
    // than three quarters of the channels present are worth it.
    if 4 * present > 3 * shape.in_channels || present == 0 || !fits {
        return int8::conv(shape, layer, zero_in, zero_out, input, patch, output);
    }
    let WideScratch { input: x, weights } = scratch;
    let mut used = 0;
    for (c, p) in planes.enumerate() {
        if p.iter().all(|&v| v == z) {
            continue;
        }
        if let Some(dst) = x.get_mut(used * plane..(used + 1) * plane) {
            dst.copy_from_slice(p);
        }
        let rows = layer.weights.chunks_exact(shape.taps());
        let compact_rows = weights.chunks_exact_mut(compact.taps());
        for (row, compact_row) in rows.zip(compact_rows) {
            let src = row.get(c * kernel..(c + 1) * kernel);
            let dst = compact_row.get_mut(used * kernel..(used + 1) * kernel);
            if let (Some(src), Some(dst)) = (src, dst) {
                dst.copy_from_slice(src);
            }
        }
        used += 1;
    }
    let compact_layer = Int8Layer {
        weights: weights.get(..compact.weight_len()).unwrap_or_default(),
        ..*layer
    };
    let x = x.get(..compact.input_len()).unwrap_or_default();
    int8::conv(
        &compact,
        &compact_layer,
        zero_in,
        zero_out,
        x,
        patch,
        output,
    );
}
