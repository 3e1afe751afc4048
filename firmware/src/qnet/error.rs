//! Why a model blob was refused: one variant per check of the loader, each naming what and where.

use core::fmt;

use super::format::{MAGIC, VERSION};

/// What is wrong with one quantisation parameter.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum QuantIssue {
    /// A scale is NaN, infinite, zero or negative (the f32's bits).
    Scale {
        /// The stored f32's bit pattern.
        bits: u32,
    },
    /// A zero point outside the int8 range −128..=127.
    ZeroPoint {
        /// The stored value.
        found: i32,
    },
    /// A bias beyond ±2^30, which could overflow the int32 accumulator.
    Bias {
        /// The stored value.
        found: i32,
    },
    /// A requantisation multiplier that is not positive.
    Multiplier {
        /// The stored value.
        found: i32,
    },
    /// A requantisation right shift outside 0..=62.
    Shift {
        /// The stored value.
        found: i32,
    },
    /// fc2's output channels have different weight scales, so their int32 accumulators (which
    /// the decision compares) would not be comparable.
    OutputScalesDiffer {
        /// Channel 0's weight scale, f32 bits.
        first_bits: u32,
        /// This channel's weight scale, f32 bits.
        bits: u32,
    },
    /// `multiplier / 2^shift` disagrees with `input scale × weight scale / output scale`.
    MultiplierDisagrees {
        /// The stored multiplier.
        multiplier: i32,
        /// The stored shift.
        shift: i32,
    },
}

/// Why a model blob was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum BlobError {
    /// The blob is shorter than its header or than the length its header implies.
    Truncated {
        /// Bytes needed.
        needed: usize,
        /// Bytes given.
        found: usize,
    },
    /// The first four bytes are not `CIVQ`.
    BadMagic {
        /// The first four bytes found.
        found: [u8; 4],
    },
    /// A format version this firmware does not read.
    UnsupportedVersion {
        /// The stored version.
        found: u16,
    },
    /// Flag bits this version does not know.
    UnknownFlags {
        /// The stored flags.
        found: u16,
    },
    /// A dimension differs from the compiled architecture.
    ShapeMismatch {
        /// `"input"` or the layer's name (`"conv1"` … `"fc2"`).
        layer: &'static str,
        /// The field (`"planes"`, `"out_channels"`, …).
        what: &'static str,
        /// The compiled value.
        expected: u32,
        /// The stored value.
        found: u32,
    },
    /// The header's total length disagrees with the length its flags imply.
    LengthFieldMismatch {
        /// The stored total length.
        stored: u32,
        /// The length of a blob with these flags.
        expected: u32,
    },
    /// The blob is longer than its header says.
    TrailingBytes {
        /// The length the header implies.
        expected: usize,
        /// The length given.
        found: usize,
    },
    /// The CRC-32 over everything before it does not match.
    BadCrc {
        /// The CRC stored in the last four bytes.
        stored: u32,
        /// The CRC computed over the rest.
        computed: u32,
    },
    /// A quantisation parameter is out of its valid range.
    BadQuantisation {
        /// The tensor or layer (`"input"`, `"conv1"`, …).
        layer: &'static str,
        /// The output channel, for per-channel parameters.
        channel: Option<u16>,
        /// What is wrong.
        issue: QuantIssue,
    },
    /// A weight or bias of the f32 section is NaN or infinite.
    NonFiniteFloat {
        /// The layer.
        layer: &'static str,
        /// `"weights"` or `"bias"`.
        part: &'static str,
        /// Index of the value within that part.
        index: u32,
    },
}

impl fmt::Display for QuantIssue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            QuantIssue::Scale { bits } => write!(
                f,
                "scale {} (bits {bits:#010x}) is not a finite positive number",
                f32::from_bits(bits)
            ),
            QuantIssue::ZeroPoint { found } => {
                write!(f, "zero point {found} is outside the int8 range -128..=127")
            }
            QuantIssue::Bias { found } => {
                write!(
                    f,
                    "bias {found} is beyond +-2^30 and could overflow the int32 accumulator"
                )
            }
            QuantIssue::Multiplier { found } => {
                write!(f, "requantisation multiplier {found} is not positive")
            }
            QuantIssue::Shift { found } => {
                write!(f, "requantisation shift {found} is outside 0..=62")
            }
            QuantIssue::OutputScalesDiffer { first_bits, bits } => write!(
                f,
                "weight scale {} differs from channel 0's {}; the Q-value accumulators must \
                 share one scale",
                f32::from_bits(bits),
                f32::from_bits(first_bits)
            ),
            QuantIssue::MultiplierDisagrees { multiplier, shift } => write!(
                f,
                "multiplier {multiplier} / 2^{shift} disagrees with input scale x weight scale / \
                 output scale"
            ),
        }
    }
}

impl fmt::Display for BlobError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            BlobError::Truncated { needed, found } => write!(
                f,
                "model blob truncated: {found} bytes, the header implies {needed}; the file was cut \
                 short in copying or export - write it again"
            ),
            BlobError::BadMagic { found } => write!(
                f,
                "not a CIVS model blob: starts with {found:02x?}, expected {:02x?} (\"CIVQ\"); \
                 check the path",
                MAGIC
            ),
            BlobError::UnsupportedVersion { found } => write!(
                f,
                "model blob format version {found}, this firmware reads version {VERSION}; \
                 re-export the model with a matching civs-model"
            ),
            BlobError::UnknownFlags { found } => write!(
                f,
                "model blob flags {found:#06x} set bits this firmware does not know; re-export \
                 the model with a matching civs-model"
            ),
            BlobError::ShapeMismatch { layer, what, expected, found } => write!(
                f,
                "model blob architecture differs from the firmware's: {layer}.{what} is {found}, \
                 the firmware is built for {expected}; export a model of this architecture"
            ),
            BlobError::LengthFieldMismatch { stored, expected } => write!(
                f,
                "model blob header says {stored} bytes, but its flags imply {expected}; the header \
                 is corrupt"
            ),
            BlobError::TrailingBytes { expected, found } => write!(
                f,
                "model blob has {found} bytes, {} more than the {expected} its header implies; \
                 something was appended to the file",
                found.saturating_sub(expected)
            ),
            BlobError::BadCrc { stored, computed } => write!(
                f,
                "model blob CRC-32 mismatch: stored {stored:#010x}, computed {computed:#010x}; \
                 the file is corrupt - write it again"
            ),
            BlobError::BadQuantisation { layer, channel, issue } => {
                write!(f, "model blob quantisation of {layer}")?;
                if let Some(c) = channel {
                    write!(f, " channel {c}")?;
                }
                write!(f, ": {issue}; the quantiser that wrote it is faulty")
            }
            BlobError::NonFiniteFloat { layer, part, index } => write!(
                f,
                "model blob f32 section: {layer} {part}[{index}] is NaN or infinite; the float \
                 model that was exported has diverged"
            ),
        }
    }
}

impl core::error::Error for QuantIssue {}

impl core::error::Error for BlobError {}
