//! Frames from a byte stream (a serial line, a TCP socket, reassembled CAN): bytes in, messages
//! out, resynchronising on the next [`MAGIC`] byte after garbage or a damaged frame.

use heapless::Vec;

use crate::config::MAX_FRAME;

use super::frame::{decode, frame_len, FrameError, MAGIC};
use super::message::WireMessage;

/// A fixed-capacity stream decoder ([`MAX_FRAME`] bytes of buffer).
///
/// Use: `feed` bytes, then `poll` until it returns `None`; repeat while input remains.
/// Every error is reported once and followed by a resynchronisation:
/// - bytes before a [`MAGIC`] byte: [`FrameError::BadMagic`], then skipped up to the next magic;
/// - a bad version, length or CRC: the error, then the magic byte is dropped and the scan
///   restarts at the next magic (a real frame may start inside the damaged one);
/// - a payload postcard rejects under a good CRC: the error, then the whole frame is skipped
///   (its length field was right).
#[derive(Clone, Debug, Default)]
pub struct StreamDecoder {
    buf: Vec<u8, MAX_FRAME>,
}

impl StreamDecoder {
    /// An empty decoder.
    pub const fn new() -> Self {
        StreamDecoder { buf: Vec::new() }
    }

    /// Take as many bytes of `input` as the buffer has room for; returns how many were taken.
    /// The buffer always has room after `poll` has returned `None`.
    pub fn feed(&mut self, input: &[u8]) -> usize {
        let room = self.buf.capacity() - self.buf.len();
        let take = input.get(..room.min(input.len())).unwrap_or(&[]);
        // Cannot fail: `take` fits the room left.
        let _ = self.buf.extend_from_slice(take);
        take.len()
    }

    /// Bytes buffered and not yet decoded.
    pub fn buffered(&self) -> usize {
        self.buf.len()
    }

    /// The next message or error in the buffered bytes; `None` when more bytes are needed.
    pub fn poll(&mut self) -> Option<Result<WireMessage, FrameError>> {
        let total = match frame_len(&self.buf) {
            Ok(total) => total,
            Err(FrameError::Truncated { .. }) => return None,
            Err(e @ FrameError::BadMagic { .. }) => {
                self.skip_to_magic(0);
                return Some(Err(e));
            }
            Err(e) => {
                self.skip_to_magic(1);
                return Some(Err(e));
            }
        };
        if self.buf.len() < total {
            return None;
        }
        match decode(&self.buf) {
            Ok((message, used)) => {
                self.drop_front(used);
                Some(Ok(message))
            }
            Err(e @ (FrameError::Postcard(_) | FrameError::TrailingBytes { .. })) => {
                self.drop_front(total);
                Some(Err(e))
            }
            Err(e) => {
                self.skip_to_magic(1);
                Some(Err(e))
            }
        }
    }

    /// Drop bytes from index `from` on until the buffer starts with a magic byte (or is empty).
    fn skip_to_magic(&mut self, from: usize) {
        let rest = self.buf.get(from..).unwrap_or(&[]);
        let at = rest
            .iter()
            .position(|&b| b == MAGIC)
            .map_or(self.buf.len(), |p| p + from);
        self.drop_front(at);
    }

    fn drop_front(&mut self, n: usize) {
        let n = n.min(self.buf.len());
        self.buf.copy_within(n.., 0);
        self.buf.truncate(self.buf.len() - n);
    }
}
