//! Both firmware forward paths against a plain reference written here (naive nested loops with an
//! explicitly zero-padded input), on seeded random weights.

use civs_firmware::config::INPUT_LEN;
use civs_firmware::qnet::arch::{LayerKind, LayerShape, LAYERS};
use civs_firmware::qnet::{Arena, NoFloatWeights, Plan};
use civs_model::state::random_states;
use civs_model::{quantize, FloatModel};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Convolution by the textbook: copy the input into a zero-padded buffer, then slide the kernel.
fn reference_conv(shape: &LayerShape, w: &[f32], b: &[f32], x: &[f32]) -> Vec<f32> {
    let (c_in, h, wd, p) = (shape.in_channels, shape.in_h, shape.in_w, shape.pad);
    let (ph, pw) = (h + 2 * p, wd + 2 * p);
    let mut padded = vec![0.0f32; c_in * ph * pw];
    for c in 0..c_in {
        for y in 0..h {
            for xx in 0..wd {
                padded[(c * ph + y + p) * pw + xx + p] = x[(c * h + y) * wd + xx];
            }
        }
    }
    let (kh, kw, s) = (shape.kernel_h, shape.kernel_w, shape.stride);
    let mut out = vec![0.0f32; shape.output_len()];
    for o in 0..shape.out_channels {
        for oy in 0..shape.out_h {
            for ox in 0..shape.out_w {
                let mut acc = f64::from(b[o]);
                for c in 0..c_in {
                    for ky in 0..kh {
                        for kx in 0..kw {
                            let wv = w[((o * c_in + c) * kh + ky) * kw + kx];
                            let xv = padded[(c * ph + oy * s + ky) * pw + ox * s + kx];
                            acc += f64::from(wv) * f64::from(xv);
                        }
                    }
                }
                out[(o * shape.out_h + oy) * shape.out_w + ox] = acc as f32;
            }
        }
    }
    out
}

fn reference_dense(shape: &LayerShape, w: &[f32], b: &[f32], x: &[f32]) -> Vec<f32> {
    (0..shape.out_channels)
        .map(|o| {
            let mut acc = f64::from(b[o]);
            for i in 0..shape.in_channels {
                acc += f64::from(w[o * shape.in_channels + i]) * f64::from(x[i]);
            }
            acc as f32
        })
        .collect()
}

/// The whole network by the reference layers, ReLU after every layer but the last.
fn reference_forward(model: &FloatModel, input: &[f32; INPUT_LEN]) -> [f32; 2] {
    let mut x = input.to_vec();
    for (shape, layer) in LAYERS.iter().zip(&model.layers) {
        x = match shape.kind {
            LayerKind::Conv => reference_conv(shape, &layer.weights, &layer.bias, &x),
            LayerKind::Dense => reference_dense(shape, &layer.weights, &layer.bias, &x),
        };
        if shape.relu {
            x.iter_mut().for_each(|v| *v = v.max(0.0));
        }
    }
    [x[0], x[1]]
}

const STATES: usize = 200;

struct Fixture {
    model: FloatModel,
    blob: Vec<u8>,
    states: Vec<[f32; INPUT_LEN]>,
}

fn fixture(seed: u64) -> Fixture {
    let model = FloatModel::random(seed);
    let mut rng = ChaCha8Rng::seed_from_u64(seed + 1000);
    let calibration = random_states(&mut rng, 64);
    let states = random_states(&mut rng, STATES);
    let blob = quantize(&model, &calibration)
        .unwrap()
        .to_blob(true)
        .unwrap();
    Fixture {
        model,
        blob,
        states,
    }
}

fn relative_error(a: [f32; 2], b: [f32; 2]) -> f32 {
    let scale = b[0].abs().max(b[1].abs()).max(1e-3);
    (a[0] - b[0]).abs().max((a[1] - b[1]).abs()) / scale
}

#[test]
fn reference_layers_agree_on_a_hand_example() {
    // A 1-channel 3 × 3 input, one 2 × 2 kernel of ones, stride 1, pad 1: each output is the sum
    // of the input values under the kernel; the corner (0, 0) sees only x[0][0] = 1.
    let shape = LayerShape {
        name: "t",
        kind: LayerKind::Conv,
        in_channels: 1,
        in_h: 3,
        in_w: 3,
        out_channels: 1,
        out_h: 4,
        out_w: 4,
        kernel_h: 2,
        kernel_w: 2,
        stride: 1,
        pad: 1,
        relu: false,
    };
    let x: Vec<f32> = (1..=9).map(|v| v as f32).collect();
    let out = reference_conv(&shape, &[1.0; 4], &[0.5], &x);
    assert_eq!(out[0], 1.5); // 1 + bias
    assert_eq!(out[5], 12.5); // 1 + 2 + 4 + 5
    assert_eq!(out[15], 9.5); // 9
}

#[test]
fn float_model_matches_reference() {
    let f = fixture(11);
    for state in f.states.iter().take(20) {
        let err = relative_error(f.model.forward(state), reference_forward(&f.model, state));
        assert!(err < 1e-4, "relative error {err}");
    }
}

#[test]
fn f32_path_matches_reference_to_rounding() {
    let f = fixture(12);
    let plan = Plan::from_blob(&f.blob).unwrap();
    let mut arena = Arena::new();
    let mut worst = 0.0f32;
    for state in f.states.iter().take(50) {
        let q = plan.forward_f32(state, &mut arena).unwrap();
        worst = worst.max(relative_error(q, reference_forward(&f.model, state)));
    }
    println!("f32 path vs reference: worst relative error {worst:e} over 50 states");
    assert!(worst < 1e-4, "worst relative error {worst}");
}

#[test]
fn int8_path_tracks_f32_path() {
    // Tolerance: |Q_int8 − Q_f32| ≤ 3 % of the Q range seen over the states; same argmax on at
    // least 95 % of the 200 states (argmax flips happen only where the two Q-values nearly tie).
    let mut summary = Vec::new();
    for seed in [21, 22, 23] {
        let f = fixture(seed);
        let plan = Plan::from_blob(&f.blob).unwrap();
        let mut arena = Arena::new();
        let results: Vec<([f32; 2], [f32; 2])> = f
            .states
            .iter()
            .map(|s| {
                (
                    plan.forward_i8(s, &mut arena).q,
                    plan.forward_f32(s, &mut arena).unwrap(),
                )
            })
            .collect();
        let (lo, hi) = results
            .iter()
            .flat_map(|(_, f)| f.iter())
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &v| {
                (lo.min(v), hi.max(v))
            });
        let range = hi - lo;
        let worst = results
            .iter()
            .map(|(i, f)| (i[0] - f[0]).abs().max((i[1] - f[1]).abs()))
            .fold(0.0f32, f32::max);
        let argmax = |q: &[f32; 2]| usize::from(q[1] > q[0]);
        let agree = results
            .iter()
            .filter(|(i, f)| argmax(i) == argmax(f))
            .count();
        summary.push((seed, worst / range, agree));
        println!(
            "seed {seed}: Q range {range:.4}, worst |int8 - f32| {worst:.5} ({:.2} % of range), \
             same argmax on {agree}/{STATES}",
            100.0 * worst / range
        );
        assert!(
            worst <= 0.03 * range,
            "seed {seed}: worst error {worst} vs range {range}"
        );
        assert!(
            agree * 100 >= 95 * STATES,
            "seed {seed}: argmax agrees on {agree}/{STATES}"
        );
    }
    assert_eq!(summary.len(), 3);
}

#[test]
fn int8_raw_accumulators_dequantise_to_q() {
    // raw · s_in(fc2) · s_w(fc2) = q, and one common fc2 weight scale makes raw and q pick the
    // same action.
    let f = fixture(31);
    let plan = Plan::from_blob(&f.blob).unwrap();
    let mut arena = Arena::new();
    for state in f.states.iter().take(20) {
        let out = plan.forward_i8(state, &mut arena);
        let ratio0 = out.q[0] / out.raw[0] as f32;
        let ratio1 = out.q[1] / out.raw[1] as f32;
        assert!(
            (ratio0 - ratio1).abs() <= 1e-6 * ratio0.abs(),
            "{ratio0} vs {ratio1}"
        );
        assert_eq!(out.raw[0] > out.raw[1], out.q[0] > out.q[1]);
    }
}

#[test]
fn int8_path_is_deterministic_and_arena_independent() {
    let f = fixture(41);
    let plan = Plan::from_blob(&f.blob).unwrap();
    let mut a = Arena::new();
    let mut b = Arena::new();
    let first: Vec<_> = f
        .states
        .iter()
        .take(10)
        .map(|s| plan.forward_i8(s, &mut a))
        .collect();
    // `b` first runs other states, so stale scratch would show.
    for s in f.states.iter().skip(10).take(5) {
        plan.forward_i8(s, &mut b);
    }
    let second: Vec<_> = f
        .states
        .iter()
        .take(10)
        .map(|s| plan.forward_i8(s, &mut b))
        .collect();
    assert_eq!(first, second);
}

#[test]
fn f32_path_refused_without_float_section() {
    let f = fixture(51);
    let q = quantize(&f.model, &f.states[..8]).unwrap();
    let blob = q.to_blob(false).unwrap();
    let plan = Plan::from_blob(&blob).unwrap();
    assert!(!plan.has_float());
    let mut arena = Arena::new();
    assert_eq!(
        plan.forward_f32(&f.states[0], &mut arena),
        Err(NoFloatWeights)
    );
    // The int8 section is the same as in the blob with floats: the same int8 Q-values.
    let with_float = q.to_blob(true).unwrap();
    let plan_f = Plan::from_blob(&with_float).unwrap();
    assert_eq!(
        plan.forward_i8(&f.states[0], &mut arena),
        plan_f.forward_i8(&f.states[0], &mut arena)
    );
}
