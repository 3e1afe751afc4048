//! The int8 convolutions for hosts with wide vectors (x86-64 AVX2): conv1 as a sparse scatter
//! over the nonzero taps of each patch, the other layers by the reference kernels (whose
//! contiguous `i16 × i8` dot products the compiler vectorises into `vpmovsxbw` + `vpmaddwd`).
//!
//! A state's 13 one-hot category planes hold one 1 per cell and tick between them, and missing
//! ticks are all zero, so most of conv1's im2col patch is `x − z = 0`: a zero tap adds exactly 0
//! to every output channel. For a patch with few nonzero taps, each nonzero tap `t` adds
//! `p_t · w[·][t]` to all output channels at once, from conv1's weights transposed to
//! `[tap][channel]` (16-bit, so `p · w`, at most 255 · 128 in magnitude, is an exact 16-bit
//! product the compiler vectorises as `vpmullw`, widened and summed in i32). Integer sums are
//! exact in any order, so the bits are the reference kernels'.
//!
//! The transposed weights live in the arena ([`WideScratch`]) with a copy of the weights they
//! came from, compared byte for byte on every pass, so they are rebuilt when the arena meets
//! another plan and can never be stale.

use super::arch::{LayerShape, CONV1, MAX_TAPS};
use super::int8::{self, Int8Layer};
use super::patch;
use super::requant::requantize_relu;

/// Output channels of the layers the scatter path takes (conv1's 32).
const SCATTER_CHANNELS: usize = CONV1.out_channels;

/// Capacity of [`WideScratch`]: conv1's weights. On 32-bit Arm (a Cortex-M's few kilobytes of
/// RAM) it is 0, and every convolution takes the reference path.
const SCATTER_WEIGHTS: usize = if cfg!(target_arch = "arm") {
    0
} else {
    CONV1.weight_len()
};

/// Scratch of the host convolutions: conv1's weights transposed to `[tap][channel]` as i16, and
/// the bytes they were built from.
pub(crate) struct WideScratch {
    source: [u8; SCATTER_WEIGHTS],
    transposed: [i16; SCATTER_WEIGHTS],
    built: bool,
}

impl WideScratch {
    pub(crate) const fn new() -> Self {
        WideScratch {
            source: [0; SCATTER_WEIGHTS],
            transposed: [0; SCATTER_WEIGHTS],
            built: false,
        }
    }

    /// The transposed weights of `layer` (`taps` rows of [`SCATTER_CHANNELS`]), rebuilt unless
    /// they were built from exactly these bytes.
    fn transposed(&mut self, layer: &Int8Layer<'_>, taps: usize) -> &[[i16; SCATTER_CHANNELS]] {
        let weights = layer.weights;
        if !(self.built && self.source.as_slice() == weights) {
            self.source.copy_from_slice(weights);
            let (rows, _) = self.transposed.as_chunks_mut::<SCATTER_CHANNELS>();
            for (channel, w) in weights.chunks_exact(taps).enumerate() {
                for (row, &w) in rows.iter_mut().zip(w) {
                    if let Some(slot) = row.get_mut(channel) {
                        *slot = i16::from(w as i8);
                    }
                }
            }
            self.built = true;
        }
        self.transposed.as_chunks::<SCATTER_CHANNELS>().0
    }
}

/// A convolution with requantisation and ReLU, as [`super::int8::conv`].
///
/// A layer of [`SCATTER_CHANNELS`] output channels whose weights fit the scratch (conv1) goes
/// position by position: a patch with fewer nonzero taps than a quarter of its taps is
/// scattered, the others take the reference dot products.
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
    let taps = shape.taps();
    let scatter = shape.out_channels == SCATTER_CHANNELS
        && layer.weights.len() == SCATTER_WEIGHTS
        && SCATTER_WEIGHTS == SCATTER_CHANNELS * taps;
    if !scatter {
        return int8::conv(shape, layer, zero_in, zero_out, input, patch, output);
    }
    let transposed = scratch.transposed(layer, taps);
    // Indices of the nonzero taps of one patch (taps ≤ 896 fit a u16).
    let mut list = [0u16; MAX_TAPS];
    let plane_out = shape.out_h * shape.out_w;
    let patch = patch.get_mut(..taps).unwrap_or_default();
    // The loader keeps zero points in −128..=127, so `x − z` fits an i16.
    let z = zero_in.clamp(-128, 127) as i16;
    for oy in 0..shape.out_h {
        for ox in 0..shape.out_w {
            patch::fill(shape, input, oy, ox, patch, 0i16, |x: i8| i16::from(x) - z);
            let position = oy * shape.out_w + ox;
            // The nonzero taps' indices, gathered without a branch per tap.
            let mut nonzero = 0;
            for (t, &p) in patch.iter().enumerate() {
                if let Some(slot) = list.get_mut(nonzero) {
                    *slot = t as u16;
                }
                nonzero += usize::from(p != 0);
            }
            let mut acc = [0i32; SCATTER_CHANNELS];
            if 4 * nonzero < taps {
                for &t in list.iter().take(nonzero) {
                    let t = usize::from(t);
                    let (Some(&p), Some(row)) = (patch.get(t), transposed.get(t)) else {
                        continue;
                    };
                    // |p · w| ≤ 255 · 128 < 2^15: the 16-bit product is exact.
                    for (a, &w) in acc.iter_mut().zip(row) {
                        *a = a.wrapping_add(i32::from(p.wrapping_mul(w)));
                    }
                }
            } else {
                let rows = layer.weights.chunks_exact(taps);
                for (a, w) in acc.iter_mut().zip(rows) {
                    *a = int8::dot(patch, w);
                }
            }
            let outputs = output.iter_mut().skip(position).step_by(plane_out);
            for ((out, a), rq) in outputs.zip(acc).zip(layer.requant()) {
                let acc = rq.bias.wrapping_add(a);
                *out = requantize_relu(acc, rq.multiplier, rq.shift, zero_out);
            }
        }
    }
}
