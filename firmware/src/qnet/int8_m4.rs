//! The int8 kernels for the Cortex-M4F: two multiply-accumulates per `SMLAL`, from safe Rust.
//!
//! The M4's dual 16-bit MAC (`SMLAD`) needs both operands as 16-bit pairs in registers; LLVM only
//! forms it from two adjacent 16-bit loads on each side, and from none of the blocked loops a
//! convolution needs (checked with rustc 1.96, see `docs/kernels.md`), while the weights are
//! bytes in flash. `SMLAL` (32 × 32 → 64-bit multiply-accumulate, one instruction, formed from
//! any `i64 += i64 · i64` of sign-extended 32-bit values) can carry two products at once when
//! one operand packs two small integers:
//!
//! `(a + b · 2^23) · w = a·w + (b·w) · 2^23`
//!
//! With `|a|, |b| ≤ 255` (centred int8 activations) and `|w| ≤ 128`, over at most
//! [`CHUNK`] = 128 taps `|Σ a·w| ≤ 128 · 255 · 128 = 4 177 920 < 2^22`, so the low 23 bits of the
//! 64-bit sum, sign-extended, are exactly `Σ a·w`, and the rest shifted down is exactly
//! `Σ b·w` ([`split`]). Every sum is exact, so the results are the reference kernels' bits.
//!
//! - Convolutions pack the im2col patches of two output positions (`p₀ + p₁ · 2^23` per tap,
//!   built once per position pair) and run two output channels per loop: per tap one word load,
//!   two byte loads and two `SMLAL`, four MACs.
//! - Dense layers have one input vector, so they pack the weights of two output channels instead
//!   (`w₀ + w₁ · 2^23`, one extra add per tap): two MACs per `SMLAL`.

use super::arch::{LayerShape, LAYERS};
use super::int8::{centre, le_i32, Int8Layer, Requant};
use super::patch;
use super::requant::requantize_relu;

/// Bit position of the second packed value.
const PAIR_SHIFT: u32 = 23;
/// Taps summed in one 64-bit accumulator before it is split: `CHUNK · 255 · 128 < 2^22`.
pub(crate) const CHUNK: usize = 128;

const _: () = assert!((CHUNK as i64) * 255 * 128 < (1 << (PAIR_SHIFT - 1)));
// `255 · 2^23 + 255` and `128 · 2^23 + 128` fit an i32, so packing cannot overflow.
const _: () = assert!(255 * (1i64 << PAIR_SHIFT) + 255 <= i32::MAX as i64);

// Output channels are taken in pairs: every layer has an even number.
const _: () = {
    let mut i = 0;
    while i < LAYERS.len() {
        #[allow(clippy::indexing_slicing)] // const evaluation: out of range is a build error
        let channels = LAYERS[i].out_channels;
        assert!(channels % 2 == 0);
        i += 1;
    }
};

/// `a + b · 2^23` as one i32 (exact for |a|, |b| ≤ 255).
fn pack(a: i32, b: i32) -> i32 {
    a.wrapping_add(b.wrapping_shl(PAIR_SHIFT))
}

/// The two sums carried by a 64-bit accumulator `Σa·w + 2^23 · Σb·w` with `|Σa·w| < 2^22`.
pub(crate) fn split(acc: i64) -> (i32, i32) {
    // Sign-extend the low 23 bits: that is Σ a·w, since it lies in [−2^22, 2^22).
    let low = (acc as i32).wrapping_shl(32 - PAIR_SHIFT) >> (32 - PAIR_SHIFT);
    // What is left is an exact multiple of 2^23; |Σ b·w| < 2^22 fits an i32.
    let high = (acc.wrapping_sub(i64::from(low)) >> PAIR_SHIFT) as i32;
    (low, high)
}

/// `[[Σ p₀·w₀, Σ p₁·w₀], [Σ p₀·w₁, Σ p₁·w₁]]` from the packed patch `p₀ + p₁·2^23` and two
/// output channels' int8 weights.
fn dot_2x2(packed: &[i32], w0: &[u8], w1: &[u8]) -> [[i32; 2]; 2] {
    let mut sums = [[0i32; 2]; 2];
    let chunks = packed
        .chunks(CHUNK)
        .zip(w0.chunks(CHUNK))
        .zip(w1.chunks(CHUNK));
    for ((p, a), b) in chunks {
        let (mut acc0, mut acc1) = (0i64, 0i64);
        for ((&x, &u), &v) in p.iter().zip(a).zip(b) {
            let x = i64::from(x);
            acc0 = acc0.wrapping_add(x * i64::from(u as i8));
            acc1 = acc1.wrapping_add(x * i64::from(v as i8));
        }
        let [s0, s1] = &mut sums;
        for (s, acc) in [(s0, acc0), (s1, acc1)] {
            let (low, high) = split(acc);
            s[0] = s[0].wrapping_add(low);
            s[1] = s[1].wrapping_add(high);
        }
    }
    sums
}

/// `[Σ x·w₀, Σ x·w₁]` for one input vector and two output channels' weights.
fn dot_pair_weights(x: &[i16], w0: &[u8], w1: &[u8]) -> [i32; 2] {
    let mut sums = [0i32; 2];
    for ((c, a), b) in x.chunks(CHUNK).zip(w0.chunks(CHUNK)).zip(w1.chunks(CHUNK)) {
        let mut acc = 0i64;
        for ((&x, &u), &v) in c.iter().zip(a).zip(b) {
            let w = pack(i32::from(u as i8), i32::from(v as i8));
            acc = acc.wrapping_add(i64::from(x) * i64::from(w));
        }
        let (low, high) = split(acc);
        sums[0] = sums[0].wrapping_add(low);
        sums[1] = sums[1].wrapping_add(high);
    }
    sums
}

/// The requantisation parameters of output channels in pairs.
fn requant_pairs<'a>(layer: &Int8Layer<'a>) -> impl Iterator<Item = [Requant; 2]> + 'a {
    let mut all = layer.requant();
    core::iter::from_fn(move || Some([all.next()?, all.next()?]))
}

/// A convolution with requantisation and ReLU, as [`super::int8::conv`]. `patch` holds at least
/// `shape.taps()` values, `packed` as many.
#[allow(clippy::too_many_arguments)] // the reference kernel's arguments plus the packed patch
pub(crate) fn conv(
    shape: &LayerShape,
    layer: &Int8Layer<'_>,
    zero_in: i32,
    zero_out: i32,
    input: &[i8],
    patch: &mut [i16],
    packed: &mut [i32],
    output: &mut [i8],
) {
    let taps = shape.taps();
    let positions = shape.out_h * shape.out_w;
    let patch = patch.get_mut(..taps).unwrap_or_default();
    let packed = packed.get_mut(..taps).unwrap_or_default();
    // The loader keeps zero points in −128..=127, so `x − z` fits an i16.
    let z = zero_in.clamp(-128, 127) as i16;
    let centred = |x: i8| i16::from(x) - z;
    for first in (0..positions).step_by(2) {
        let (oy, ox) = (first / shape.out_w, first % shape.out_w);
        patch::fill(shape, input, oy, ox, patch, 0i16, centred);
        for (q, &p) in packed.iter_mut().zip(patch.iter()) {
            *q = i32::from(p);
        }
        // An odd last position pairs with an all-zero patch, whose sums are 0 and unused.
        let second = first + 1;
        if second < positions {
            let (oy, ox) = (second / shape.out_w, second % shape.out_w);
            patch::fill(shape, input, oy, ox, patch, 0i16, centred);
            for (q, &p) in packed.iter_mut().zip(patch.iter()) {
                *q = pack(*q, i32::from(p));
            }
        }
        let rows = layer.weights.chunks_exact(2 * taps);
        for (pair, (weights, rq)) in rows.zip(requant_pairs(layer)).enumerate() {
            let (w0, w1) = weights.split_at(taps);
            let sums = dot_2x2(packed, w0, w1);
            for ((channel, row), rq) in (2 * pair..).zip(sums).zip(rq) {
                for (position, sum) in (first..positions).zip(row) {
                    let acc = rq.bias.wrapping_add(sum);
                    if let Some(out) = output.get_mut(channel * positions + position) {
                        *out = requantize_relu(acc, rq.multiplier, rq.shift, zero_out);
                    }
                }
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
    let rows = layer.weights.chunks_exact(2 * shape.in_channels);
    for ((out, weights), rq) in output.chunks_exact_mut(2).zip(rows).zip(requant_pairs(layer)) {
        let (w0, w1) = weights.split_at(shape.in_channels);
        let sums = dot_pair_weights(centred, w0, w1);
        for ((o, sum), rq) in out.iter_mut().zip(sums).zip(rq) {
            let acc = rq.bias.wrapping_add(sum);
            *o = requantize_relu(acc, rq.multiplier, rq.shift, zero_out);
        }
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
    let mut out = [0i32; N];
    let rows = layer.weights.chunks_exact(2 * shape.in_channels);
    let bias = layer.bias.chunks_exact(8);
    for ((acc, weights), bias) in out.chunks_exact_mut(2).zip(rows).zip(bias) {
        let (w0, w1) = weights.split_at(shape.in_channels);
        let (b0, b1) = bias.split_at(4);
        let sums = dot_pair_weights(centred, w0, w1);
        for ((a, sum), b) in acc.iter_mut().zip(sums).zip([le_i32(b0), le_i32(b1)]) {
            *a = b.wrapping_add(sum);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn split_recovers_both_sums_at_the_bounds() {
        // a = −255·128 summed 128 times is −4 177 920, the most negative low sum allowed.
        for (low, high) in [
            (0, 0),
            (1, -1),
            (-1, 1),
            (-4_177_920, 4_177_920),
            (4_177_920, -4_177_920),
            (12_345, -3),
        ] {
            let acc = i64::from(low) + (i64::from(high) << PAIR_SHIFT);
            assert_eq!(split(acc), (low, high), "low {low} high {high}");
        }
    }

    #[test]
    fn packed_products_equal_two_plain_products() {
        // (3 + 5·2^23) · (−7) = −21 + (−35)·2^23; (−255 − 255·2^23) · (−128) at the bounds.
        assert_eq!(split(i64::from(pack(3, 5)) * -7), (-21, -35));
        assert_eq!(
            split(i64::from(pack(-255, -255)) * -128),
            (32_640, 32_640)
        );
    }

    #[test]
    fn dot_2x2_matches_plain_sums_over_several_chunks() {
        // 300 taps (chunks of 128, 128, 44), extreme values: every sum is checkable by hand.
        let p0 = [-255i16; 300];
        let p1 = [255i16; 300];
        let packed: [i32; 300] = core::array::from_fn(|t| {
            pack(i32::from(p0[t]), i32::from(p1[t]))
        });
        let w0 = [(-128i8) as u8; 300];
        let w1 = [127u8; 300];
        let sums = dot_2x2(&packed, &w0, &w1);
        assert_eq!(sums, [[300 * 32_640, -300 * 32_640], [-300 * 32_385, 300 * 32_385]]);
        assert_eq!(
            dot_pair_weights(&p1, &w0, &w1),
            [-300 * 32_640, 300 * 32_385]
        );
    }
}
