//! The im2col patch of one convolution output: the `in_channels × kernel_h × kernel_w` input
//! values under the kernel, in the weights' OIHW order, padded taps set to the value that
//! contributes nothing (0 for f32, `x − zero_point = 0` for int8). One output value is then a
//! contiguous dot product of the patch with that output channel's weights, which the compiler
//! vectorises; the padded taps are skipped by precomputed bounds, not by a branch per tap.

use super::arch::LayerShape;

/// The kernel taps `k0..k1` along one axis that fall inside the input, and the input index the
/// tap `k0` reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Window {
    pub k0: usize,
    pub k1: usize,
    pub first: usize,
}

/// The window of output position `out` along an axis: tap `k` reads input `out·stride + k − pad`,
/// which is valid when `pad ≤ out·stride + k < pad + input_len`.
pub(crate) const fn window(
    out: usize,
    stride: usize,
    pad: usize,
    kernel: usize,
    input_len: usize,
) -> Window {
    let start = out * stride;
    let k0 = pad.saturating_sub(start);
    let end = (pad + input_len).saturating_sub(start);
    let k1 = if end < kernel { end } else { kernel };
    let k1 = if k1 < k0 { k0 } else { k1 };
    // k0 ≥ pad − start, so start + k0 ≥ pad.
    Window {
        k0,
        k1,
        first: start + k0 - pad,
    }
}

/// Fill `patch` (length ≥ `shape.taps()`) with the input under the kernel at output `(oy, ox)`,
/// mapping each value by `map` and putting `zero` at padded taps.
pub(crate) fn fill<S: Copy, T: Copy>(
    shape: &LayerShape,
    input: &[S],
    oy: usize,
    ox: usize,
    patch: &mut [T],
    zero: T,
    map: impl Fn(S) -> T,
) {
    let rows = window(oy, shape.stride, shape.pad, shape.kernel_h, shape.in_h);
    let cols = window(ox, shape.stride, shape.pad, shape.kernel_w, shape.in_w);
    let full =
        rows.k0 == 0 && rows.k1 == shape.kernel_h && cols.k0 == 0 && cols.k1 == shape.kernel_w;
    if !full {
        patch.iter_mut().take(shape.taps()).for_each(|p| *p = zero);
    }
    visit(shape, input, oy, ox, patch, |d, s| *d = map(s));
}

/// Call `store(patch[tap], input value)` for every tap of output `(oy, ox)` that lies inside the
/// input, in the weights' order; padded taps are not visited.
pub(crate) fn visit<S: Copy, T>(
    shape: &LayerShape,
    input: &[S],
    oy: usize,
    ox: usize,
    patch: &mut [T],
    store: impl Fn(&mut T, S),
) {
    let rows = window(oy, shape.stride, shape.pad, shape.kernel_h, shape.in_h);
    let cols = window(ox, shape.stride, shape.pad, shape.kernel_w, shape.in_w);
    let plane = shape.in_h * shape.in_w;
    let taps = shape.kernel_h * shape.kernel_w;
    // Every row copies the same number of valid columns: slices of exactly that length keep the
    // inner loop free of bounds arithmetic.
    let width = cols.k1 - cols.k0;
    for c in 0..shape.in_channels {
        let x_c = input.get(c * plane..).unwrap_or_default();
        let p_c = patch.get_mut(c * taps..).unwrap_or_default();
        for ky in rows.k0..rows.k1 {
            let from = (rows.first + ky - rows.k0) * shape.in_w + cols.first;
            let to = ky * shape.kernel_w + cols.k0;
            let src = x_c.get(from..from + width);
            let dst = p_c.get_mut(to..to + width);
            if let (Some(src), Some(dst)) = (src, dst) {
                for (d, &s) in dst.iter_mut().zip(src) {
                    store(d, s);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::qnet::arch::CONV2;

    #[test]
    fn windows_of_conv1_rows() {
        // conv1 rows: 10 input rows, kernel 8, stride 2, pad 3. Output row 0 covers padded rows
        // −3..5, so taps 3..8 read input rows 0..5; row 4 covers 5..13, taps 0..5 read 5..10.
        assert_eq!(
            window(0, 2, 3, 8, 10),
            Window {
                k0: 3,
                k1: 8,
                first: 0
            }
        );
        assert_eq!(
            window(1, 2, 3, 8, 10),
            Window {
                k0: 1,
                k1: 8,
                first: 0
            }
        );
        assert_eq!(
            window(2, 2, 3, 8, 10),
            Window {
                k0: 0,
                k1: 8,
                first: 1
            }
        );
        assert_eq!(
            window(4, 2, 3, 8, 10),
            Window {
                k0: 0,
                k1: 5,
                first: 5
            }
        );
        // conv1 columns: 15 cells; output column 6 covers 9..17, taps 0..6 read cells 9..15.
        assert_eq!(
            window(6, 2, 3, 8, 15),
            Window {
                k0: 0,
                k1: 6,
                first: 9
            }
        );
    }

    #[test]
    fn patch_pads_with_zero_value() {
        // conv2 on a ramp input: output (0, 0) covers rows −1..3 and columns −1..3 of 5 × 7.
        let input: [i32; 32 * 35] = core::array::from_fn(|i| i as i32 + 1);
        let mut patch = [0i32; 32 * 16];
        fill(&CONV2, &input, 0, 0, &mut patch, -1, |x| x);
        // Channel 0: first kernel row and column are padding; tap (1, 1) is input (0, 0) = 1.
        assert_eq!(&patch[..4], &[-1, -1, -1, -1]);
        assert_eq!(&patch[4..8], &[-1, 1, 2, 3]);
        assert_eq!(&patch[8..12], &[-1, 8, 9, 10]);
        // Channel 1 starts at input 35: tap (1, 1) = 36.
        assert_eq!(patch[16 + 5], 36);
    }
}
