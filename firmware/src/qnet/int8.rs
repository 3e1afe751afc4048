//! The reference int8 kernels: convolution and dense layers on int8 activations with int32
//! accumulators, one plain dot product per output. [`super::int8_m4`] and [`super::int8_wide`]
//! compute the same integers faster; these stay as the oracle they are tested against.
//!
//! One output value is `acc = bias + Σ w · (x − z_in)` over the taps inside the input (padded taps
//! stand for the input zero point, so the im2col patch holds 0 there and they add nothing), then
//! requantised by
//! [`requantize_relu`]. Integer sums are exact, so the order of the taps cannot change a bit.

use super::arch::LayerShape;
use super::patch;
use super::requant::requantize_relu;

/// One layer's int8 parameters, borrowed from a validated blob.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Int8Layer<'a> {
    pub weights: &'a [u8],
    pub bias: &'a [u8],
    pub weight_scale: &'a [u8],
    pub multiplier: &'a [u8],
    pub shift: &'a [u8],
}

/// One output channel's integer parameters.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Requant {
    pub bias: i32,
    pub multiplier: i32,
    pub shift: u32,
}

pub(crate) fn le_i32(bytes: &[u8]) -> i32 {
    i32::from_le_bytes(bytes.try_into().unwrap_or_default())
}

pub(crate) fn le_f32(bytes: &[u8]) -> f32 {
    f32::from_le_bytes(bytes.try_into().unwrap_or_default())
}

impl<'a> Int8Layer<'a> {
    pub(crate) fn requant(&self) -> impl Iterator<Item = Requant> + 'a {
        let bias = self.bias.chunks_exact(4).map(le_i32);
        let multiplier = self.multiplier.chunks_exact(4).map(le_i32);
        let shift = self.shift.chunks_exact(4).map(le_i32);
        bias.zip(multiplier)
            .zip(shift)
            .map(|((bias, multiplier), shift)| Requant {
                bias,
                multiplier,
                // The loader keeps shifts in 0..=62.
                shift: shift.clamp(0, 62) as u32,
            })
    }
}

/// `Σ p · w` of an im2col patch (`x − z_in`, |·| ≤ 255) and int8 weights stored as bytes.
/// At most 896 taps of at most 255 · 128 keep the sum below 2^25.
pub(crate) fn dot(patch: &[i16], weights: &[u8]) -> i32 {
    patch
        .iter()
        .zip(weights)
        .map(|(&p, &w)| i32::from(p) * i32::from(w as i8))
        .sum()
}

/// A convolution with requantisation and ReLU. `patch` holds at least `shape.taps()` values.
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
            let position = oy * shape.out_w + ox;
            let outputs = output.iter_mut().skip(position).step_by(plane_out);
            let channels = outputs
                .zip(layer.weights.chunks_exact(taps))
                .zip(layer.requant());
            for ((out, w), rq) in channels {
                let acc = rq.bias + dot(patch, w);
                *out = requantize_relu(acc, rq.multiplier, rq.shift, zero_out);
            }
        }
    }
}

/// Fill the first `shape.in_channels` values of `scratch` with `x − z_in` and return them.
pub(crate) fn centre<'s>(
    shape: &LayerShape,
    zero_in: i32,
    input: &[i8],
    scratch: &'s mut [i16],
) -> &'s [i16] {
    let z = zero_in.clamp(-128, 127) as i16;
    let centred = scratch.get_mut(..shape.in_channels).unwrap_or_default();
    for (p, &x) in centred.iter_mut().zip(input) {
        *p = i16::from(x) - z;
    }
    centred
}

/// A dense layer with requantisation and ReLU.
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
    let rows = layer.weights.chunks_exact(shape.in_channels);
    for ((out, w), rq) in output.iter_mut().zip(rows).zip(layer.requant()) {
        let acc = rq.bias + dot(centred, w);
        *out = requantize_relu(acc, rq.multiplier, rq.shift, zero_out);
    }
}

/// The last dense layer: its int32 accumulators, not requantised.
pub(crate) fn dense_accumulators<const N: usize>(
    shape: &LayerShape,
    layer: &Int8Layer<'_>,
    zero_in: i32,
    input: &[i8],
    scratch: &mut [i16],
) -> [i32; N] {
    let centred = centre(shape, zero_in, input, scratch);
    let mut out = [0i32; N];
    let rows = layer.weights.chunks_exact(shape.in_channels);
    let bias = layer.bias.chunks_exact(4).map(le_i32);
    for ((acc, w), b) in out.iter_mut().zip(rows).zip(bias) {
        *acc = b + dot(centred, w);
    }
    out
}
