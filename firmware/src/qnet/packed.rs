//! The host's int8 forward pass on weights prepared once: [`PackedPlan`].
//!
//! A [`Plan`] borrows the blob's weights as they are stored, OIHW bytes; a `PackedPlan` is built
//! from a plan once (the layering is blob → validated `Plan` → prepared `PackedPlan`, each
//! immutable) and holds every requantised layer's weights transposed to `[input tap][output
//! channel]` with its requantisation parameters decoded, so that any number of decisions share
//! one copy (293 kB, within a host core's L2 cache) instead of each building its own.
//!
//! The pass goes from the **nonzero** centred inputs `p = x − z_in` of each layer, kept as a
//! list of [`Tap`]s: a state's 13 one-hot category planes hold one 1 per cell and tick between
//! them (about 150 of the 2,100 inputs are nonzero in recorded states), and a ReLU output at its
//! zero point is exactly 0 (about 87 % of conv1's, conv2's and conv3's outputs). An input `p` at
//! `(c, y, x)` adds `p · w[·][c][ky][kx]` to all output channels of every output position whose
//! kernel covers it (`ky = y + pad − oy·stride`); one row of the transposed weights holds those
//! channels contiguously, which the compiler vectorises. A dense layer is a convolution with one
//! position. Requantising a layer's outputs writes the next layer's list directly.
//!
//! Integer sums are exact in any order, so the accumulators, and everything after them, are the
//! reference kernels' bit for bit (`model/tests/int8_kernels.rs`, and `cargo xtask qemu` for the
//! Cortex-M4F's own pass). 293 kB is far beyond a Cortex-M4F's RAM: the firmware's decisions use
//! [`Plan::forward_i8`]; a `PackedPlan` is for hosts (the simulator's decisions).

use super::arch::{LayerShape, ACTIONS, CONV1, CONV2, CONV3, FC1, FC2};
use super::int8::{le_i32, Int8Layer};
use super::requant::quantize_input;
use super::{Plan, QValuesI8, TensorQuant};
use crate::config::INPUT_LEN;

/// One nonzero centred input of a layer: channel, row and column (for a dense layer the input
/// index, 0, 0) and `p = x − z_in` (|p| ≤ 255, never 0 in a list).
#[derive(Clone, Copy, Debug, Default)]
struct Tap {
    c: u16,
    y: u8,
    x: u8,
    p: i16,
}

/// One requantised layer prepared for the scatter. `rows[t][o]` is the weight of input tap `t`
/// (OIHW order within a filter: `(c · kernel_h + ky) · kernel_w + kx`) for output channel `o`;
/// `POS` is the number of output positions (`out_h · out_w`).
struct Scatter<const TAPS: usize, const OUT: usize, const POS: usize> {
    rows: [[i8; OUT]; TAPS],
    bias: [i32; OUT],
    /// The loader refuses a multiplier ≤ 0 and a shift outside 0..=62.
    multiplier: [u64; OUT],
    shift: [u32; OUT],
}

impl<const TAPS: usize, const OUT: usize, const POS: usize> Scatter<TAPS, OUT, POS> {
    /// Transpose `layer`'s weights (validated by the loader to be `OUT × TAPS` bytes).
    fn new(layer: &Int8Layer<'_>) -> Self {
        let mut rows = [[0i8; OUT]; TAPS];
        for (o, filter) in layer.weights.chunks_exact(TAPS).enumerate() {
            for (row, &w) in rows.iter_mut().zip(filter) {
                if let Some(slot) = row.get_mut(o) {
                    *slot = w as i8;
                }
            }
        }
        let (mut bias, mut multiplier, mut shift) = ([0; OUT], [0; OUT], [0; OUT]);
        for (o, rq) in layer.requant().enumerate().take(OUT) {
            if let (Some(b), Some(m), Some(s)) =
                (bias.get_mut(o), multiplier.get_mut(o), shift.get_mut(o))
            {
                *b = rq.bias;
                *m = rq.multiplier.max(0) as u64;
                *s = rq.shift;
            }
        }
        Scatter {
            rows,
            bias,
            multiplier,
            shift,
        }
    }

    /// The layer's int32 accumulators (without bias) at every output position, `[pos][o]`,
    /// from the nonzero inputs `taps`.
    fn accumulate(&self, shape: &LayerShape, taps: &[Tap]) -> [[i32; OUT]; POS] {
        let mut acc = [[0i32; OUT]; POS];
        for tap in taps {
            let (c, y, x, p) = (
                usize::from(tap.c),
                usize::from(tap.y),
                usize::from(tap.x),
                i32::from(tap.p),
            );
            let (oy0, oy1) = covering(y, shape.pad, shape.stride, shape.kernel_h, shape.out_h);
            let (ox0, ox1) = covering(x, shape.pad, shape.stride, shape.kernel_w, shape.out_w);
            for oy in oy0..oy1 {
                // oy ≥ oy0 keeps y + pad − oy·stride in 0..kernel_h.
                let ky = y + shape.pad - oy * shape.stride;
                let rows = self.rows.get((c * shape.kernel_h + ky) * shape.kernel_w..);
                let sums = acc.get_mut(oy * shape.out_w..);
                let (Some(rows), Some(sums)) = (rows, sums) else {
                    continue;
                };
                for ox in ox0..ox1 {
                    let kx = x + shape.pad - ox * shape.stride;
                    let (Some(row), Some(sum)) = (rows.get(kx), sums.get_mut(ox)) else {
                        continue;
                    };
                    for (a, &w) in sum.iter_mut().zip(row) {
                        *a = a.wrapping_add(p * i32::from(w));
                    }
                }
            }
        }
        acc
    }

    /// Requantise `acc` with ReLU (as [`super::requant::requantize_relu`]) and list the outputs
    /// that are not the zero point, as `p = out − zero_out`, into `next`; returns how many.
    ///
    /// With `a = bias + acc` and `m > 0`: for `a ≤ 0` the rescaled value is ≤ 0 and ReLU gives
    /// the zero point; for `a > 0` it is `(a·m + 2^(n−1)) >> n` (an exact u64, below 2^62),
    /// clamped to `127 − zero_out`. Taking `max(a, 0)` computes both without a branch.
    fn requantize(
        &self,
        shape: &LayerShape,
        acc: &[[i32; OUT]; POS],
        zero_out: i32,
        next: &mut [Tap],
    ) -> usize {
        // The loader keeps zero points in −128..=127.
        let top = (127 - zero_out.clamp(-128, 127)) as u64;
        let mut count = 0;
        for (pos, sums) in acc.iter().enumerate() {
            let (y, x) = ((pos / shape.out_w) as u8, (pos % shape.out_w) as u8);
            let channels = sums
                .iter()
                .zip(&self.bias)
                .zip(self.multiplier.iter().zip(&self.shift));
            for (o, ((&a, &b), (&m, &n))) in channels.enumerate() {
                let a = a.wrapping_add(b).max(0) as u64;
                let half = (1u64 << n) >> 1;
                let v = ((a * m + half) >> n).min(top);
                let tap = Tap {
                    c: o as u16,
                    y,
                    x,
                    p: v as i16,
                };
                if let Some(slot) = next.get_mut(count) {
                    *slot = tap;
                }
                count += usize::from(v != 0);
            }
        }
        count
    }
}

/// A [`Plan`] with its weights prepared for the host's scatter kernels (see the module docs).
/// It keeps the plan it was built from, so it can never run weights of another blob.
pub struct PackedPlan<'a> {
    plan: Plan<'a>,
    conv1: Scatter<{ CONV1.taps() }, { CONV1.out_channels }, { CONV1.out_h * CONV1.out_w }>,
    conv2: Scatter<{ CONV2.taps() }, { CONV2.out_channels }, { CONV2.out_h * CONV2.out_w }>,
    conv3: Scatter<{ CONV3.taps() }, { CONV3.out_channels }, { CONV3.out_h * CONV3.out_w }>,
    fc1: Scatter<{ FC1.taps() }, { FC1.out_channels }, 1>,
}

impl<'a> PackedPlan<'a> {
    /// Prepare `plan`'s weights. 293 kB by value: a host puts it in a `Box` or an `Arc`.
    pub fn new(plan: Plan<'a>) -> Self {
        let [l1, l2, l3, l4, _] = &plan.int8;
        PackedPlan {
            conv1: Scatter::new(l1),
            conv2: Scatter::new(l2),
            conv3: Scatter::new(l3),
            fc1: Scatter::new(l4),
            plan,
        }
    }

    /// The plan these weights were prepared from.
    pub fn plan(&self) -> &Plan<'a> {
        &self.plan
    }

    /// The int8 forward pass: the same bits as [`Plan::forward_i8`], no arena (about 32 kB of
    /// stack).
    pub fn forward_i8(&self, input: &[f32; INPUT_LEN]) -> QValuesI8 {
        let plan = &self.plan;
        let [a0, a1, a2, a3, a4] = plan.header.activations;
        let z = |a: TensorQuant| a.zero_point;

        let mut taps = [Tap::default(); INPUT_LEN];
        let n = input_taps(input, a0, &mut taps);
        let acc = self
            .conv1
            .accumulate(&CONV1, taps.get(..n).unwrap_or_default());
        let mut taps1 = [Tap::default(); CONV1.output_len()];
        let n = self.conv1.requantize(&CONV1, &acc, z(a1), &mut taps1);

        let acc = self
            .conv2
            .accumulate(&CONV2, taps1.get(..n).unwrap_or_default());
        let mut taps2 = [Tap::default(); CONV2.output_len()];
        let n = self.conv2.requantize(&CONV2, &acc, z(a2), &mut taps2);

        let acc = self
            .conv3
            .accumulate(&CONV3, taps2.get(..n).unwrap_or_default());
        let mut taps3 = [Tap::default(); CONV3.output_len()];
        let n = self.conv3.requantize(&CONV3, &acc, z(a3), &mut taps3);
        // fc1 reads conv3's output flattened C, H, W: input index c · (H · W) + y · W + x.
        let positions = CONV3.out_h * CONV3.out_w;
        for tap in taps3.iter_mut().take(n) {
            let index = usize::from(tap.c) * positions
                + usize::from(tap.y) * CONV3.out_w
                + usize::from(tap.x);
            *tap = Tap {
                c: index as u16,
                y: 0,
                x: 0,
                p: tap.p,
            };
        }

        let acc = self
            .fc1
            .accumulate(&FC1, taps3.get(..n).unwrap_or_default());
        let mut taps4 = [Tap::default(); FC1.output_len()];
        let n = self.fc1.requantize(&FC1, &acc, z(a4), &mut taps4);

        // fc2: two accumulators, not requantised, from the blob's `[out][in]` weights.
        let [.., l5] = &plan.int8;
        let raw: [i32; ACTIONS] = core::array::from_fn(|a| {
            let bias = l5.bias.get(4 * a..4 * a + 4).map_or(0, le_i32);
            let row = l5.weights.get(a * FC2.in_channels..).unwrap_or_default();
            taps4.iter().take(n).fold(bias, |acc, tap| {
                let w = row
                    .get(usize::from(tap.c))
                    .map_or(0, |&w| i32::from(w as i8));
                acc.wrapping_add(i32::from(tap.p) * w)
            })
        });
        let q = core::array::from_fn(|a| {
            let value = raw.get(a).copied().unwrap_or_default() as f32;
            value * (a4.scale * plan.fc2_weight_scale(a))
        });
        QValuesI8 { raw, q }
    }
}

/// The nonzero centred inputs of the state tensor (`[plane][tick][cell]`) quantised by `quant`,
/// into `taps`; returns how many. 0.0 (and NaN) quantise to the zero point (`p = 0`), so only the
/// other values are quantised, each as [`super::requant::quantize_input`] does.
fn input_taps(input: &[f32; INPUT_LEN], quant: TensorQuant, taps: &mut [Tap]) -> usize {
    let shape = &CONV1;
    let z = quant.zero_point.clamp(-128, 127);
    let one = quantize_input(1.0, quant.scale, quant.zero_point);
    let mut count = 0;
    for (r, row) in input.chunks_exact(shape.in_w).enumerate() {
        // Rows of the tensor (one plane, one tick) that are all zero, skipped whole.
        if row.iter().fold(0, |any, v| any | (v.to_bits() << 1)) == 0 {
            continue;
        }
        let (c, y) = ((r / shape.in_h) as u16, (r % shape.in_h) as u8);
        for (x, &v) in row.iter().enumerate() {
            let bits = v.to_bits() << 1;
            let q = if bits == 0 {
                z
            } else if v == 1.0 {
                i32::from(one)
            } else {
                i32::from(quantize_input(v, quant.scale, quant.zero_point))
            };
            let p = q - z;
            if let Some(slot) = taps.get_mut(count) {
                *slot = Tap {
                    c,
                    y,
                    x: x as u8,
                    p: p as i16,
                };
            }
            count += usize::from(p != 0);
        }
    }
    count
}

/// The output positions `lo..hi` along one axis whose kernel covers input index `i`: tap
/// `k = i + pad − o·stride` must lie in `0..kernel`.
fn covering(i: usize, pad: usize, stride: usize, kernel: usize, out: usize) -> (usize, usize) {
    let reach = i + pad;
    let lo = (reach + 1).saturating_sub(kernel).div_ceil(stride);
    let hi = (reach / stride + 1).min(out);
    (lo, hi)
}
