//! The paper's network architecture as compile-time shapes (Aoki et al. 2020, Fig. 4; `DESIGN.md` §3).
//!
//! The input is the state tensor planes × time × cells = 14 × 10 × 15, read as an image with
//! 14 channels, height W = 10 (ticks, oldest first) and width 15 (cells, ring-major). The paper
//! gives the kernels and strides; the padding is ours, chosen so that the 8 × 8 kernel fits:
//!
//! | layer | kernel | stride | pad | output (C × H × W) |
//! | --- | --- | --- | --- | --- |
//! | conv1 | 32 @ 8 × 8 | 2 | 3 | 32 × 5 × 7 |
//! | conv2 | 64 @ 4 × 4 | 2 | 1 | 64 × 2 × 3 |
//! | conv3 | 64 @ 3 × 3 | 1 | 1 | 64 × 2 × 3 |
//! | fc1   | 512 ← 384 (flatten C, H, W) | | | 512 |
//! | fc2   | 2 ← 512 | | | `[Q(Transmit), Q(Discard)]` |
//!
//! Padding is symmetric (`pad` rows/columns on each side, as PyTorch's `padding=`), output size
//! `(in + 2·pad − kernel) / stride + 1` rounded down. ReLU follows every layer but the last.
//! Weights are OIHW for convolutions and `[out][in]` for dense layers, as ONNX `Conv` and `Gemm`
//! (transB = 1) and PyTorch store them.

use crate::config::{CELLS, PLANES, WINDOW};

/// Whether a layer is a convolution or a dense (fully connected) layer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LayerKind {
    /// A 2-D convolution, weights OIHW.
    Conv,
    /// A dense layer, weights `[out][in]`; its input is the previous output flattened C, H, W.
    Dense,
}

impl LayerKind {
    /// The code of this kind in the model blob's layer descriptor.
    pub const fn code(self) -> u16 {
        match self {
            LayerKind::Conv => 0,
            LayerKind::Dense => 1,
        }
    }
}

/// Every dimension of one layer. A dense layer is described as a 1 × 1 convolution over a
/// 1 × 1 input with `in_channels` = the flattened input length.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LayerShape {
    /// The layer's name, used in error messages and reports.
    pub name: &'static str,
    /// Convolution or dense.
    pub kind: LayerKind,
    /// Input channels (for a dense layer: the input length).
    pub in_channels: usize,
    /// Input height.
    pub in_h: usize,
    /// Input width.
    pub in_w: usize,
    /// Output channels (for a dense layer: the output length).
    pub out_channels: usize,
    /// Output height.
    pub out_h: usize,
    /// Output width.
    pub out_w: usize,
    /// Kernel height.
    pub kernel_h: usize,
    /// Kernel width.
    pub kernel_w: usize,
    /// Stride, the same along both axes.
    pub stride: usize,
    /// Zero padding on each side, the same along both axes.
    pub pad: usize,
    /// Whether a ReLU follows (every layer but the last).
    pub relu: bool,
}

impl LayerShape {
    /// The output rows `lo..hi` whose kernel covers input row `y` (see [`covering`]).
    #[inline]
    pub fn covering_rows(&self, y: usize) -> (usize, usize) {
        covering(y, self.pad, self.stride, self.kernel_h, self.out_h)
    }

    /// The output columns `lo..hi` whose kernel covers input column `x` (see [`covering`]).
    #[inline]
    pub fn covering_cols(&self, x: usize) -> (usize, usize) {
        covering(x, self.pad, self.stride, self.kernel_w, self.out_w)
    }

    /// Taps of one output value: `in_channels × kernel_h × kernel_w`.
    pub const fn taps(&self) -> usize {
        self.in_channels * self.kernel_h * self.kernel_w
    }

    /// Number of weights, `out_channels × taps`.
    pub const fn weight_len(&self) -> usize {
        self.out_channels * self.taps()
    }

    /// Length of the input tensor.
    pub const fn input_len(&self) -> usize {
        self.in_channels * self.in_h * self.in_w
    }

    /// Length of the output tensor.
    pub const fn output_len(&self) -> usize {
        self.out_channels * self.out_h * self.out_w
    }

    /// Multiply-accumulates of one forward pass, padded taps included.
    pub const fn macs(&self) -> usize {
        self.output_len() * self.taps()
    }
}

/// Output size of a convolution along one axis.
pub const fn conv_out(input: usize, kernel: usize, stride: usize, pad: usize) -> usize {
    (input + 2 * pad - kernel) / stride + 1
}

/// A square-kernel convolution over an input of `(channels, height, width)`.
const fn conv(
    name: &'static str,
    (in_c, in_h, in_w): (usize, usize, usize),
    out_c: usize,
    kernel: usize,
    stride: usize,
    pad: usize,
) -> LayerShape {
    LayerShape {
        name,
        kind: LayerKind::Conv,
        in_channels: in_c,
        in_h,
        in_w,
        out_channels: out_c,
        out_h: conv_out(in_h, kernel, stride, pad),
        out_w: conv_out(in_w, kernel, stride, pad),
        kernel_h: kernel,
        kernel_w: kernel,
        stride,
        pad,
        relu: true,
    }
}

const fn dense(name: &'static str, inputs: usize, outputs: usize, relu: bool) -> LayerShape {
    LayerShape {
        name,
        kind: LayerKind::Dense,
        in_channels: inputs,
        in_h: 1,
        in_w: 1,
        out_channels: outputs,
        out_h: 1,
        out_w: 1,
        kernel_h: 1,
        kernel_w: 1,
        stride: 1,
        pad: 0,
        relu,
    }
}

/// conv1: 32 filters 8 × 8, stride 2, pad 3 → 32 × 5 × 7.
pub const CONV1: LayerShape = conv("conv1", (PLANES, WINDOW, CELLS), 32, 8, 2, 3);
/// conv2: 64 filters 4 × 4, stride 2, pad 1 → 64 × 2 × 3.
pub const CONV2: LayerShape = conv("conv2", (32, CONV1.out_h, CONV1.out_w), 64, 4, 2, 1);
/// conv3: 64 filters 3 × 3, stride 1, pad 1 → 64 × 2 × 3.
pub const CONV3: LayerShape = conv("conv3", (64, CONV2.out_h, CONV2.out_w), 64, 3, 1, 1);
/// Length of conv3's output flattened C, H, W (384).
pub const FLATTEN_LEN: usize = CONV3.output_len();
/// fc1: 512 ← 384, ReLU.
pub const FC1: LayerShape = dense("fc1", FLATTEN_LEN, 512, true);
/// fc2: 2 ← 512, no ReLU: `[Q(Transmit), Q(Discard)]`.
pub const FC2: LayerShape = dense("fc2", 512, 2, false);

/// Number of layers.
pub const LAYER_COUNT: usize = 5;
/// The layers in order.
pub const LAYERS: [LayerShape; LAYER_COUNT] = [CONV1, CONV2, CONV3, FC1, FC2];
/// Number of Q-values: `[Q(Transmit), Q(Discard)]`.
pub const ACTIONS: usize = FC2.out_channels;

/// Largest taps of any layer (conv1: 14 × 8 × 8 = 896), the length of one im2col patch.
pub const MAX_TAPS: usize = max_taps();

/// Multiply-accumulates of one forward pass over all layers, padded taps included.
pub const TOTAL_MACS: usize = total_macs();

const fn max_taps() -> usize {
    let mut best = 0;
    let mut i = 0;
    while i < LAYER_COUNT {
        #[allow(clippy::indexing_slicing)]
        // const evaluation: an out-of-range index is a build error
        let taps = LAYERS[i].taps();
        if taps > best {
            best = taps;
        }
        i += 1;
    }
    best
}

const fn total_macs() -> usize {
    let mut sum = 0;
    let mut i = 0;
    while i < LAYER_COUNT {
        #[allow(clippy::indexing_slicing)]
        // const evaluation: an out-of-range index is a build error
        let macs = LAYERS[i].macs();
        sum += macs;
        i += 1;
    }
    sum
}

// The shapes the module docs promise, and that each layer's input is the previous output.
const _: () = {
    assert!(CONV1.out_h == 5 && CONV1.out_w == 7);
    assert!(CONV2.out_h == 2 && CONV2.out_w == 3);
    assert!(CONV3.out_h == 2 && CONV3.out_w == 3);
    assert!(FLATTEN_LEN == 384);
    assert!(CONV1.input_len() == crate::config::INPUT_LEN);
    assert!(CONV2.input_len() == CONV1.output_len());
    assert!(CONV3.input_len() == CONV2.output_len());
    assert!(FC1.input_len() == CONV3.output_len());
    assert!(FC2.input_len() == FC1.output_len());
    assert!(ACTIONS == 2);
    assert!(MAX_TAPS == 896);
    assert!(TOTAL_MACS == 1_618_944);
};

/// The output positions `lo..hi` along one axis whose kernel covers input index `i`: tap
/// `k = i + pad − o·stride` must lie in `0..kernel`.
#[inline]
fn covering(i: usize, pad: usize, stride: usize, kernel: usize, out: usize) -> (usize, usize) {
    let reach = i + pad;
    let lo = (reach + 1).saturating_sub(kernel).div_ceil(stride);
    let hi = (reach / stride + 1).min(out);
    (lo, hi)
}
