//! The host's int8 forward pass on weights prepared once: [`Prepared`], shared by any number of
//! decisions in a [`PackedPlan`], or kept in a host [`super::Arena`] by [`Plan::forward_i8`]
//! ([`super::Int8Kernel::Wide`]).
//!
//! A [`Plan`] borrows the blob's weights as they are stored, OIHW bytes; a [`Prepared`] holds
//! every requantised layer's weights transposed to `[input tap][output channel]` with its
//! requantisation parameters decoded (293 kB, within a host core's L2 cache).
//!
//! The pass goes from the **nonzero** centred inputs `p = x − z_in` of each layer, kept as a
//! list of [`Tap`]s: a state's 13 one-hot category planes hold one 1 per cell and tick between
//! them (about 150 of the 2,100 inputs are nonzero in recorded states), and a ReLU output at its
//! zero point is exactly 0 (about 87 % of conv1's, conv2's and conv3's outputs). An input `p` at
//! `(c, y, x)` adds `p · w[·][c][ky][kx]` to all output channels of every output position whose
//! kernel covers it (`ky = y + pad − oy·stride`); one row of the transposed weights holds those
//! channels contiguously, which the compiler vectorises (16-bit products: `|p · w| ≤ 255 · 128`
//! is exact in an i16, widened and summed in i32). A dense layer is a convolution with one
//! position. Requantising a layer's outputs writes the next layer's list directly.
//!
//! conv1's inputs take few distinct values (a category is `q(1) − z`, the load plane one of four
//! levels), so conv1 sums the *weights* of the inputs of each value in i16 lanes (adds only, no
//! multiply; flushed to i32 every 256 inputs, so no lane can overflow) and multiplies each sum by
//! its value once: `Σ p·w = v · Σ w` when every `p` is `v`.
//!
//! Integer sums are exact in any order, so the accumulators, and everything after them, are the
//! reference kernels' bit for bit (`model/tests/int8_kernels.rs`, and `cargo xtask qemu` for the
//! Cortex-M4F's own pass). 293 kB is far beyond a Cortex-M4F's RAM: there, [`Plan::forward_i8`]
//! runs [`super::Int8Kernel::PackedPairs`].

use super::arch::{LayerShape, ACTIONS, CONV1, CONV2, CONV3, FC1, FC2};
use super::conv1_rows::Conv1Rows;
use super::int8::{le_i32, Int8Layer};
use super::requant::quantize_input;
use super::{Plan, QValuesI8, TensorQuant};
use crate::config::INPUT_LEN;
use crate::window::StateWindow;

/// One nonzero centred input of a layer: channel, row and column (for a dense layer the input
/// index, 0, 0) and `p = x − z_in` (|p| ≤ 255, never 0 in a list).
#[derive(Clone, Copy, Debug, Default)]
struct Tap {
    c: u16,
    y: u8,
    x: u8,
    p: i16,
}

/// Output channels tested together: a group's outputs above the zero point are found as the
/// bits of one mask (at most 32).
const GROUP: usize = 16;

/// Inputs of one value summed in i16 lanes before they are flushed: each input adds at most one
/// weight (|w| ≤ 128) to a lane, and `256 · 128 = 2^15` fits (−2^15 is an i16, and 256 · 127 <
/// 2^15).
const FLUSH: usize = 256;

/// At most this many distinct input values take conv1's sum-of-weights path.
const VALUES: usize = 4;

/// One requantised layer prepared for the scatter. `rows[t][o]` is the weight of input tap `t`
/// (OIHW order within a filter: `(c · kernel_h + ky) · kernel_w + kx`) for output channel `o`;
/// `POS` is the number of output positions (`out_h · out_w`).
struct Scatter<const TAPS: usize, const OUT: usize, const POS: usize> {
    rows: [[i8; OUT]; TAPS],
    bias: [i32; OUT],
    /// The loader refuses a multiplier ≤ 0 (taken as 0 here) and a shift outside 0..=62.
    multiplier: [u32; OUT],
    shift: [u64; OUT],
    /// `2^(shift − 1)` (0 for a shift of 0): the rounding term.
    half: [u64; OUT],
    /// The smallest `a = bias + acc` that requantises above the zero point (at least 1;
    /// `i32::MAX` if none does): a filter, every output it passes is requantised exactly.
    first: [i32; OUT],
}

impl<const TAPS: usize, const OUT: usize, const POS: usize> Scatter<TAPS, OUT, POS> {
    const fn new() -> Self {
        Scatter {
            rows: [[0; OUT]; TAPS],
            bias: [0; OUT],
            multiplier: [0; OUT],
            shift: [0; OUT],
            half: [0; OUT],
            first: [i32::MAX; OUT],
        }
    }

    /// Transpose `layer`'s weights (validated by the loader to be `OUT × TAPS` bytes) in place.
    fn fill(&mut self, layer: &Int8Layer<'_>) {
        for (o, filter) in layer.weights.chunks_exact(TAPS).enumerate() {
            for (row, &w) in self.rows.iter_mut().zip(filter) {
                if let Some(slot) = row.get_mut(o) {
                    *slot = w as i8;
                }
            }
        }
        for (o, rq) in layer.requant().enumerate().take(OUT) {
            let slots = (
                self.bias.get_mut(o),
                self.multiplier.get_mut(o),
                self.shift.get_mut(o),
                self.half.get_mut(o),
                self.first.get_mut(o),
            );
            if let (Some(b), Some(m), Some(s), Some(h), Some(f)) = slots {
                // The loader keeps shifts in 0..=62 (`requant()` clamps them there).
                let n = u64::from(rq.shift.min(62));
                *b = rq.bias;
                *m = rq.multiplier.max(0) as u32;
                *s = n;
                *h = (1u64 << n) >> 1;
                // (a·m + h) >> n ≥ 1 ⇔ a·m ≥ 2^n − h ⇔ a ≥ ⌈(2^n − h) / m⌉.
                let need = (1u64 << n) - *h;
                *f = match u64::from(*m) {
                    0 => i32::MAX,
                    m => need.div_ceil(m).clamp(1, i32::MAX as u64) as i32,
                };
            }
        }
    }

    /// Call `add(row, sums)` for every output position covered by `tap`, with `row` its weights
    /// for all output channels and `sums` that position's accumulators.
    #[inline(always)]
    fn scatter<A>(
        &self,
        shape: &LayerShape,
        tap: &Tap,
        acc: &mut [[A; OUT]; POS],
        add: impl Fn(&[i8; OUT], &mut [A; OUT]),
    ) {
        let (c, y, x) = (usize::from(tap.c), usize::from(tap.y), usize::from(tap.x));
        let (oy0, oy1) = shape.covering_rows(y);
        let (ox0, ox1) = shape.covering_cols(x);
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
                if let (Some(row), Some(sum)) = (rows.get(kx), sums.get_mut(ox)) {
                    add(row, sum);
                }
            }
        }
    }

    /// [`Scatter::scatter`] for two inputs at the same position (`a.y == b.y`, `a.x == b.x`),
    /// which cover the same outputs: `add(row_a, row_b, sums)` once per output position, so the
    /// accumulators are read and written once for both.
    #[inline(always)]
    fn scatter_pair<A>(
        &self,
        shape: &LayerShape,
        a: &Tap,
        b: &Tap,
        acc: &mut [[A; OUT]; POS],
        add: impl Fn(&[i8; OUT], &[i8; OUT], &mut [A; OUT]),
    ) {
        let (y, x) = (usize::from(a.y), usize::from(a.x));
        let (ca, cb) = (usize::from(a.c), usize::from(b.c));
        let (oy0, oy1) = shape.covering_rows(y);
        let (ox0, ox1) = shape.covering_cols(x);
        for oy in oy0..oy1 {
            let ky = y + shape.pad - oy * shape.stride;
            let rows_a = self.rows.get((ca * shape.kernel_h + ky) * shape.kernel_w..);
            let rows_b = self.rows.get((cb * shape.kernel_h + ky) * shape.kernel_w..);
            let sums = acc.get_mut(oy * shape.out_w..);
            let (Some(rows_a), Some(rows_b), Some(sums)) = (rows_a, rows_b, sums) else {
                continue;
            };
            for ox in ox0..ox1 {
                let kx = x + shape.pad - ox * shape.stride;
                if let (Some(ra), Some(rb), Some(sum)) =
                    (rows_a.get(kx), rows_b.get(kx), sums.get_mut(ox))
                {
                    add(ra, rb, sum);
                }
            }
        }
    }

    /// The layer's int32 accumulators (without bias) at every output position, `[pos][o]`,
    /// from the nonzero inputs `taps`, into `acc` (zeroed first). Two consecutive inputs at one
    /// position (the lists are position-major) are scattered together, so each accumulator is
    /// loaded and stored once for both; wrapping integer sums are the same in any order. (Four
    /// at a time, written generically over the group's size, was 10 % slower here.)
    #[inline(always)]
    fn accumulate(&self, shape: &LayerShape, taps: &[Tap], acc: &mut [[i32; OUT]; POS]) {
        *acc = [[0; OUT]; POS];
        // |p · w| ≤ 255 · 128 < 2^15: the 16-bit products are exact.
        let mut rest = taps;
        loop {
            match rest {
                [a, b, tail @ ..] if a.y == b.y && a.x == b.x => {
                    let (pa, pb) = (a.p, b.p);
                    self.scatter_pair(shape, a, b, acc, |ra, rb, sum| {
                        for ((s, &wa), &wb) in sum.iter_mut().zip(ra).zip(rb) {
                            let both = i32::from(pa.wrapping_mul(i16::from(wa)))
                                .wrapping_add(i32::from(pb.wrapping_mul(i16::from(wb))));
                            *s = s.wrapping_add(both);
                        }
                    });
                    rest = tail;
                }
                [a, tail @ ..] => {
                    let p = a.p;
                    self.scatter(shape, a, acc, |row, sum| {
                        for (s, &w) in sum.iter_mut().zip(row) {
                            *s = s.wrapping_add(i32::from(p.wrapping_mul(i16::from(w))));
                        }
                    });
                    rest = tail;
                }
                [] => break,
            }
        }
    }

    /// [`Scatter::accumulate`] for inputs that take at most [`VALUES`] distinct values: per
    /// value `v`, the weights of its inputs summed in i16 lanes (flushed every [`FLUSH`]
    /// inputs), times `v`. Otherwise the general scatter.
    #[inline(always)]
    fn accumulate_by_value(
        &self,
        shape: &LayerShape,
        taps: &[Tap],
        acc: &mut [[i32; OUT]; POS],
        sums: &mut [[i16; OUT]; POS],
    ) {
        let mut values = [0i16; VALUES];
        let mut distinct = 0;
        for tap in taps {
            if !values.iter().take(distinct).any(|&v| v == tap.p) {
                match values.get_mut(distinct) {
                    Some(slot) => *slot = tap.p,
                    None => return self.accumulate(shape, taps, acc),
                }
                distinct += 1;
            }
        }
        *acc = [[0; OUT]; POS];
        for &v in values.iter().take(distinct) {
            let mut pending = 0;
            *sums = [[0; OUT]; POS];
            for tap in taps.iter().filter(|t| t.p == v) {
                self.scatter(shape, tap, sums, |row, sum| {
                    for (s, &w) in sum.iter_mut().zip(row) {
                        *s = s.wrapping_add(i16::from(w));
                    }
                });
                pending += 1;
                if pending == FLUSH {
                    flush(acc, sums, v);
                    pending = 0;
                }
            }
            flush(acc, sums, v);
        }
    }

    /// Requantise `acc` with ReLU (as [`super::requant::requantize_relu`]) and list the outputs
    /// that are not the zero point, as `p = out − zero_out`, into `next`; returns how many.
    ///
    /// With `a = bias + acc` and `m > 0`: for `a ≤ 0` the rescaled value is ≤ 0 and ReLU gives
    /// the zero point; for `a > 0` it is `(a·m + 2^(n−1)) >> n` (an exact u64, below 2^62),
    /// clamped to `127 − zero_out`. Most outputs are the zero point (about 87 % in recorded
    /// states), so one vectorised comparison per output with the smallest `a` that is not
    /// ([`Scatter::first`]) gives each group of [`GROUP`] channels a mask, and only the outputs
    /// it passes are rescaled (and listed unless they still give the zero point).
    #[inline(always)]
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
            let groups = sums
                .chunks(GROUP)
                .zip(self.bias.chunks(GROUP).zip(self.first.chunks(GROUP)));
            for (g, (group, (bias, first))) in groups.enumerate() {
                let lanes = group.iter().zip(bias).zip(first).enumerate();
                let mut mask = lanes.fold(0u32, |mask, (k, ((&a, &b), &f))| {
                    mask | (u32::from(a.wrapping_add(b) >= f) << k)
                });
                while mask != 0 {
                    let k = mask.trailing_zeros() as usize;
                    mask &= mask - 1;
                    let o = g * GROUP + k;
                    let params = (
                        sums.get(o),
                        self.bias.get(o),
                        self.multiplier.get(o),
                        self.shift.get(o),
                        self.half.get(o),
                    );
                    let (Some(&a), Some(&b), Some(&m), Some(&n), Some(&half)) = params else {
                        continue;
                    };
                    let a = a.wrapping_add(b).max(0) as u32;
                    let v = ((u64::from(a) * u64::from(m) + half) >> n).min(top);
                    if v == 0 {
                        continue;
                    }
                    if let Some(slot) = next.get_mut(count) {
                        *slot = Tap {
                            c: o as u16,
                            y,
                            x,
                            p: v as i16,
                        };
                        count += 1;
                    }
                }
            }
        }
        count
    }
}

/// `acc += v · sums`, then `sums = 0`.
fn flush<const OUT: usize, const POS: usize>(
    acc: &mut [[i32; OUT]; POS],
    sums: &mut [[i16; OUT]; POS],
    v: i16,
) {
    let v = i32::from(v);
    for (a, s) in acc.iter_mut().zip(sums.iter_mut()) {
        for (a, s) in a.iter_mut().zip(s.iter_mut()) {
            *a = a.wrapping_add(v.wrapping_mul(i32::from(*s)));
            *s = 0;
        }
    }
}

/// Every requantised layer's weights prepared for the scatter kernels (see the module docs),
/// 306 kB. Built in place ([`Prepared::fill`]) so that no copy of it ever sits on a stack.
pub(crate) struct Prepared {
    conv1: Scatter<{ CONV1.taps() }, { CONV1.out_channels }, { CONV1.out_h * CONV1.out_w }>,
    conv2: Scatter<{ CONV2.taps() }, { CONV2.out_channels }, { CONV2.out_h * CONV2.out_w }>,
    conv3: Scatter<{ CONV3.taps() }, { CONV3.out_channels }, { CONV3.out_h * CONV3.out_w }>,
    fc1: Scatter<{ FC1.taps() }, { FC1.out_channels }, 1>,
    /// conv1 again, prepared for the state tensor's rows.
    rows1: Conv1Rows,
}

impl Prepared {
    /// All weights zero: [`Prepared::fill`] before use.
    pub(crate) const fn new() -> Self {
        Prepared {
            conv1: Scatter::new(),
            conv2: Scatter::new(),
            conv3: Scatter::new(),
            fc1: Scatter::new(),
            rows1: Conv1Rows::new(),
        }
    }

    /// Prepare `plan`'s weights in place.
    pub(crate) fn fill(&mut self, plan: &Plan<'_>) {
        let [l1, l2, l3, l4, _] = &plan.int8;
        self.conv1.fill(l1);
        self.rows1.fill(l1.weights);
        self.conv2.fill(l2);
        self.conv3.fill(l3);
        self.fc1.fill(l4);
    }

    /// The int8 forward pass of `plan`, whose weights these are: the same bits as the reference
    /// kernels. About 40 kB of stack.
    pub(crate) fn forward_i8(&self, plan: &Plan<'_>, input: &[f32; INPUT_LEN]) -> QValuesI8 {
        let a0 = plan.header.activations[0];
        let mut acc1 = [[0; CONV1.out_channels]; CONV1.out_h * CONV1.out_w];
        if self
            .rows1
            .accumulate(input, a0, &self.conv1.rows, &mut acc1)
            .is_none()
        {
            let mut taps = [Tap::default(); INPUT_LEN];
            let n = input_taps(input, a0, &mut taps);
            let mut sums1 = [[0; CONV1.out_channels]; CONV1.out_h * CONV1.out_w];
            self.conv1.accumulate_by_value(
                &CONV1,
                taps.get(..n).unwrap_or_default(),
                &mut acc1,
                &mut sums1,
            );
        }
        self.after_conv1(plan, &acc1)
    }

    /// [`Prepared::forward_i8`] on the tensor `window` writes, from its rows; `None` when `q(1)`
    /// quantises to the zero point (the row sums do not apply).
    pub(crate) fn forward_window(
        &self,
        plan: &Plan<'_>,
        window: &StateWindow,
    ) -> Option<QValuesI8> {
        let a0 = plan.header.activations[0];
        let mut acc1 = [[0; CONV1.out_channels]; CONV1.out_h * CONV1.out_w];
        self.rows1
            .accumulate_window(window, a0, &self.conv1.rows, &mut acc1)?;
        Some(self.after_conv1(plan, &acc1))
    }

    /// The pass from conv1's accumulators on.
    fn after_conv1(
        &self,
        plan: &Plan<'_>,
        acc1: &[[i32; CONV1.out_channels]; CONV1.out_h * CONV1.out_w],
    ) -> QValuesI8 {
        let [_, a1, a2, a3, a4] = plan.header.activations;
        let z = |a: TensorQuant| a.zero_point;
        let mut taps1 = [Tap::default(); CONV1.output_len()];
        let n = self.conv1.requantize(&CONV1, acc1, z(a1), &mut taps1);

        let mut acc2 = [[0; CONV2.out_channels]; CONV2.out_h * CONV2.out_w];
        self.conv2
            .accumulate(&CONV2, taps1.get(..n).unwrap_or_default(), &mut acc2);
        let mut taps2 = [Tap::default(); CONV2.output_len()];
        let n = self.conv2.requantize(&CONV2, &acc2, z(a2), &mut taps2);

        let mut acc3 = [[0; CONV3.out_channels]; CONV3.out_h * CONV3.out_w];
        self.conv3
            .accumulate(&CONV3, taps2.get(..n).unwrap_or_default(), &mut acc3);
        let mut taps3 = [Tap::default(); CONV3.output_len()];
        let n = self.conv3.requantize(&CONV3, &acc3, z(a3), &mut taps3);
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

        let mut acc4 = [[0; FC1.out_channels]; 1];
        self.fc1
            .accumulate(&FC1, taps3.get(..n).unwrap_or_default(), &mut acc4);
        let mut taps4 = [Tap::default(); FC1.output_len()];
        let n = self.fc1.requantize(&FC1, &acc4, z(a4), &mut taps4);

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

/// A [`Plan`] with its weights prepared for the host's scatter kernels (see the module docs),
/// shared by any number of decisions. It keeps the plan it was built from, so it can never run
/// weights of another blob.
pub struct PackedPlan<'a> {
    plan: Plan<'a>,
    prepared: Prepared,
}

impl<'a> PackedPlan<'a> {
    /// Prepare `plan`'s weights. 306 kB by value: a host puts it in a `Box` or an `Arc`.
    pub fn new(plan: Plan<'a>) -> Self {
        let mut packed = PackedPlan {
            plan,
            prepared: Prepared::new(),
        };
        packed.prepared.fill(&plan);
        packed
    }

    /// The plan these weights were prepared from.
    pub fn plan(&self) -> &Plan<'a> {
        &self.plan
    }

    /// The int8 forward pass: the same bits as [`Plan::forward_i8`], no arena (about 40 kB of
    /// stack).
    pub fn forward_i8(&self, input: &[f32; INPUT_LEN]) -> QValuesI8 {
        self.prepared.forward_i8(&self.plan, input)
    }

    /// [`PackedPlan::forward_i8`] of the input tensor `window` writes
    /// ([`StateWindow::write_input`]), the same bits, computed from the window's rows without
    /// reading the tensor back (see `conv1_rows.rs`).
    pub fn forward_window(&self, window: &StateWindow) -> QValuesI8 {
        match self.prepared.forward_window(&self.plan, window) {
            Some(q) => q,
            None => {
                let mut input = [0.0; INPUT_LEN];
                window.write_input(&mut input);
                self.forward_i8(&input)
            }
        }
    }
}

/// The nonzero centred inputs of the state tensor (`[plane][tick][cell]`) quantised by `quant`,
/// into `taps`; returns how many. 0.0 (and NaN) quantise to the zero point (`p = 0`), 1.0 to
/// `q(1)`; the other values are quantised each as [`super::requant::quantize_input`] does.
#[inline(never)]
fn input_taps(input: &[f32; INPUT_LEN], quant: TensorQuant, taps: &mut [Tap]) -> usize {
    let shape = &CONV1;
    let z = quant.zero_point.clamp(-128, 127);
    let one = (i32::from(quantize_input(1.0, quant.scale, quant.zero_point)) - z) as i16;
    let mut count = 0;
    for (r, row) in input.chunks_exact(shape.in_w).enumerate() {
        // Rows of the tensor (one plane, one tick) that are all zero, skipped whole.
        if row.iter().fold(0, |any, v| any | (v.to_bits() << 1)) == 0 {
            continue;
        }
        let (c, y) = ((r / shape.in_h) as u16, (r % shape.in_h) as u8);
        // A row of zeros and ones only (the category planes) takes no quantisation.
        let binary = row
            .iter()
            .fold(true, |all, v| all & ((v.to_bits() << 1) == 0 || *v == 1.0));
        for (x, &v) in row.iter().enumerate() {
            let p = if binary {
                if v == 1.0 {
                    one
                } else {
                    0
                }
            } else {
                (i32::from(quantize_input(v, quant.scale, quant.zero_point)) - z) as i16
            };
            if let Some(slot) = taps.get_mut(count) {
                *slot = Tap {
                    c,
                    y,
                    x: x as u8,
                    p,
                };
            }
            count += usize::from(p != 0);
        }
    }
    count
}
