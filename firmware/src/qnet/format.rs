//! The model blob's layout: every constant and offset, shared by the loader here and the writer
//! in `civs-model`. `FORMAT.md` beside this file is the prose description of the same layout.
//!
//! All multi-byte values are little-endian. The layout is fixed by the compiled architecture
//! ([`super::arch::LAYERS`]) and one flag (the optional f32 section), so every offset below is a
//! compile-time constant.

use super::arch::{LayerShape, LAYERS, LAYER_COUNT};

/// The first four bytes of every blob.
pub const MAGIC: [u8; 4] = *b"CIVQ";
/// The format version this firmware reads and `civs-model` writes.
pub const VERSION: u16 = 1;
/// Flag bit: the blob carries the f32 section.
pub const FLAG_FLOAT: u16 = 1;
/// Every flag bit this version knows; any other bit set is refused.
pub const KNOWN_FLAGS: u16 = FLAG_FLOAT;

/// Offset of the magic.
pub const OFF_MAGIC: usize = 0;
/// Offset of the version (u16).
pub const OFF_VERSION: usize = 4;
/// Offset of the flags (u16).
pub const OFF_FLAGS: usize = 6;
/// Offset of the total blob length in bytes, CRC included (u32).
pub const OFF_TOTAL_LEN: usize = 8;
/// Offset of the input dimensions: planes, window, cells, layer count (4 × u16).
pub const OFF_INPUT_DIMS: usize = 12;
/// Offset of the first layer descriptor.
pub const OFF_LAYERS: usize = 20;
/// Names of the u16 fields of one layer descriptor, in order.
pub const DESCRIPTOR_FIELDS: [&str; 12] = [
    "kind",
    "in_channels",
    "in_h",
    "in_w",
    "out_channels",
    "out_h",
    "out_w",
    "kernel_h",
    "kernel_w",
    "stride",
    "pad",
    "relu",
];
/// Length of one layer descriptor (12 × u16).
pub const DESCRIPTOR_LEN: usize = 2 * DESCRIPTOR_FIELDS.len();
/// Offset of the activation quantisation records: the input, then each requantised layer's
/// output, each `(scale: f32, zero_point: i32)`.
pub const OFF_ACTIVATIONS: usize = OFF_LAYERS + LAYER_COUNT * DESCRIPTOR_LEN;
/// Activation tensors with a quantisation record: the input and the outputs of every layer but
/// the last (whose output stays an int32 accumulator).
pub const ACTIVATION_COUNT: usize = LAYER_COUNT;
/// Length of one activation record.
pub const ACTIVATION_RECORD_LEN: usize = 8;
/// Length of the fixed header; the int8 section follows it.
pub const HEADER_LEN: usize = OFF_ACTIVATIONS + ACTIVATION_COUNT * ACTIVATION_RECORD_LEN;
/// Largest |bias| a blob may hold: with at most 896 taps of |w · (x − z)| ≤ 128 · 255 the int32
/// accumulator then stays below 2^30 + 2^25 < 2^31.
pub const MAX_ABS_BIAS: i32 = 1 << 30;
/// Length of the trailing CRC-32.
pub const CRC_LEN: usize = 4;

/// The values of one layer descriptor, in [`DESCRIPTOR_FIELDS`] order.
pub const fn descriptor(layer: &LayerShape) -> [u16; 12] {
    [
        layer.kind.code(),
        layer.in_channels as u16,
        layer.in_h as u16,
        layer.in_w as u16,
        layer.out_channels as u16,
        layer.out_h as u16,
        layer.out_w as u16,
        layer.kernel_h as u16,
        layer.kernel_w as u16,
        layer.stride as u16,
        layer.pad as u16,
        layer.relu as u16,
    ]
}

/// A byte range of the blob.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Span {
    /// First byte.
    pub offset: usize,
    /// Length in bytes.
    pub len: usize,
}

impl Span {
    /// One past the last byte.
    pub const fn end(&self) -> usize {
        self.offset + self.len
    }
}

/// Where one layer's int8 data lies.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Int8Sections {
    /// int8 weights, OIHW / `[out][in]`.
    pub weights: Span,
    /// int32 biases, one per output channel, scale = input scale × weight scale.
    pub bias: Span,
    /// f32 weight scales, one per output channel (symmetric: zero point 0).
    pub weight_scale: Span,
    /// i32 requantisation multipliers, one per output channel (empty for the last layer).
    pub multiplier: Span,
    /// i32 requantisation right shifts, one per output channel (empty for the last layer).
    pub shift: Span,
}

/// Where one layer's f32 data lies (valid when the blob has [`FLAG_FLOAT`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FloatSections {
    /// f32 weights, the same layout as the int8 ones.
    pub weights: Span,
    /// f32 biases.
    pub bias: Span,
}

/// Whether layer `index` requantises its output to int8 (every layer but the last).
pub const fn is_requantised(index: usize) -> bool {
    index + 1 < LAYER_COUNT
}

const fn span(offset: usize, len: usize) -> Span {
    Span { offset, len }
}

const fn int8_layout() -> [Int8Sections; LAYER_COUNT] {
    let empty = span(0, 0);
    let mut out = [Int8Sections {
        weights: empty,
        bias: empty,
        weight_scale: empty,
        multiplier: empty,
        shift: empty,
    }; LAYER_COUNT];
    let mut at = HEADER_LEN;
    let mut i = 0;
    while i < LAYER_COUNT {
        #[allow(clippy::indexing_slicing)]
        // const evaluation: an out-of-range index is a build error
        let layer = &LAYERS[i];
        let per_channel = 4 * layer.out_channels;
        let weights = span(at, layer.weight_len());
        let bias = span(weights.end(), per_channel);
        let weight_scale = span(bias.end(), per_channel);
        let rq_len = if is_requantised(i) { per_channel } else { 0 };
        let multiplier = span(weight_scale.end(), rq_len);
        let shift = span(multiplier.end(), rq_len);
        at = shift.end();
        #[allow(clippy::indexing_slicing)]
        // const evaluation: an out-of-range index is a build error
        {
            out[i] = Int8Sections {
                weights,
                bias,
                weight_scale,
                multiplier,
                shift,
            };
        }
        i += 1;
    }
    out
}

const fn float_layout() -> [FloatSections; LAYER_COUNT] {
    let empty = span(0, 0);
    let mut out = [FloatSections {
        weights: empty,
        bias: empty,
    }; LAYER_COUNT];
    let mut at = INT8_END;
    let mut i = 0;
    while i < LAYER_COUNT {
        #[allow(clippy::indexing_slicing)]
        // const evaluation: an out-of-range index is a build error
        let layer = &LAYERS[i];
        let weights = span(at, 4 * layer.weight_len());
        let bias = span(weights.end(), 4 * layer.out_channels);
        at = bias.end();
        #[allow(clippy::indexing_slicing)]
        // const evaluation: an out-of-range index is a build error
        {
            out[i] = FloatSections { weights, bias };
        }
        i += 1;
    }
    out
}

/// The int8 section of each layer, in order, starting at [`HEADER_LEN`].
pub const INT8: [Int8Sections; LAYER_COUNT] = int8_layout();
/// One past the int8 section.
#[allow(clippy::indexing_slicing)] // const evaluation: an out-of-range index is a build error
pub const INT8_END: usize = INT8[LAYER_COUNT - 1].shift.end();
/// The f32 section of each layer, in order, starting at [`INT8_END`] (present with [`FLAG_FLOAT`]).
pub const FLOAT: [FloatSections; LAYER_COUNT] = float_layout();
/// One past the f32 section.
#[allow(clippy::indexing_slicing)] // const evaluation: an out-of-range index is a build error
pub const FLOAT_END: usize = FLOAT[LAYER_COUNT - 1].bias.end();

/// Total blob length, CRC included.
pub const fn blob_len(has_float: bool) -> usize {
    if has_float {
        FLOAT_END + CRC_LEN
    } else {
        INT8_END + CRC_LEN
    }
}

/// Length of a blob without the f32 section (306 888 bytes).
pub const BLOB_LEN_INT8: usize = blob_len(false);
/// Length of a blob with the f32 section (1 493 328 bytes).
pub const BLOB_LEN_WITH_FLOAT: usize = blob_len(true);

const _: () = {
    assert!(HEADER_LEN == 180);
    assert!(BLOB_LEN_INT8 == 306_888);
    assert!(BLOB_LEN_WITH_FLOAT == 1_493_328);
    // The total length is stored as a u32.
    assert!(BLOB_LEN_WITH_FLOAT < u32::MAX as usize);
};
