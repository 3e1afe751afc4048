//! One frame: magic, version, length, postcard payload, CRC-32 (layout in `FORMAT.md`).

use crate::config::{FRAME_HEADER, FRAME_TRAILER, MAX_PAYLOAD};
use crate::crc::crc32;

use super::message::WireMessage;

/// First byte of every frame.
pub const MAGIC: u8 = 0xC5;
/// Second byte of every frame: the wire format version this firmware speaks.
pub const WIRE_VERSION: u8 = 1;

/// Why bytes are not a frame.
#[derive(Clone, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum FrameError {
    /// Fewer bytes than the frame needs (`need` is known once the header is complete).
    Truncated {
        /// Bytes available.
        have: usize,
        /// Bytes the frame needs (at least).
        need: usize,
    },
    /// Byte 0 is not [`MAGIC`].
    BadMagic {
        /// The byte found.
        found: u8,
    },
    /// Byte 1 is not [`WIRE_VERSION`].
    UnsupportedVersion {
        /// The version found.
        found: u8,
    },
    /// The length field exceeds [`MAX_PAYLOAD`].
    TooLong {
        /// Payload length in the header.
        len: usize,
        /// Largest accepted.
        max: usize,
    },
    /// The CRC-32 does not match.
    BadCrc {
        /// CRC stored in the frame.
        stored: u32,
        /// CRC computed over header and payload.
        computed: u32,
    },
    /// The CRC matched but the payload is not a valid message.
    Postcard(postcard::Error),
    /// The message ended before the payload did.
    TrailingBytes {
        /// Payload bytes left over.
        unused: usize,
    },
}

/// Why a message could not be framed.
#[derive(Clone, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum EncodeError {
    /// The output buffer is too small for the frame.
    BufferTooSmall {
        /// Bytes the frame needs.
        need: usize,
        /// Bytes available.
        have: usize,
    },
    /// The payload exceeds [`MAX_PAYLOAD`].
    PayloadTooLong {
        /// Payload length.
        len: usize,
        /// Largest allowed.
        max: usize,
    },
    /// postcard refused the message.
    Postcard(postcard::Error),
}

/// Frame `message` into the start of `out`; returns the frame length.
pub fn encode(message: &WireMessage, out: &mut [u8]) -> Result<usize, EncodeError> {
    // `serialized_size` sits in `postcard::experimental` in 1.1 (pinned), stable in behaviour.
    let len = postcard::experimental::serialized_size(message).map_err(EncodeError::Postcard)?;
    if len > MAX_PAYLOAD {
        return Err(EncodeError::PayloadTooLong {
            len,
            max: MAX_PAYLOAD,
        });
    }
    let need = FRAME_HEADER + len + FRAME_TRAILER;
    let have = out.len();
    let Some(frame) = out.get_mut(..need) else {
        return Err(EncodeError::BufferTooSmall { need, have });
    };
    let (body, trailer) = frame.split_at_mut(FRAME_HEADER + len);
    let (header, payload) = body.split_at_mut(FRAME_HEADER);
    // MAX_PAYLOAD < 65 536, so the length fits the u16 field.
    let [lo, hi] = (len as u16).to_le_bytes();
    header.copy_from_slice(&[MAGIC, WIRE_VERSION, lo, hi]);
    postcard::to_slice(message, payload).map_err(EncodeError::Postcard)?;
    trailer.copy_from_slice(&crc32(body).to_le_bytes());
    Ok(need)
}

/// The total length of the frame starting at `bytes`, once its header is readable and valid.
pub fn frame_len(bytes: &[u8]) -> Result<usize, FrameError> {
    let magic = *bytes.first().ok_or(FrameError::Truncated {
        have: 0,
        need: FRAME_HEADER,
    })?;
    if magic != MAGIC {
        return Err(FrameError::BadMagic { found: magic });
    }
    let Some(&[_, version, lo, hi]) = bytes.get(..FRAME_HEADER) else {
        return Err(FrameError::Truncated {
            have: bytes.len(),
            need: FRAME_HEADER,
        });
    };
    if version != WIRE_VERSION {
        return Err(FrameError::UnsupportedVersion { found: version });
    }
    let len = usize::from(u16::from_le_bytes([lo, hi]));
    if len > MAX_PAYLOAD {
        return Err(FrameError::TooLong {
            len,
            max: MAX_PAYLOAD,
        });
    }
    Ok(FRAME_HEADER + len + FRAME_TRAILER)
}

/// Decode the frame at the start of `bytes`: the message and the bytes the frame took.
/// Bytes after the frame are left alone (the next frame, in a stream).
pub fn decode(bytes: &[u8]) -> Result<(WireMessage, usize), FrameError> {
    let total = frame_len(bytes)?;
    let Some(frame) = bytes.get(..total) else {
        return Err(FrameError::Truncated {
            have: bytes.len(),
            need: total,
        });
    };
    let (body, trailer) = frame.split_at(total - FRAME_TRAILER);
    let stored = u32::from_le_bytes(trailer.try_into().unwrap_or([0; 4]));
    let computed = crc32(body);
    if stored != computed {
        return Err(FrameError::BadCrc { stored, computed });
    }
    let payload = body.get(FRAME_HEADER..).unwrap_or(&[]);
    let (message, rest) =
        postcard::take_from_bytes::<WireMessage>(payload).map_err(FrameError::Postcard)?;
    if !rest.is_empty() {
        return Err(FrameError::TrailingBytes { unused: rest.len() });
    }
    Ok((message, total))
}

impl core::fmt::Display for FrameError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            FrameError::Truncated { have, need } => write!(
                f,
                "wire frame truncated: {have} bytes, the frame needs {need}; it was cut short on \
                 the way"
            ),
            FrameError::BadMagic { found } => write!(
                f,
                "not a wire frame: byte 0 is {found:#04x}, expected {MAGIC:#04x}"
            ),
            FrameError::UnsupportedVersion { found } => write!(
                f,
                "wire format version {found}, this firmware speaks version {WIRE_VERSION}; \
                 update the peer"
            ),
            FrameError::TooLong { len, max } => write!(
                f,
                "wire frame payload length {len} exceeds the largest accepted ({max} bytes)"
            ),
            FrameError::BadCrc { stored, computed } => write!(
                f,
                "wire frame CRC-32 mismatch: stored {stored:#010x}, computed {computed:#010x}; \
                 the frame was corrupted on the way"
            ),
            FrameError::Postcard(e) => {
                write!(f, "wire frame payload is not a message (postcard: {e})")
            }
            FrameError::TrailingBytes { unused } => write!(
                f,
                "wire frame payload has {unused} bytes after its message; the length field is \
                 wrong"
            ),
        }
    }
}

// postcard's error implements `core::error::Error` only with its `std` feature, so the
// `Postcard` variant carries it in its message rather than as a source.
impl core::error::Error for FrameError {}

impl core::fmt::Display for EncodeError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            EncodeError::BufferTooSmall { need, have } => write!(
                f,
                "output buffer of {have} bytes is too small for a {need}-byte wire frame"
            ),
            EncodeError::PayloadTooLong { len, max } => write!(
                f,
                "message of {len} bytes exceeds the largest wire payload ({max} bytes)"
            ),
            EncodeError::Postcard(e) => write!(f, "postcard could not encode the message: {e}"),
        }
    }
}

impl core::error::Error for EncodeError {}
