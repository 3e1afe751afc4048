//! The f32 kernels: the same layers as [`super::int8`] on the blob's f32 weights. Each output is
//! `bias + Σ w · x` summed in tap order (OIHW), then ReLU where the layer has one.

use super::arch::LayerShape;
use super::int8::le_f32;
use super::patch;

/// One layer's f32 parameters, borrowed from a validated blob.
#[derive(Clone, Copy, Debug)]
pub(crate) struct FloatLayer<'a> {
    pub weights: &'a [u8],
    pub bias: &'a [u8],
}

/// `Σ p · w`, in order, with the weights stored as little-endian f32 bytes.
fn dot(patch: &[f32], weights: &[u8]) -> f32 {
    patch
        .iter()
        .zip(weights.chunks_exact(4))
        .map(|(&p, w)| p * le_f32(w))
        .sum()
}

fn activate(shape: &LayerShape, value: f32) -> f32 {
    if shape.relu {
        value.max(0.0)
    } else {
        value
    }
}

/// A convolution (with ReLU if the layer has one). `scratch` holds at least `shape.taps()` values.
pub(crate) fn conv(
    shape: &LayerShape,
    layer: &FloatLayer<'_>,
    input: &[f32],
    scratch: &mut [f32],
    output: &mut [f32],
) {
    let taps = shape.taps();
    let plane_out = shape.out_h * shape.out_w;
    let patch = scratch.get_mut(..taps).unwrap_or_default();
    for oy in 0..shape.out_h {
        for ox in 0..shape.out_w {
            patch::fill(shape, input, oy, ox, patch, 0.0f32, |x: f32| x);
            let position = oy * shape.out_w + ox;
            let outputs = output.iter_mut().skip(position).step_by(plane_out);
            let bias = layer.bias.chunks_exact(4).map(le_f32);
            for ((out, w), b) in outputs.zip(layer.weights.chunks_exact(4 * taps)).zip(bias) {
                *out = activate(shape, b + dot(patch, w));
            }
        }
    }
}

/// A dense layer (with ReLU if the layer has one).
pub(crate) fn dense(shape: &LayerShape, layer: &FloatLayer<'_>, input: &[f32], output: &mut [f32]) {
    let input = input.get(..shape.in_channels).unwrap_or_default();
    let rows = layer.weights.chunks_exact(4 * shape.in_channels);
    let bias = layer.bias.chunks_exact(4).map(le_f32);
    for ((out, w), b) in output.iter_mut().zip(rows).zip(bias) {
        *out = activate(shape, b + dot(input, w));
    }
}
