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

use super::arch::{LayerShape, LAYERS, MAX_TAPS};
use super::int8::{centre, le_i32, Int8Layer};
use super::patch;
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

/// A convolution with requantisation and ReLU, as [`super::int8::conv`].
pub(crate) fn conv(
    shape: &LayerShape,
    layer: &Int8Layer<'_>,
    zero_in: i32,
    zero_out: i32,
    input: &[i8],
    scratch: &mut [i16],
    output: &mut [i8],
) {
    let taps = shape.taps();
    let plane_out = shape.out_h * shape.out_w;
    let patch = scratch.get_mut(..taps).unwrap_or_default();
    // The loader keeps zero points in −128..=127, so `x − z` fits an i16.
    let z = zero_in.clamp(-128, 127) as i16;
    for oy in 0..shape.out_h {
        for ox in 0..shape.out_w {
            patch::fill(shape, input, oy, ox, patch, 0i16, |x: i8| i16::from(x) - z);
            let mask = nonzero_blocks(patch);
            let position = oy * shape.out_w + ox;
            let outputs = output.iter_mut().skip(position).step_by(plane_out);
            let channels = outputs
                .zip(layer.weights.chunks_exact(taps))
                .zip(layer.requant());
            for ((out, w), rq) in channels {
                let acc = rq.bias.wrapping_add(dot_masked(patch, mask, w));
                *out = requantize_relu(acc, rq.multiplier, rq.shift, zero_out);
            }
        }
    }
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
