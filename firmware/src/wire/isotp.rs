//! ISO-TP-style segmentation (ISO 15765-2, CAN FD addressing) of one wire frame into 64-byte
//! CAN FD frames, and its reassembly.
//!
//! Protocol control information (PCI), first byte(s) of every CAN FD frame:
//! - **Single frame**, payload ≤ 7 bytes: `0x0L`, then L bytes (CAN_DL 8);
//!   payload 8..=62 bytes: `0x00, L`, then L bytes (the CAN FD escape form);
//! - **First frame**, payload 63..=4095 bytes: `0x1H, LL` (12-bit length `H·256 + LL`), then the
//!   first 62 payload bytes;
//! - **Consecutive frame**: `0x2N`, sequence number N = 1, 2, …, 15, 0, 1, …, then up to 63 bytes.
//!
//! The last frame is padded with `0xCC` to the next valid CAN FD data length (0..=8, 12, 16, 20,
//! 24, 32, 48, 64). Flow control is not used (block size 0, STmin 0): the receiver takes a whole
//! message without pauses, and flow-control frames (`0x3_`) are ignored. A single or first frame
//! arriving during an unfinished reception aborts it and starts the new message, as ISO 15765-2
//! prescribes.

use heapless::Vec;

use crate::config::MAX_FRAME;

/// The CAN FD frame size used (the largest CAN FD data length).
pub const CAN_FD_LEN: usize = 64;
/// Padding byte of the last frame.
pub const PADDING: u8 = 0xCC;
/// Largest payload of a single frame.
pub const SINGLE_MAX: usize = CAN_FD_LEN - 2;
/// Largest payload length a first frame's 12-bit field can carry.
pub const FIRST_FRAME_MAX_LEN: usize = 0x0FFF;
/// Valid CAN FD data lengths.
pub const VALID_LENGTHS: [usize; 16] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64];

/// One CAN FD frame's data field.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CanFdData {
    len: usize,
    data: [u8; CAN_FD_LEN],
}

impl CanFdData {
    /// The data bytes (a valid CAN FD length).
    pub fn bytes(&self) -> &[u8] {
        self.data.get(..self.len).unwrap_or(&self.data)
    }
}

/// Why a payload cannot be segmented.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SegmentError {
    /// An empty payload (ISO 15765-2 has no zero-length single frame).
    Empty,
    /// Longer than a first frame's 12-bit length field.
    TooLong {
        /// Payload length.
        len: usize,
        /// Largest segmentable.
        max: usize,
    },
}

/// Iterator over the CAN FD frames of one payload.
#[derive(Clone, Debug)]
pub struct Segmenter<'p> {
    payload: &'p [u8],
    offset: usize,
    seq: u8,
    done: bool,
}

/// Segment `payload` (usually one wire frame) into CAN FD frames.
pub fn segment(payload: &[u8]) -> Result<Segmenter<'_>, SegmentError> {
    if payload.is_empty() {
        return Err(SegmentError::Empty);
    }
    if payload.len() > FIRST_FRAME_MAX_LEN {
        return Err(SegmentError::TooLong {
            len: payload.len(),
            max: FIRST_FRAME_MAX_LEN,
        });
    }
    Ok(Segmenter {
        payload,
        offset: 0,
        seq: 0,
        done: false,
    })
}

impl Iterator for Segmenter<'_> {
    type Item = CanFdData;

    fn next(&mut self) -> Option<CanFdData> {
        if self.done {
            return None;
        }
        let n = self.payload.len();
        let rest = self.payload.get(self.offset..).unwrap_or(&[]);
        let (pci, take): (&[u8], usize) = if self.offset == 0 && n <= 7 {
            (&[n as u8], n)
        } else if self.offset == 0 && n <= SINGLE_MAX {
            (&[0x00, n as u8], n)
        } else if self.offset == 0 {
            (&[0x10 | (n >> 8) as u8, (n & 0xFF) as u8], SINGLE_MAX)
        } else {
            (&[0x20 | self.seq], (CAN_FD_LEN - 1).min(rest.len()))
        };
        let body = rest.get(..take).unwrap_or(rest);
        let mut data = [PADDING; CAN_FD_LEN];
        let used = pci.len() + body.len();
        for (d, s) in data.iter_mut().zip(pci.iter().chain(body)) {
            *d = *s;
        }
        self.offset += body.len();
        self.seq = (self.seq + 1) & 0x0F;
        self.done = self.offset >= n;
        let len = VALID_LENGTHS
            .iter()
            .copied()
            .find(|&l| l >= used)
            .unwrap_or(CAN_FD_LEN);
        Some(CanFdData { len, data })
    }
}

/// Why a CAN FD frame was refused by the [`Reassembler`] (the reception in progress is dropped).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum IsoTpError {
    /// A frame with no data bytes.
    Empty,
    /// The PCI type nibble is not 0, 1, 2 or 3.
    UnknownPci {
        /// The first byte.
        pci: u8,
    },
    /// A single frame's length is 0, longer than the frame, or (escape form) ≤ 7 or > 62.
    BadSingleLength {
        /// The length field.
        len: usize,
    },
    /// A first frame shorter than 64 bytes, or announcing ≤ 62 bytes (a single frame's job).
    BadFirstFrame {
        /// The length field.
        len: usize,
    },
    /// A first frame announcing more than the reassembly buffer holds.
    TooLong {
        /// The length field.
        len: usize,
        /// Capacity.
        max: usize,
    },
    /// A consecutive frame with no reception in progress.
    UnexpectedConsecutive,
    /// A consecutive frame out of sequence.
    WrongSequence {
        /// Sequence number expected.
        expected: u8,
        /// Sequence number found.
        found: u8,
    },
}

/// Reassembles CAN FD frames into payloads of up to [`MAX_FRAME`] bytes.
#[derive(Clone, Debug, Default)]
pub struct Reassembler {
    buf: Vec<u8, MAX_FRAME>,
    expected: usize,
    next_seq: u8,
    receiving: bool,
    aborted: u32,
}

impl Reassembler {
    /// An idle reassembler.
    pub const fn new() -> Self {
        Reassembler {
            buf: Vec::new(),
            expected: 0,
            next_seq: 0,
            receiving: false,
            aborted: 0,
        }
    }

    /// Receptions abandoned because a new single or first frame arrived.
    pub fn aborted(&self) -> u32 {
        self.aborted
    }

    /// Take one CAN FD frame's data; returns the payload when this frame completes it.
    pub fn push(&mut self, frame: &[u8]) -> Result<Option<&[u8]>, IsoTpError> {
        let &pci = frame.first().ok_or(IsoTpError::Empty)?;
        match pci >> 4 {
            0 => self.single(frame).map(Some),
            1 => self.first(frame).map(|()| None),
            2 => self.consecutive(pci & 0x0F, frame.get(1..).unwrap_or(&[])),
            3 => Ok(None),
            _ => {
                self.receiving = false;
                Err(IsoTpError::UnknownPci { pci })
            }
        }
    }

    fn start_new(&mut self) {
        if self.receiving {
            self.aborted = self.aborted.saturating_add(1);
        }
        self.receiving = false;
        self.buf.clear();
    }

    fn single(&mut self, frame: &[u8]) -> Result<&[u8], IsoTpError> {
        self.start_new();
        let &pci = frame.first().ok_or(IsoTpError::Empty)?;
        let (len, start) = if pci & 0x0F != 0 {
            (usize::from(pci & 0x0F), 1)
        } else {
            let len = usize::from(*frame.get(1).ok_or(IsoTpError::BadSingleLength { len: 0 })?);
            if len <= 7 || len > SINGLE_MAX {
                return Err(IsoTpError::BadSingleLength { len });
            }
            (len, 2)
        };
        let data = frame
            .get(start..start + len)
            .ok_or(IsoTpError::BadSingleLength { len })?;
        // Cannot fail: len ≤ 62 < MAX_FRAME.
        let _ = self.buf.extend_from_slice(data);
        Ok(&self.buf)
    }

    fn first(&mut self, frame: &[u8]) -> Result<(), IsoTpError> {
        self.start_new();
        let (&b0, &b1) = match (frame.first(), frame.get(1)) {
            (Some(b0), Some(b1)) => (b0, b1),
            _ => return Err(IsoTpError::BadFirstFrame { len: 0 }),
        };
        let len = usize::from(b0 & 0x0F) << 8 | usize::from(b1);
        if frame.len() != CAN_FD_LEN || len <= SINGLE_MAX {
            return Err(IsoTpError::BadFirstFrame { len });
        }
        if len > MAX_FRAME {
            return Err(IsoTpError::TooLong {
                len,
                max: MAX_FRAME,
            });
        }
        let _ = self.buf.extend_from_slice(frame.get(2..).unwrap_or(&[]));
        self.expected = len;
        self.next_seq = 1;
        self.receiving = true;
        Ok(())
    }

    fn consecutive(&mut self, seq: u8, data: &[u8]) -> Result<Option<&[u8]>, IsoTpError> {
        if !self.receiving {
            return Err(IsoTpError::UnexpectedConsecutive);
        }
        if seq != self.next_seq {
            let expected = self.next_seq;
            self.receiving = false;
            return Err(IsoTpError::WrongSequence {
                expected,
                found: seq,
            });
        }
        let want = (self.expected - self.buf.len()).min(data.len());
        // Cannot fail: buf.len() + want ≤ expected ≤ MAX_FRAME.
        let _ = self.buf.extend_from_slice(data.get(..want).unwrap_or(&[]));
        self.next_seq = (self.next_seq + 1) & 0x0F;
        if self.buf.len() >= self.expected {
            self.receiving = false;
            return Ok(Some(&self.buf));
        }
        Ok(None)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seven_bytes_is_a_classic_single_frame() {
        let frames: [CanFdData; 1] = {
            let mut s = segment(b"1234567").unwrap();
            [s.next().unwrap()]
        };
        assert_eq!(frames[0].bytes(), b"\x071234567");
    }

    #[test]
    fn sixty_three_bytes_need_a_first_and_one_consecutive_frame() {
        let payload: [u8; 63] = core::array::from_fn(|i| i as u8);
        let frames: Vec<CanFdData, 4> = segment(&payload).unwrap().collect();
        assert_eq!(frames.len(), 2);
        assert_eq!(&frames[0].bytes()[..2], &[0x10, 63]);
        // One byte left: PCI 0x21 + 1 byte = 2 bytes, a valid CAN FD length.
        assert_eq!(frames[1].bytes(), &[0x21, 62]);
        let mut r = Reassembler::new();
        assert_eq!(r.push(frames[0].bytes()), Ok(None));
        assert_eq!(r.push(frames[1].bytes()), Ok(Some(&payload[..])));
    }
}
