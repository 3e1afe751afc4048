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
//! - Convolutions pack the im2col patches of four output positions, two to a word
//!   (`[p₀ + p₁ · 2^23, p₂ + p₃ · 2^23]` per tap, built once per group of positions), and run
//!   one output channel per loop: per tap one `LDRD`, one `LDRSB` and two `SMLAL`, four MACs.
//! - Dense layers have one input vector, so they pack the weights of two output channels instead
//!   (`w₀ + w₁ · 2^23`, one extra add per tap): two MACs per `SMLAL`.

use super::arch::{LayerKind, LayerShape, LAYERS};
use super::int8::{centre, le_i32, Int8Layer, Requant};
use super::requant::requantize_relu;

/// Bit position of the second packed value.
const PAIR_SHIFT: u32 = 23;
/// Taps summed in one 64-bit accumulator before it is split: `CHUNK · 255 · 128 < 2^22`. Every
/// layer's taps are a multiple of 4 (the weights are read a word at a time), so every chunk is.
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
        assert!(channels.is_multiple_of(2));
        #[allow(clippy::indexing_slicing)] // const evaluation: out of range is a build error
        let taps = LAYERS[i].taps();
        assert!(taps.is_multiple_of(4));
        // Dense layers are read in whole chunks ([`dot_pair_rows`]).
        #[allow(clippy::indexing_slicing)] // const evaluation: out of range is a build error
        let dense = matches!(LAYERS[i].kind, LayerKind::Dense);
        assert!(!dense || taps.is_multiple_of(CHUNK));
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

/// Signed byte `k` (0 = lowest) of a little-endian weight word, as `SBFX` extracts it.
fn weight(word: u32, k: u32) -> i32 {
    (word.wrapping_shl(24 - 8 * k) as i32) >> 24
}

/// Four taps' weights as one little-endian word (one `LDR` instead of four `LDRSB`).
fn weight_words(weights: &[u8]) -> impl Iterator<Item = u32> + '_ {
    weights
        .chunks_exact(4)
        .map(|w| u32::from_le_bytes(w.try_into().unwrap_or_default()))
}

/// One chunk (at most [`CHUNK`] taps, a multiple of 4) of [`dot_four`]: the two 64-bit
/// accumulators. Kept out of line so that its loop gets the registers to itself.
#[inline(never)]
fn chunk_four(packed: &[[i32; 2]], weights: &[u8]) -> (i64, i64) {
    let mut acc = (0i64, 0i64);
    for (p, word) in packed.chunks_exact(4).zip(weight_words(weights)) {
        for (k, &[x0, x1]) in (0..4).zip(p) {
            let u = i64::from(weight(word, k));
            acc.0 = acc.0.wrapping_add(i64::from(x0) * u);
            acc.1 = acc.1.wrapping_add(i64::from(x1) * u);
        }
    }
    acc
}

/// One chunk of [`dot_two_pair`]: the first word's two positions against two output channels.
#[inline(never)]
fn chunk_two_pair(packed: &[[i32; 2]], w0: &[u8], w1: &[u8]) -> (i64, i64) {
    let mut acc = (0i64, 0i64);
    let words = weight_words(w0).zip(weight_words(w1));
    for (p, (word0, word1)) in packed.chunks_exact(4).zip(words) {
        for (k, &[x, _]) in (0..4).zip(p) {
            let x = i64::from(x);
            acc.0 = acc.0.wrapping_add(x * i64::from(weight(word0, k)));
            acc.1 = acc.1.wrapping_add(x * i64::from(weight(word1, k)));
        }
    }
    acc
}

/// One chunk of [`dot_six`]: three 64-bit accumulators.
#[inline(never)]
fn chunk_six(packed: &[[i32; 3]], weights: &[u8]) -> [i64; 3] {
    let mut acc = [0i64; 3];
    for (p, word) in packed.chunks_exact(4).zip(weight_words(weights)) {
        for (k, words) in (0..4).zip(p) {
            let u = i64::from(weight(word, k));
            for (a, &x) in acc.iter_mut().zip(words) {
                *a = a.wrapping_add(i64::from(x) * u);
            }
        }
    }
    acc
}

/// `Σ p_j · w` for six positions packed two to a word, three words per tap.
fn dot_six(packed: &[[i32; 3]], weights: &[u8]) -> [i32; 6] {
    let mut sums = [0i32; 6];
    for (p, w) in packed.chunks(CHUNK).zip(weights.chunks(CHUNK)) {
        let [a, b, c] = chunk_six(p, w).map(split);
        for (sum, part) in sums.iter_mut().zip([a.0, a.1, b.0, b.1, c.0, c.1]) {
            *sum = sum.wrapping_add(part);
        }
    }
    sums
}

/// `Σ p_j · w` for the four positions `j` packed two to a word, `packed[t] = [p₀ + p₁·2^23,
/// p₂ + p₃·2^23]`: per tap one `LDRD`, a quarter `LDR` and one `SBFX` for the weight, and two
/// `SMLAL`.
fn dot_four(packed: &[[i32; 2]], weights: &[u8]) -> [i32; 4] {
    let mut sums = [0i32; 4];
    for (p, w) in packed.chunks(CHUNK).zip(weights.chunks(CHUNK)) {
        let (acc0, acc1) = chunk_four(p, w);
        let ((s0, s1), (s2, s3)) = (split(acc0), split(acc1));
        for (sum, part) in sums.iter_mut().zip([s0, s1, s2, s3]) {
            *sum = sum.wrapping_add(part);
        }
    }
    sums
}

/// `[[Σ p₀·w₀, Σ p₁·w₀], [Σ p₀·w₁, Σ p₁·w₁]]` for the two positions packed in the first word
/// of each tap and two output channels.
fn dot_two_pair(packed: &[[i32; 2]], w0: &[u8], w1: &[u8]) -> [[i32; 2]; 2] {
    let mut sums = [[0i32; 2]; 2];
    let chunks = packed
        .chunks(CHUNK)
        .zip(w0.chunks(CHUNK))
        .zip(w1.chunks(CHUNK));
    for ((p, a), b) in chunks {
        let (acc0, acc1) = chunk_two_pair(p, a, b);
        for (s, acc) in sums.iter_mut().zip([acc0, acc1]) {
            let (low, high) = split(acc);
            s[0] = s[0].wrapping_add(low);
            s[1] = s[1].wrapping_add(high);
        }
    }
    sums
}

/// One full chunk of [`dot_pair_weights`] for a layer of `IN` inputs: `rows` starts at the
/// chunk's first weight of output channel `o`, so output channel `o + 1`'s weights sit `IN`
/// bytes further, an offset the compiler folds into every load.
#[inline(never)]
fn chunk_pair_rows<const IN: usize>(x: &[i16; CHUNK], rows: &[u8]) -> i64 {
    let Some(rows) = rows.get(..IN + CHUNK) else {
        return 0;
    };
    let (w0, w1) = rows.split_at(IN);
    x.iter().zip(w0).zip(w1).fold(0i64, |acc, ((&x, &u), &v)| {
        let w = pack(i32::from(u as i8), i32::from(v as i8));
        acc.wrapping_add(i64::from(x) * i64::from(w))
    })
}

/// `[Σ x·w₀, Σ x·w₁]` for one input vector of `IN` values (a multiple of [`CHUNK`]) and two
/// output channels' weights, `rows` = both rows, `2 · IN` bytes.
fn dot_pair_rows<const IN: usize>(x: &[i16], rows: &[u8]) -> [i32; 2] {
    let mut sums = [0i32; 2];
    let (chunks, _) = x.as_chunks::<CHUNK>();
    for (k, chunk) in chunks.iter().enumerate().take(IN / CHUNK) {
        let (low, high) = split(chunk_pair_rows::<IN>(
            chunk,
            rows.get(k * CHUNK..).unwrap_or_default(),
        ));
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

/// Largest zero-padded convolution input, `in_channels × (in_h + 2·pad) × (in_w + 2·pad)`
/// (conv1's 14 × 16 × 21 = 4704), the capacity of the padded-input scratch.
pub(crate) const MAX_PADDED: usize = max_padded();

const fn max_padded() -> usize {
    let mut best = 0;
    let mut i = 0;
    while i < LAYERS.len() {
        #[allow(clippy::indexing_slicing)] // const evaluation: out of range is a build error
        let s = &LAYERS[i];
        let len = s.in_channels * (s.in_h + 2 * s.pad) * (s.in_w + 2 * s.pad);
        if len > best {
            best = len;
        }
        i += 1;
    }
    best
}

/// Copy the layer input into `padded` with `pad` rows and columns of the zero point around each
/// channel, so that every output position reads a full `kernel_h × kernel_w` window.
fn pad_input<'p>(shape: &LayerShape, input: &[i8], zero: i8, padded: &'p mut [i8]) -> &'p [i8] {
    let (ph, pw) = (shape.in_h + 2 * shape.pad, shape.in_w + 2 * shape.pad);
    let padded = padded
        .get_mut(..shape.in_channels * ph * pw)
        .unwrap_or_default();
    padded.fill(zero);
    let rows = input.chunks_exact(shape.in_w);
    let channel_rows = (0..shape.in_channels).flat_map(|c| (0..shape.in_h).map(move |y| (c, y)));
    for ((c, y), row) in channel_rows.zip(rows) {
        let at = (c * ph + y + shape.pad) * pw + shape.pad;
        if let Some(dst) = padded.get_mut(at..at + shape.in_w) {
            dst.copy_from_slice(row);
        }
    }
    padded
}

/// Pack the patches of positions `first .. first + count` (count ≤ 4; a missing position
/// repeats `first`, and its sums are not used): `packed[t] = [p₀ + p₁·2^23, p₂ + p₃·2^23]` with
/// `p_j = x − z` under tap `t` of position `j`, read from the padded input. Each packed word is
/// `(x₀ + x₁·2^23) − (z + z·2^23)`, the same integer.
fn pack_group(
    shape: &LayerShape,
    padded: &[i8],
    zero: i32,
    (first, count): (usize, usize),
    packed: &mut [[i32; 2]],
) {
    let (ph, pw) = (shape.in_h + 2 * shape.pad, shape.in_w + 2 * shape.pad);
    let offset = |j: usize| {
        let position = first + if j < count { j } else { 0 };
        let (oy, ox) = (position / shape.out_w, position % shape.out_w);
        (oy * pw + ox) * shape.stride
    };
    let base = [offset(0), offset(1), offset(2), offset(3)];
    let zz = pack(zero, zero);
    let width = shape.kernel_w;
    let mut rows = packed.chunks_exact_mut(width);
    for plane in padded.chunks_exact(ph * pw).take(shape.in_channels) {
        // Offsets of the four windows' current row within the channel's padded plane.
        let mut at = base;
        for _ in 0..shape.kernel_h {
            let Some(dst) = rows.next() else {
                return;
            };
            let [s0, s1, s2, s3] = at.map(|a| plane.get(a..a + width).unwrap_or_default());
            let taps = dst.iter_mut().zip(s0).zip(s1).zip(s2).zip(s3);
            for ((((d, &x0), &x1), &x2), &x3) in taps {
                let lo = pack(i32::from(x0), i32::from(x1)).wrapping_sub(zz);
                let hi = pack(i32::from(x2), i32::from(x3)).wrapping_sub(zz);
                *d = [lo, hi];
            }
            at = at.map(|a| a + pw);
        }
    }
}

/// [`pack_group`] for the six positions `first .. first + 6`, three words per tap.
fn pack_six(shape: &LayerShape, padded: &[i8], zero: i32, first: usize, packed: &mut [[i32; 3]]) {
    let (ph, pw) = (shape.in_h + 2 * shape.pad, shape.in_w + 2 * shape.pad);
    let base: [usize; 6] = core::array::from_fn(|j| {
        let (oy, ox) = ((first + j) / shape.out_w, (first + j) % shape.out_w);
        (oy * pw + ox) * shape.stride
    });
    let zz = pack(zero, zero);
    let width = shape.kernel_w;
    let mut rows = packed.chunks_exact_mut(width);
    for plane in padded.chunks_exact(ph * pw).take(shape.in_channels) {
        let mut at = base;
        for _ in 0..shape.kernel_h {
            let Some(dst) = rows.next() else {
                return;
            };
            let [s0, s1, s2, s3, s4, s5] = at.map(|a| plane.get(a..a + width).unwrap_or_default());
            let taps = dst
                .iter_mut()
                .zip(s0)
                .zip(s1)
                .zip(s2)
                .zip(s3)
                .zip(s4)
                .zip(s5);
            for ((((((d, &x0), &x1), &x2), &x3), &x4), &x5) in taps {
                let word = |a: i8, b: i8| pack(i32::from(a), i32::from(b)).wrapping_sub(zz);
                *d = [word(x0, x1), word(x2, x3), word(x4, x5)];
            }
            at = at.map(|a| a + pw);
        }
    }
}

/// Output positions computed together: two packed words per tap.
const GROUP: usize = 4;

/// A convolution with requantisation and ReLU, as [`super::int8::conv`]. `padded` holds at
/// least [`MAX_PADDED`] values, `packed` at least `shape.taps()` words.
///
/// The input is copied once into `padded` with its zero-point border; output positions then go
/// in groups of four, their patches packed into `packed`; a group of at most two positions uses
/// only the first word, against two output channels at a time.
pub(crate) fn conv(
    shape: &LayerShape,
    layer: &Int8Layer<'_>,
    zero_in: i32,
    zero_out: i32,
    input: &[i8],
    (padded, packed): (&mut [i8], &mut [i32]),
    output: &mut [i8],
) {
    let taps = shape.taps();
    let positions = shape.out_h * shape.out_w;
    // The loader keeps zero points in −128..=127, so `x − z` lies in −255..=255.
    let z = zero_in.clamp(-128, 127);
    let padded = pad_input(shape, input, z as i8, padded);
    if positions == 6 {
        // conv2 and conv3: all six positions in one group, three words per tap.
        let (packed, _) = packed.as_chunks_mut::<3>();
        let packed = packed.get_mut(..taps).unwrap_or_default();
        pack_six(shape, padded, z, 0, packed);
        let rows = layer.weights.chunks_exact(taps);
        for (channel, (weights, rq)) in rows.zip(layer.requant()).enumerate() {
            let sums = dot_six(packed, weights);
            let outputs = output.iter_mut().skip(channel * positions).take(positions);
            for (out, sum) in outputs.zip(sums) {
                let acc = rq.bias.wrapping_add(sum);
                *out = requantize_relu(acc, rq.multiplier, rq.shift, zero_out);
            }
        }
        return;
    }
    let (packed, _) = packed.as_chunks_mut::<2>();
    let packed = packed.get_mut(..taps).unwrap_or_default();
    for first in (0..positions).step_by(GROUP) {
        let count = GROUP.min(positions - first);
        pack_group(shape, padded, z, (first, count), packed);
        if count > 2 {
            let rows = layer.weights.chunks_exact(taps);
            for (channel, (weights, rq)) in rows.zip(layer.requant()).enumerate() {
                let sums = dot_four(packed, weights);
                let base = channel * positions + first;
                let outputs = output.iter_mut().skip(base).take(count);
                for (out, sum) in outputs.zip(sums) {
                    let acc = rq.bias.wrapping_add(sum);
                    *out = requantize_relu(acc, rq.multiplier, rq.shift, zero_out);
                }
            }
        } else {
            let rows = layer.weights.chunks_exact(2 * taps);
            for (pair, (weights, rq)) in rows.zip(requant_pairs(layer)).enumerate() {
                let (w0, w1) = weights.split_at(taps);
                let sums = dot_two_pair(packed, w0, w1);
                for ((channel, row), rq) in (2 * pair..).zip(sums).zip(rq) {
                    let base = channel * positions + first;
                    let outputs = output.iter_mut().skip(base).take(count);
                    for (out, sum) in outputs.zip(row) {
                        let acc = rq.bias.wrapping_add(sum);
                        *out = requantize_relu(acc, rq.multiplier, rq.shift, zero_out);
                    }
                }
            }
        }
    }
}

/// A dense layer with requantisation and ReLU, as [`super::int8::dense`].
pub(crate) fn dense<const IN: usize>(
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
    for ((out, weights), rq) in output
        .chunks_exact_mut(2)
        .zip(rows)
        .zip(requant_pairs(layer))
    {
        let sums = dot_pair_rows::<IN>(centred, weights);
        for ((o, sum), rq) in out.iter_mut().zip(sums).zip(rq) {
            let acc = rq.bias.wrapping_add(sum);
            *o = requantize_relu(acc, rq.multiplier, rq.shift, zero_out);
        }
    }
}

/// The last dense layer's int32 accumulators, as [`super::int8::dense_accumulators`].
pub(crate) fn dense_accumulators<const IN: usize, const N: usize>(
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
        let (b0, b1) = bias.split_at(4);
        let sums = dot_pair_rows::<IN>(centred, weights);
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
        assert_eq!(split(i64::from(pack(-255, -255)) * -128), (32_640, 32_640));
    }

    #[test]
    fn packed_dots_match_plain_sums_over_several_chunks() {
        // 300 taps (chunks of 128, 128, 44) at the extreme values, sums checkable by hand:
        // positions −255, 255, 1, −1 against weights −128.
        let packed = [[pack(-255, 255), pack(1, -1)]; 300];
        let w = [(-128i8) as u8; 300];
        let n = 300 * 128;
        assert_eq!(dot_four(&packed, &w), [255 * n, -255 * n, -n, n]);
        let ones = [1u8; 300];
        assert_eq!(
            dot_two_pair(&packed, &w, &ones),
            [[255 * n, -255 * n], [-255 * 300, 255 * 300]]
        );
        // Bytes of one word, lowest first: 0x80 is −128, 0x7F is 127, 0xFF is −1.
        assert_eq!(
            [0, 1, 2, 3].map(|k| weight(0x01FF_7F80, k)),
            [-128, 127, -1, 1]
        );
        let x = [255i16; 300];
        // Two rows of 256 inputs: −128 then 127, against x = 255.
        let mut rows = [127u8; 512];
        rows[..256].fill(0x80);
        assert_eq!(
            dot_pair_rows::<256>(&x[..256], &rows),
            [-256 * 32_640, 256 * 32_385]
        );
    }
}
