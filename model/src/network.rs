//! The paper's Q-network in f32 on the host: weights per layer in the firmware's layouts (OIHW
//! for convolutions, `[out][in]` for dense layers) and a plain reference forward pass.

use civs_firmware::config::INPUT_LEN;
use civs_firmware::qnet::arch::{LayerKind, LayerShape, LAYERS, LAYER_COUNT};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// One layer's f32 parameters.
#[derive(Clone, Debug, PartialEq)]
pub struct FloatLayer {
    /// Weights, `out_channels × taps`, OIHW / `[out][in]`.
    pub weights: Vec<f32>,
    /// Biases, one per output channel.
    pub bias: Vec<f32>,
}

/// The Q-network in f32: one [`FloatLayer`] per entry of [`LAYERS`].
#[derive(Clone, Debug, PartialEq)]
pub struct FloatModel {
    /// The layers in order conv1, conv2, conv3, fc1, fc2.
    pub layers: Vec<FloatLayer>,
}

/// The output of every layer of one forward pass, after its ReLU (the last: the Q-values).
pub type Trace = [Vec<f32>; LAYER_COUNT];

impl FloatModel {
    /// Seeded random weights, He-style (Kaiming uniform): weights uniform in ±√(6 / fan_in) so
    /// their variance is 2 / fan_in; biases uniform in ±1/√fan_in (PyTorch's default), so that
    /// the bias path is exercised. For tests and bring-up only — never for results.
    pub fn random(seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let layers = LAYERS
            .iter()
            .map(|shape| {
                let fan_in = shape.taps() as f32;
                let w_bound = (6.0 / fan_in).sqrt();
                let b_bound = 1.0 / fan_in.sqrt();
                FloatLayer {
                    weights: (0..shape.weight_len())
                        .map(|_| rng.gen_range(-w_bound..w_bound))
                        .collect(),
                    bias: (0..shape.out_channels)
                        .map(|_| rng.gen_range(-b_bound..b_bound))
                        .collect(),
                }
            })
            .collect();
        FloatModel { layers }
    }

    /// `[Q(Transmit), Q(Discard)]` for one input state.
    ///
    /// # Panics
    /// If a layer's parameter count differs from the architecture (a model from
    /// [`FloatModel::random`] or accepted by [`crate::quantize()`] never does).
    pub fn forward(&self, input: &[f32; INPUT_LEN]) -> [f32; 2] {
        let trace = self.forward_trace(input);
        let q = &trace[LAYER_COUNT - 1];
        [q[0], q[1]]
    }

    /// Every layer's output for one input state (panics as [`FloatModel::forward`]).
    pub fn forward_trace(&self, input: &[f32; INPUT_LEN]) -> Trace {
        let mut current: Vec<f32> = input.to_vec();
        let mut outputs: Vec<Vec<f32>> = Vec::with_capacity(LAYER_COUNT);
        for (shape, layer) in LAYERS.iter().zip(&self.layers) {
            let mut out = match shape.kind {
                LayerKind::Conv => conv(shape, layer, &current),
                LayerKind::Dense => dense(shape, layer, &current),
            };
            if shape.relu {
                out.iter_mut().for_each(|v| *v = v.max(0.0));
            }
            outputs.push(out.clone());
            current = out;
        }
        outputs
            .try_into()
            .unwrap_or_else(|_| unreachable!("one output per layer"))
    }
}

/// A direct convolution: for each output, the bias plus every tap that falls inside the input.
fn conv(shape: &LayerShape, layer: &FloatLayer, input: &[f32]) -> Vec<f32> {
    let mut out = vec![0.0; shape.output_len()];
    let (kh, kw, s, p) = (
        shape.kernel_h,
        shape.kernel_w,
        shape.stride,
        shape.pad as isize,
    );
    for o in 0..shape.out_channels {
        for oy in 0..shape.out_h {
            for ox in 0..shape.out_w {
                let mut acc = layer.bias[o];
                for c in 0..shape.in_channels {
                    for ky in 0..kh {
                        let iy = (oy * s + ky) as isize - p;
                        if iy < 0 || iy >= shape.in_h as isize {
                            continue;
                        }
                        for kx in 0..kw {
                            let ix = (ox * s + kx) as isize - p;
                            if ix < 0 || ix >= shape.in_w as isize {
                                continue;
                            }
                            let w =
                                layer.weights[((o * shape.in_channels + c) * kh + ky) * kw + kx];
                            let x =
                                input[(c * shape.in_h + iy as usize) * shape.in_w + ix as usize];
                            acc += w * x;
                        }
                    }
                }
                out[(o * shape.out_h + oy) * shape.out_w + ox] = acc;
            }
        }
    }
    out
}

/// A dense layer: `bias + W · x` with `W` stored `[out][in]`.
fn dense(shape: &LayerShape, layer: &FloatLayer, input: &[f32]) -> Vec<f32> {
    layer
        .weights
        .chunks_exact(shape.in_channels)
        .zip(&layer.bias)
        .map(|(row, b)| b + row.iter().zip(input).map(|(w, x)| w * x).sum::<f32>())
        .collect()
}
