//! ISO-TP (ISO 15765-2, normal addressing) segmentation of one wire frame into CAN frames, and
//! its reassembly, over classic CAN (8-byte frames) and CAN FD (64-byte frames).
//!
//! Protocol control information (PCI), the first byte(s) of every CAN frame; `TX_DL` is the
//! sender's frame size (8 or 64):
//! - **Single frame** (SF): payload ≤ 7 bytes: `0x0L`, then L bytes (CAN_DL ≤ 8); on CAN FD,
//!   payload 8..=62 bytes: `0x00, L`, then L bytes (the escaped length);
//! - **First frame** (FF): `0x1H, LL` (12-bit FF_DL `H·256 + LL`), then `TX_DL − 2` payload
//!   bytes (6 or 62); FF_DL is at least 8 on classic CAN and 63 on CAN FD (what a single frame
//!   cannot carry). FF_DL = 0 escapes to a 32-bit big-endian length in bytes 2..6 (for more than
//!   4095 bytes: read, never sent, as wire frames are at most 2312 bytes);
//! - **Consecutive frame** (CF): `0x2N`, N = 1, 2, …, 15, 0, 1, … (wrapping after 15), then
//!   `TX_DL − 1` payload bytes (7 or 63; fewer in the last);
//! - **Flow control** (FC), receiver → sender after a first frame and after every block:
//!   `0x3S, BS, STmin`: S = 0 continue to send, 1 wait, 2 overflow (abort); BS consecutive
//!   frames may follow before the next FC (0: all the rest); STmin is the least gap between two
//!   consecutive frames: `0x00..=0x7F` milliseconds, `0xF1..=0xF9` 100..=900 µs, other values
//!   reserved and read as 127 ms (ISO 15765-2 §9.6.5.4).
//!
//! Classic CAN frames are padded with `0xCC` to 8 bytes; CAN FD frames to the next valid CAN FD
//! data length (0..=8, 12, 16, 20, 24, 32, 48, 64). The receiver takes RX_DL from the first
//! frame's length. A single or first frame arriving during an unfinished reception aborts it and
//! starts the new message, as ISO 15765-2 prescribes.
//!
//! There are no clocks here: [`Transfer`] says when to wait for flow control and how long the
//! gap before a frame must be, and the driver (`crate::obu::can`, a host shim) waits.

use heapless::Vec;

use crate::config::MAX_FRAME;

/// The CAN FD frame size used (the largest CAN FD data length).
pub const CAN_FD_LEN: usize = 64;
/// The classic CAN frame size.
pub const CLASSIC_LEN: usize = 8;
/// Padding byte of short frames.
pub const PADDING: u8 = 0xCC;
/// Largest payload of a CAN FD single frame.
pub const SINGLE_MAX: usize = CAN_FD_LEN - 2;
/// Largest payload length a first frame's 12-bit field can carry.
pub const FIRST_FRAME_MAX_LEN: usize = 0x0FFF;
/// Valid CAN FD data lengths.
pub const VALID_LENGTHS: [usize; 16] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64];

/// Which CAN the frames travel on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CanFormat {
    /// Classic CAN: 8-byte frames (TX_DL 8).
    Classic,
    /// CAN FD: 64-byte frames (TX_DL 64).
    Fd,
}

impl CanFormat {
    /// TX_DL: the frame size the sender uses.
    pub const fn tx_dl(self) -> usize {
        match self {
            CanFormat::Classic => CLASSIC_LEN,
            CanFormat::Fd => CAN_FD_LEN,
        }
    }

    /// The CAN_DL a frame of `used` bytes goes out with (padding up to it).
    fn frame_len(self, used: usize) -> usize {
        match self {
            CanFormat::Classic => CLASSIC_LEN,
            CanFormat::Fd => VALID_LENGTHS
                .iter()
                .copied()
                .find(|&l| l >= used)
                .unwrap_or(CAN_FD_LEN),
        }
    }

    /// Largest single-frame payload.
    pub const fn single_max(self) -> usize {
        match self {
            CanFormat::Classic => 7,
            CanFormat::Fd => SINGLE_MAX,
        }
    }
}

/// One CAN frame's data field (up to 64 bytes).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CanFdData {
    len: usize,
    data: [u8; CAN_FD_LEN],
}

/// The data field of a classic or FD frame.
pub type CanData = CanFdData;

impl CanFdData {
    /// `pci` then `body`, padded to the CAN_DL `format` uses for that many bytes.
    fn build(format: CanFormat, pci: &[u8], body: &[u8]) -> Self {
        let mut data = [PADDING; CAN_FD_LEN];
        for (d, s) in data.iter_mut().zip(pci.iter().chain(body)) {
            *d = *s;
        }
        CanFdData {
            len: format.frame_len(pci.len() + body.len()),
            data,
        }
    }

    /// The data bytes (a valid CAN data length).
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

impl core::fmt::Display for SegmentError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            SegmentError::Empty => write!(f, "ISO-TP cannot carry an empty payload"),
            SegmentError::TooLong { len, max } => write!(
                f,
                "payload of {len} bytes is longer than an ISO-TP first frame carries ({max})"
            ),
        }
    }
}

impl core::error::Error for SegmentError {}

/// Iterator over the CAN frames of one payload, without flow control (what a receiver that
/// answers BS = 0, STmin = 0 gets); [`Transfer`] is the sender that obeys flow control.
#[derive(Clone, Debug)]
pub struct Segmenter<'p> {
    format: CanFormat,
    payload: &'p [u8],
    offset: usize,
    seq: u8,
    done: bool,
    last_was_first: bool,
}

/// Segment `payload` (usually one wire frame) into 64-byte CAN FD frames.
pub fn segment(payload: &[u8]) -> Result<Segmenter<'_>, SegmentError> {
    segment_for(CanFormat::Fd, payload)
}

/// Segment `payload` into frames of `format`.
pub fn segment_for(format: CanFormat, payload: &[u8]) -> Result<Segmenter<'_>, SegmentError> {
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
        format,
        payload,
        offset: 0,
        seq: 0,
        done: false,
        last_was_first: false,
    })
}

impl Segmenter<'_> {
    /// Whether the frame last returned was a first frame (a flow control is due before more).
    fn sent_first_frame(&self) -> bool {
        self.last_was_first
    }
}

impl Iterator for Segmenter<'_> {
    type Item = CanFdData;

    fn next(&mut self) -> Option<CanFdData> {
        if self.done {
            return None;
        }
        let n = self.payload.len();
        let tx_dl = self.format.tx_dl();
        let rest = self.payload.get(self.offset..).unwrap_or(&[]);
        let (pci, take): (&[u8], usize) = if self.offset == 0 && n <= 7 {
            (&[n as u8], n)
        } else if self.offset == 0 && n <= self.format.single_max() {
            (&[0x00, n as u8], n)
        } else if self.offset == 0 {
            (&[0x10 | (n >> 8) as u8, (n & 0xFF) as u8], tx_dl - 2)
        } else {
            (&[0x20 | self.seq], (tx_dl - 1).min(rest.len()))
        };
        let body = rest.get(..take).unwrap_or(rest);
        self.last_was_first = pci.first().is_some_and(|p| p >> 4 == 1);
        let frame = CanFdData::build(self.format, pci, body);
        self.offset += body.len();
        self.seq = (self.seq + 1) & 0x0F;
        self.done = self.offset >= n;
        Some(frame)
    }
}

/// FlowStatus of a flow-control frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FlowStatus {
    /// Continue to send (CTS).
    ContinueToSend,
    /// Wait for another flow control.
    Wait,
    /// The receiver cannot take the message: abort.
    Overflow,
}

/// A flow-control frame's content.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FlowControl {
    /// What the sender is to do.
    pub status: FlowStatus,
    /// Consecutive frames before the next flow control (0: the rest of the message).
    pub block_size: u8,
    /// The raw STmin byte (see [`FlowControl::st_min_us`]).
    pub st_min: u8,
}

impl FlowControl {
    /// Continue to send, all the rest, no gap: the receiver this firmware is by default.
    pub const SEND_ALL: FlowControl = FlowControl {
        status: FlowStatus::ContinueToSend,
        block_size: 0,
        st_min: 0,
    };

    /// The least gap between consecutive frames, microseconds (reserved values read as 127 ms).
    pub const fn st_min_us(&self) -> u32 {
        match self.st_min {
            ms @ 0x00..=0x7F => ms as u32 * 1000,
            us @ 0xF1..=0xF9 => (us as u32 - 0xF0) * 100,
            _ => 127_000,
        }
    }

    /// The frame, padded to 8 bytes.
    pub fn to_frame(&self) -> CanFdData {
        let s = match self.status {
            FlowStatus::ContinueToSend => 0,
            FlowStatus::Wait => 1,
            FlowStatus::Overflow => 2,
        };
        CanFdData::build(
            CanFormat::Classic,
            &[0x30 | s, self.block_size, self.st_min],
            &[],
        )
    }

    /// Read a flow-control frame.
    pub fn parse(frame: &[u8]) -> Result<FlowControl, IsoTpError> {
        let Some(&[pci, block_size, st_min]) = frame.get(..3) else {
            return Err(IsoTpError::BadFlowControl {
                pci: frame.first().copied().unwrap_or(0),
            });
        };
        let status = match pci {
            0x30 => FlowStatus::ContinueToSend,
            0x31 => FlowStatus::Wait,
            0x32 => FlowStatus::Overflow,
            _ => return Err(IsoTpError::BadFlowControl { pci }),
        };
        Ok(FlowControl {
            status,
            block_size,
            st_min,
        })
    }
}

/// Why a CAN frame was refused (a reception in progress is dropped).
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
    /// A first frame whose CAN_DL is not 8 or a CAN FD length above 8, or whose FF_DL a single
    /// frame of that size could carry.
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
    /// A consecutive frame before the last one shorter than RX_DL.
    ShortConsecutive {
        /// Its CAN_DL.
        len: usize,
        /// RX_DL of the reception.
        rx_dl: usize,
    },
    /// A flow-control frame with a reserved status, or shorter than 3 bytes.
    BadFlowControl {
        /// The first byte.
        pci: u8,
    },
    /// The receiver answered overflow: it cannot take the message.
    ReceiverOverflow,
    /// A flow control arrived when none was awaited, or another frame when one was.
    UnexpectedFlowControl,
}

impl core::fmt::Display for IsoTpError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            IsoTpError::Empty => write!(f, "ISO-TP: a CAN frame with no data"),
            IsoTpError::UnknownPci { pci } => {
                write!(
                    f,
                    "ISO-TP: PCI byte {pci:#04x} is no frame type (0x0_ to 0x3_)"
                )
            }
            IsoTpError::BadSingleLength { len } => {
                write!(
                    f,
                    "ISO-TP: single frame length {len} does not fit its frame"
                )
            }
            IsoTpError::BadFirstFrame { len } => write!(
                f,
                "ISO-TP: first frame of length {len} is malformed (its CAN_DL or a length a \
                 single frame carries)"
            ),
            IsoTpError::TooLong { len, max } => write!(
                f,
                "ISO-TP: first frame announces {len} bytes, more than the {max} this receiver \
                 holds"
            ),
            IsoTpError::UnexpectedConsecutive => {
                write!(f, "ISO-TP: consecutive frame with no message in progress")
            }
            IsoTpError::WrongSequence { expected, found } => write!(
                f,
                "ISO-TP: consecutive frame number {found}, expected {expected}: a frame was lost \
                 or reordered"
            ),
            IsoTpError::ShortConsecutive { len, rx_dl } => write!(
                f,
                "ISO-TP: consecutive frame of {len} bytes before the last one (RX_DL {rx_dl})"
            ),
            IsoTpError::BadFlowControl { pci } => {
                write!(f, "ISO-TP: flow control {pci:#04x} malformed or reserved")
            }
            IsoTpError::ReceiverOverflow => {
                write!(
                    f,
                    "ISO-TP: the receiver answered overflow; message abandoned"
                )
            }
            IsoTpError::UnexpectedFlowControl => {
                write!(f, "ISO-TP: a flow control out of turn")
            }
        }
    }
}

impl core::error::Error for IsoTpError {}

/// What a sender is to do next.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SendStep {
    /// Send this frame, at least `gap_us` microseconds after the previous one.
    Frame {
        /// The frame.
        frame: CanFdData,
        /// The least gap before it (the receiver's STmin), microseconds.
        gap_us: u32,
    },
    /// Wait for the receiver's flow control, then [`Transfer::on_flow_control`].
    AwaitFlowControl,
    /// The message is sent.
    Done,
}

/// The sending side of one message, obeying the receiver's flow control.
#[derive(Clone, Debug)]
pub struct Transfer<'p> {
    frames: Segmenter<'p>,
    awaiting: bool,
    /// Consecutive frames left in this block (`None`: no limit).
    block_left: Option<u8>,
    st_min_us: u32,
    first_of_block: bool,
}

impl<'p> Transfer<'p> {
    /// Send `payload` in frames of `format`.
    pub fn new(format: CanFormat, payload: &'p [u8]) -> Result<Self, SegmentError> {
        Ok(Transfer {
            frames: segment_for(format, payload)?,
            awaiting: false,
            block_left: None,
            st_min_us: 0,
            first_of_block: true,
        })
    }

    /// The next step.
    pub fn next_step(&mut self) -> SendStep {
        if self.awaiting {
            return SendStep::AwaitFlowControl;
        }
        if self.frames.done {
            return SendStep::Done;
        }
        if self.block_left == Some(0) {
            self.awaiting = true;
            return SendStep::AwaitFlowControl;
        }
        let Some(frame) = self.frames.next() else {
            return SendStep::Done;
        };
        let gap_us = if core::mem::take(&mut self.first_of_block) {
            0
        } else {
            self.st_min_us
        };
        if self.frames.sent_first_frame() {
            self.awaiting = true;
        } else if let Some(left) = &mut self.block_left {
            *left = left.saturating_sub(1);
        }
        SendStep::Frame { frame, gap_us }
    }

    /// The receiver's flow control, while [`SendStep::AwaitFlowControl`].
    pub fn on_flow_control(&mut self, frame: &[u8]) -> Result<(), IsoTpError> {
        if !self.awaiting {
            return Err(IsoTpError::UnexpectedFlowControl);
        }
        let fc = FlowControl::parse(frame)?;
        match fc.status {
            FlowStatus::Wait => Ok(()),
            FlowStatus::Overflow => {
                self.frames.done = true;
                self.awaiting = false;
                Err(IsoTpError::ReceiverOverflow)
            }
            FlowStatus::ContinueToSend => {
                self.awaiting = false;
                self.block_left = (fc.block_size > 0).then_some(fc.block_size);
                self.st_min_us = fc.st_min_us();
                self.first_of_block = true;
                Ok(())
            }
        }
    }
}

/// Reassembles CAN frames into payloads of up to [`MAX_FRAME`] bytes, and says when to send
/// flow control.
#[derive(Clone, Debug)]
pub struct Reassembler {
    buf: Vec<u8, MAX_FRAME>,
    expected: usize,
    next_seq: u8,
    receiving: bool,
    rx_dl: usize,
    aborted: u32,
    /// The flow control this receiver answers with.
    flow: FlowControl,
    /// Consecutive frames left before the next flow control (`None`: no limit).
    block_left: Option<u8>,
    due: Option<FlowControl>,
}

impl Default for Reassembler {
    fn default() -> Self {
        Self::new()
    }
}

impl Reassembler {
    /// An idle reassembler that answers first frames with [`FlowControl::SEND_ALL`].
    pub const fn new() -> Self {
        Self::with_flow_control(0, 0)
    }

    /// An idle reassembler that asks for blocks of `block_size` frames (0: all) at least
    /// `st_min` apart (the raw STmin byte).
    pub const fn with_flow_control(block_size: u8, st_min: u8) -> Self {
        Reassembler {
            buf: Vec::new(),
            expected: 0,
            next_seq: 0,
            receiving: false,
            rx_dl: CAN_FD_LEN,
            aborted: 0,
            flow: FlowControl {
                status: FlowStatus::ContinueToSend,
                block_size,
                st_min,
            },
            block_left: None,
            due: None,
        }
    }

    /// Receptions abandoned because a new single or first frame arrived.
    pub fn aborted(&self) -> u32 {
        self.aborted
    }

    /// The flow control to send now, if one is due (after a first frame, after each block, and
    /// an overflow after a first frame too long to take). Taken once.
    pub fn flow_control_due(&mut self) -> Option<FlowControl> {
        self.due.take()
    }

    /// Take one CAN frame's data; returns the payload when this frame completes it. Flow-control
    /// frames are not for a receiver and are ignored.
    pub fn push(&mut self, frame: &[u8]) -> Result<Option<&[u8]>, IsoTpError> {
        let &pci = frame.first().ok_or(IsoTpError::Empty)?;
        match pci >> 4 {
            0 => self.single(frame).map(Some),
            1 => self.first(frame).map(|()| None),
            2 => self.consecutive(pci & 0x0F, frame),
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
        self.due = None;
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
        let short = usize::from(b0 & 0x0F) << 8 | usize::from(b1);
        let (len, data_at) = if short == 0 {
            // The escape: a 32-bit big-endian length.
            let Some(&[a, b, c, d]) = frame.get(2..6) else {
                return Err(IsoTpError::BadFirstFrame { len: 0 });
            };
            (u32::from_be_bytes([a, b, c, d]) as usize, 6)
        } else {
            (short, 2)
        };
        let rx_dl = frame.len();
        let valid_dl =
            rx_dl == CLASSIC_LEN || (rx_dl > CLASSIC_LEN && VALID_LENGTHS.contains(&rx_dl));
        let min_len = if rx_dl == CLASSIC_LEN { 8 } else { rx_dl - 1 };
        if !valid_dl || len < min_len {
            return Err(IsoTpError::BadFirstFrame { len });
        }
        if len > MAX_FRAME {
            self.due = Some(FlowControl {
                status: FlowStatus::Overflow,
                block_size: 0,
                st_min: 0,
            });
            return Err(IsoTpError::TooLong {
                len,
                max: MAX_FRAME,
            });
        }
        // Cannot fail: at most 62 bytes.
        let _ = self
            .buf
            .extend_from_slice(frame.get(data_at..).unwrap_or(&[]));
        self.expected = len;
        self.next_seq = 1;
        self.receiving = true;
        self.rx_dl = rx_dl;
        self.block_left = (self.flow.block_size > 0).then_some(self.flow.block_size);
        self.due = Some(self.flow);
        Ok(())
    }

    fn consecutive(&mut self, seq: u8, frame: &[u8]) -> Result<Option<&[u8]>, IsoTpError> {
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
        let data = frame.get(1..).unwrap_or(&[]);
        let remaining = self.expected - self.buf.len();
        if data.len() < remaining && frame.len() < self.rx_dl {
            self.receiving = false;
            return Err(IsoTpError::ShortConsecutive {
                len: frame.len(),
                rx_dl: self.rx_dl,
            });
        }
        let want = remaining.min(data.len());
        // Cannot fail: buf.len() + want ≤ expected ≤ MAX_FRAME.
        let _ = self.buf.extend_from_slice(data.get(..want).unwrap_or(&[]));
        self.next_seq = (self.next_seq + 1) & 0x0F;
        if self.buf.len() >= self.expected {
            self.receiving = false;
            return Ok(Some(&self.buf));
        }
        if let Some(left) = &mut self.block_left {
            *left = left.saturating_sub(1);
            if *left == 0 {
                self.due = Some(self.flow);
                self.block_left = Some(self.flow.block_size);
            }
        }
        Ok(None)
    }
}
