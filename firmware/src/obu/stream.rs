//! A session over a byte stream (a serial line, TCP), through the `embedded-io` traits: frames
//! back to back, found again after garbage by [`StreamDecoder`].

use embedded_io::{Read, Write};

use crate::config::MAX_FRAME;
use crate::wire::{self, EncodeError, StreamDecoder, WireMessage};

use super::Session;

/// Bytes read from the stream per [`StreamLink::poll`].
pub const READ_CHUNK: usize = 256;

/// Why a stream link stopped.
#[derive(Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum StreamError<R, W> {
    /// Reading failed.
    Read(R),
    /// Writing a reply failed.
    Write(W),
    /// The peer closed the stream (a read returned 0 bytes).
    Closed,
    /// A reply could not be framed (a firmware bug: every reply fits a frame).
    Encode(EncodeError),
}

impl<R: core::fmt::Debug, W: core::fmt::Debug> core::fmt::Display for StreamError<R, W> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            StreamError::Read(e) => write!(f, "reading the stream failed: {e:?}"),
            StreamError::Write(e) => write!(f, "writing a reply to the stream failed: {e:?}"),
            StreamError::Closed => write!(f, "the peer closed the stream"),
            StreamError::Encode(e) => write!(f, "a reply could not be framed: {e}"),
        }
    }
}

impl<R: core::fmt::Debug, W: core::fmt::Debug> core::error::Error for StreamError<R, W> {}

/// The stream side of a session: the frame decoder and a reply buffer.
pub struct StreamLink {
    decoder: StreamDecoder,
    out: [u8; MAX_FRAME],
}

impl Default for StreamLink {
    fn default() -> Self {
        Self::new()
    }
}

impl StreamLink {
    /// An idle link.
    pub const fn new() -> Self {
        StreamLink {
            decoder: StreamDecoder::new(),
            out: [0; MAX_FRAME],
        }
    }

    /// Read once from `reader` (blocking as the reader does), hand every complete frame to
    /// `session` and write its replies to `writer`. Returns the bytes read.
    pub fn poll<R: Read, W: Write, const B: usize, const C: usize>(
        &mut self,
        session: &mut Session<'_, B, C>,
        reader: &mut R,
        writer: &mut W,
    ) -> Result<usize, StreamError<R::Error, W::Error>> {
        let mut chunk = [0u8; READ_CHUNK];
        let n = reader.read(&mut chunk).map_err(StreamError::Read)?;
        if n == 0 {
            return Err(StreamError::Closed);
        }
        let mut rest = chunk.get(..n).unwrap_or(&[]);
        let out = &mut self.out;
        let mut emit = |m: &WireMessage| -> Result<(), StreamError<R::Error, W::Error>> {
            let len = wire::encode(m, out).map_err(StreamError::Encode)?;
            writer
                .write_all(out.get(..len).unwrap_or(&[]))
                .map_err(StreamError::Write)
        };
        while !rest.is_empty() {
            let took = self.decoder.feed(rest);
            rest = rest.get(took..).unwrap_or(&[]);
            let mut progressed = took > 0;
            while let Some(next) = self.decoder.poll() {
                progressed = true;
                match next {
                    Ok(message) => session.on_message(message, &mut emit)?,
                    Err(e) => session.reject(&e),
                }
            }
            if !progressed {
                // Cannot happen (a full buffer always holds a whole frame or an error), but a
                // stuck decoder must not spin: the rest of the chunk is dropped.
                break;
            }
        }
        writer.flush().map_err(StreamError::Write)?;
        Ok(n)
    }
}
