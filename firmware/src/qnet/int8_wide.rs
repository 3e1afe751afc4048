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

use super::arch::{LayerKind, LayerShape, LAYERS, MAX_TAPS};
use super::int8::{self, centre, le_i32, Int8Layer};
use super::requant::requantize_relu;

/// Taps of one block.
pub(crate) const BLOCK: usize = 32;

/// Which blocks of a patch are not all zero, bit `k` for taps `32k .. 32k + 32`.
type BlockMask = u32;

// Every layer's taps are whole blocks, and a mask has a bit for each.
const _: () = {
    let mut i = 0;
    while i < LAYERS.len() {
        #[allow(clippy::indexing_slicing)] // const evaluation: out of range is a build error
        let taps = LAYERS[i].taps();
        assert!(taps % BLOCK == 0);
        i += 1;
    }
    assert!(MAX_TAPS / BLOCK <= BlockMask::BITS as usize);
};

/// `Σ p · w` over one block.
fn dot_block(patch: &[i16; BLOCK], weights: &[u8; BLOCK]) -> i32 {
    patch
        .iter()
        .zip(weights)
        .map(|(&p, &w)| i32::from(p) * i32::from(w as i8))
        .sum()
}

/// The blocks of `values` that hold a nonzero value.
fn nonzero_blocks(values: &[i16]) -> BlockMask {
    values
        .chunks_exact(BLOCK)
        .enumerate()
        .fold(0, |mask, (k, block)| {
            let any = block.iter().fold(0i16, |a, &v| a | v) != 0;
            mask | (BlockMask::from(any) << k)
        })
}

/// `Σ p · w` over the blocks set in `mask`.
fn dot_masked(patch: &[i16], mask: BlockMask, weights: &[u8]) -> i32 {
    let mut rest = mask;
    let mut sum = 0i32;
    while rest != 0 {
        let k = rest.trailing_zeros() as usize;
        rest &= rest - 1;
        let start = k * BLOCK;
        let p = patch.get(start..start + BLOCK).and_then(|s| s.try_into().ok());
        let w = weights.get(start..start + BLOCK).and_then(|s| s.try_into().ok());
        if let (Some(p), Some(w)) = (p, w) {
            sum = sum.wrapping_add(dot_block(p, w));
        }
    }
    sum
}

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
/// that smaller layer. With every channel present it runs on the layer as it is.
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
    // No channel present (an all-zero input) also takes the reference path: it needs no
    // special case there.
    if present == shape.in_channels || present == 0 || !fits {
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
    int8::conv(&compact, &compact_layer, zero_in, zero_out, x, patch, output);
}

/// A dense layer with requantisation and ReLU, as [`super::int8::dense`].
pub(crate) fn dense(
    shape: &LayerShape,
    layer: &Int8Layer<'_>,
    zero_in: i32,
    zero_out: i32,
    input: &[i8],
    scratch: &mut [i16],
    output: &mut [i8],
) {
    let centred = centre(shape, zero_in, input, scratch);
    let mask = nonzero_blocks(centred);
    let rows = layer.weights.chunks_exact(shape.in_channels);
    for ((out, w), rq) in output.iter_mut().zip(rows).zip(layer.requant()) {
        let acc = rq.bias.wrapping_add(dot_masked(centred, mask, w));
        *out = requantize_relu(acc, rq.multiplier, rq.shift, zero_out);
    }
}

/// The last dense layer's int32 accumulators, as [`super::int8::dense_accumulators`].
pub(crate) fn dense_accumulators<const N: usize>(
    shape: &LayerShape,
    layer: &Int8Layer<'_>,
    zero_in: i32,
    input: &[i8],
    scratch: &mut [i16],
) -> [i32; N] {
    let centred = centre(shape, zero_in, input, scratch);
    let mask = nonzero_blocks(centred);
    let mut out = [0i32; N];
    let rows = layer.weights.chunks_exact(shape.in_channels);
    let bias = layer.bias.chunks_exact(4).map(le_i32);
    for ((acc, w), b) in out.iter_mut().zip(rows).zip(bias) {
        *acc = b.wrapping_add(dot_masked(centred, mask, w));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn masks_mark_blocks_with_any_nonzero_value() {
        // 96 taps: block 0 zero, block 1 has one −1 at its last tap, block 2 one 5 at its first.
        let mut values = [0i16; 96];
        values[63] = -1;
        values[64] = 5;
        assert_eq!(nonzero_blocks(&values), 0b110);
        assert_eq!(nonzero_blocks(&[0; 64]), 0);
    }

    #[test]
    fn masked_dot_sums_only_the_marked_blocks() {
        // Patch all 2, weights all −3: each block adds 32 · −6 = −192.
        let patch = [2i16; 96];
        let weights = [(-3i8) as u8; 96];
        assert_eq!(dot_masked(&patch, 0b111, &weights), -576);
        assert_eq!(dot_masked(&patch, 0b101, &weights), -384);
        assert_eq!(dot_masked(&patch, 0, &weights), 0);
    }
}
