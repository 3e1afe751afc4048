//! The firmware's int8 path against an integer reference written here: naive loops over an input
//! explicitly padded with the zero point, the documented rounding (`acc · M / 2^n`, half away from
//! zero) written out with i128, on the quantised model's own integers. They must agree bit for bit.

use civs_firmware::config::INPUT_LEN;
use civs_firmware::qnet::arch::{LayerKind, LayerShape, LAYERS};
use civs_firmware::qnet::{Arena, Plan};
use civs_model::quantize::QuantizedLayer;
use civs_model::state::random_states;
use civs_model::{quantize, FloatModel};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// `round(acc · m / 2^n)`, ties away from zero, by exact rational arithmetic in i128.
fn reference_rescale(acc: i32, m: i32, n: i32) -> i128 {
    let num = i128::from(acc) * i128::from(m);
    let den = 1i128 << n;
    // |num| / den rounded half up, then the sign back.
    let q = (2 * num.abs() + den) / (2 * den);
    if num < 0 {
        -q
    } else {
        q
    }
}

/// int32 accumulators of one layer: `bias + Σ w · (x − z)` with the input padded by `z`.
fn reference_accumulators(shape: &LayerShape, q: &QuantizedLayer, x: &[i32], z: i32) -> Vec<i32> {
    match shape.kind {
        LayerKind::Dense => (0..shape.out_channels)
            .map(|o| {
                let row = &q.weights[o * shape.in_channels..(o + 1) * shape.in_channels];
                q.bias[o]
                    + row
                        .iter()
                        .zip(x)
                        .map(|(&w, &v)| i32::from(w) * (v - z))
                        .sum::<i32>()
            })
            .collect(),
        LayerKind::Conv => {
            let (c_in, h, w, p) = (shape.in_channels, shape.in_h, shape.in_w, shape.pad);
            let (ph, pw) = (h + 2 * p, w + 2 * p);
            let mut padded = vec![z; c_in * ph * pw];
            for c in 0..c_in {
                for y in 0..h {
                    for xx in 0..w {
                        padded[(c * ph + y + p) * pw + xx + p] = x[(c * h + y) * w + xx];
                    }
                }
            }
            let (kh, kw, s) = (shape.kernel_h, shape.kernel_w, shape.stride);
            let mut out = vec![0; shape.output_len()];
            for o in 0..shape.out_channels {
                for oy in 0..shape.out_h {
                    for ox in 0..shape.out_w {
                        let mut acc = q.bias[o];
                        for c in 0..c_in {
                            for ky in 0..kh {
                                for kx in 0..kw {
                                    let wv = q.weights[((o * c_in + c) * kh + ky) * kw + kx];
                                    let xv = padded[(c * ph + oy * s + ky) * pw + ox * s + kx];
                                    acc += i32::from(wv) * (xv - z);
                                }
                            }
                        }
                        out[(o * shape.out_h + oy) * shape.out_w + ox] = acc;
                    }
                }
            }
            out
        }
    }
}

fn reference_int8(model: &civs_model::QuantizedModel, input: &[f32; INPUT_LEN]) -> [i32; 2] {
    let a0 = model.activations[0];
    // Input quantisation: round(x / s) half away from zero, plus the zero point, clamped.
    let mut x: Vec<i32> = input
        .iter()
        .map(|&v| ((v / a0.scale).round() as i32 + a0.zero_point).clamp(-128, 127))
        .collect();
    for (l, (shape, q)) in LAYERS.iter().zip(&model.layers).enumerate() {
        let acc = reference_accumulators(shape, q, &x, model.activations[l].zero_point);
        if l + 1 == LAYERS.len() {
            return [acc[0], acc[1]];
        }
        let z_out = model.activations[l + 1].zero_point;
        let plane = shape.out_h * shape.out_w;
        x = acc
            .iter()
            .enumerate()
            .map(|(i, &a)| {
                let o = i / plane;
                let v = reference_rescale(a, q.multiplier[o], q.shift[o]) + i128::from(z_out);
                v.clamp(i128::from(z_out), 127) as i32
            })
            .collect();
    }
    unreachable!("the last layer returns")
}

#[test]
fn reference_rescale_by_hand() {
    // 7 · 3 / 4 = 5.25 → 5; 10 · 1 / 4 = 2.5 → 3; −10 / 4 → −3; 2^30 · 2^−31 is 0.5: 3 → 1.5 → 2.
    assert_eq!(reference_rescale(7, 3, 2), 5);
    assert_eq!(reference_rescale(10, 1, 2), 3);
    assert_eq!(reference_rescale(-10, 1, 2), -3);
    assert_eq!(reference_rescale(3, 1 << 30, 31), 2);
}

#[test]
fn int8_path_equals_the_integer_reference_bit_for_bit() {
    for seed in [61, 62] {
        let model = FloatModel::random(seed);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let calibration = random_states(&mut rng, 32);
        let states = random_states(&mut rng, 25);
        let quantised = quantize(&model, &calibration).unwrap();
        let blob = quantised.to_blob(false).unwrap();
        let plan = Plan::from_blob(&blob).unwrap();
        let mut arena = Arena::new();
        for (i, state) in states.iter().enumerate() {
            let raw = plan.forward_i8(state, &mut arena).raw;
            assert_eq!(
                raw,
                reference_int8(&quantised, state),
                "seed {seed} state {i}"
            );
        }
    }
}
