//! A session over CAN or CAN FD through the `embedded-can` traits: ISO-TP
//! ([`crate::wire::isotp`]) carries one wire frame per message, on a pair of CAN identifiers
//! (host → OBU and OBU → host), with flow control both ways.
//!
//! Time stays outside: the link asks its caller to wait (`delay_us`) for the receiver's STmin,
//! and a lost flow control surfaces as the bus driver's receive error or timeout.

use embedded_can::blocking::Can;
use embedded_can::{Frame, Id};

use crate::config::MAX_FRAME;
use heapless::Vec;

use crate::wire::isotp::{CanFormat, IsoTpError, Reassembler, SegmentError, SendStep, Transfer};
use crate::wire::{self, EncodeError, FrameError, WireMessage};

use super::Session;

/// Why a CAN link stopped serving a frame.
#[derive(Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum CanLinkError<E> {
    /// The bus driver failed (or timed out waiting for a flow control).
    Bus(E),
    /// A reply could not be framed (a firmware bug).
    Encode(EncodeError),
    /// A reply could not be segmented (a firmware bug: wire frames fit ISO-TP).
    Segment(SegmentError),
    /// The driver refused to build a frame of this identifier and length.
    FrameRefused {
        /// Data bytes of the frame.
        len: usize,
    },
    /// The host's flow control stopped a reply.
    FlowControl(IsoTpError),
}

impl<E: core::fmt::Debug> core::fmt::Display for CanLinkError<E> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            CanLinkError::Bus(e) => write!(f, "CAN bus: {e:?}"),
            CanLinkError::Encode(e) => write!(f, "a reply could not be framed: {e}"),
            CanLinkError::Segment(e) => write!(f, "a reply could not be segmented: {e}"),
            CanLinkError::FrameRefused { len } => {
                write!(f, "the CAN driver refused a {len}-byte frame")
            }
            CanLinkError::FlowControl(e) => write!(f, "sending a reply: {e}"),
        }
    }
}

impl<E: core::fmt::Debug> core::error::Error for CanLinkError<E> {}

/// The receiving half: reassembly, its flow control, and a message completed while a reply was
/// being sent (handled right after it).
struct Rx {
    reassembler: Reassembler,
    pending: Vec<u8, MAX_FRAME>,
    has_pending: bool,
    /// Frames refused since the session was last told (reassembly errors, or a message that
    /// completed while another was still pending).
    refused: u32,
    aborted_seen: u32,
}

impl Rx {
    /// Take one data frame from the host (not a flow control).
    fn take<C: Can>(
        &mut self,
        can: &mut C,
        tx: Id,
        data: &[u8],
    ) -> Result<(), CanLinkError<C::Error>> {
        match self.reassembler.push(data) {
            Ok(Some(payload)) if !self.has_pending => {
                self.pending.clear();
                // Cannot fail: a reassembled payload is at most MAX_FRAME bytes.
                let _ = self.pending.extend_from_slice(payload);
                self.has_pending = true;
            }
            Ok(Some(_)) | Err(_) => self.refused = self.refused.saturating_add(1),
            Ok(None) => {}
        }
        if let Some(fc) = self.reassembler.flow_control_due() {
            transmit(can, tx, fc.to_frame().bytes())?;
        }
        Ok(())
    }

    /// Tell the session what was refused or abandoned since last time.
    fn report<const B: usize, const C: usize>(&mut self, session: &mut Session<'_, B, C>) {
        for _ in 0..core::mem::take(&mut self.refused) {
            session.reject_can_frame();
        }
        let aborted = self.reassembler.aborted();
        session.count_isotp_aborted(aborted.saturating_sub(self.aborted_seen));
        self.aborted_seen = aborted;
    }
}

/// The CAN side of a session: full duplex, so a host that sends its next message while a reply
/// is on its way loses nothing (its frames are reassembled while the OBU waits for the host's
/// flow control, and the message is handled right after the reply).
pub struct CanLink {
    format: CanFormat,
    rx_id: Id,
    tx_id: Id,
    rx: Rx,
    out: [u8; MAX_FRAME],
}

impl CanLink {
    /// A link sending frames of `format` on `tx`, receiving the host's on `rx`, answering first
    /// frames with "send all, no gap".
    pub fn new(format: CanFormat, rx: Id, tx: Id) -> Self {
        CanLink {
            format,
            rx_id: rx,
            tx_id: tx,
            rx: Rx {
                reassembler: Reassembler::new(),
                pending: Vec::new(),
                has_pending: false,
                refused: 0,
                aborted_seen: 0,
            },
            out: [0; MAX_FRAME],
        }
    }

    /// Ask the host for blocks of `block_size` frames at least `st_min` (raw STmin byte) apart.
    pub fn with_flow_control(mut self, block_size: u8, st_min: u8) -> Self {
        self.rx.reassembler = Reassembler::with_flow_control(block_size, st_min);
        self
    }

    /// Receive one CAN frame and act on it: reassemble, answer flow control, hand a complete
    /// wire frame to `session` and send its replies. Frames on other identifiers are ignored.
    pub fn poll<C: Can, const B: usize, const C2: usize>(
        &mut self,
        session: &mut Session<'_, B, C2>,
        can: &mut C,
        delay_us: &mut impl FnMut(u32),
    ) -> Result<(), CanLinkError<C::Error>> {
        let frame = can.receive().map_err(CanLinkError::Bus)?;
        if frame.id() != self.rx_id || frame.is_remote_frame() || is_flow_control(frame.data()) {
            // A flow control with no reply being sent is stray: ignored.
            return Ok(());
        }
        let CanLink {
            format,
            rx_id,
            tx_id,
            rx,
            out,
        } = self;
        let mut result = rx.take(can, *tx_id, frame.data());
        while result.is_ok() && rx.has_pending {
            rx.has_pending = false;
            let bytes = core::mem::take(&mut rx.pending);
            let mut emit = |m: &WireMessage| -> Result<(), CanLinkError<C::Error>> {
                send(*format, *rx_id, *tx_id, can, out, rx, m, delay_us)
            };
            result = match wire::decode(&bytes) {
                Ok((message, used)) if used == bytes.len() => {
                    session.on_message(message, &mut emit)
                }
                Ok((_, used)) => {
                    session.reject(&FrameError::TrailingBytes {
                        unused: bytes.len() - used,
                    });
                    Ok(())
                }
                Err(e) => {
                    session.reject(&e);
                    Ok(())
                }
            };
        }
        rx.report(session);
        result
    }
}

fn is_flow_control(data: &[u8]) -> bool {
    data.first().is_some_and(|p| p >> 4 == 3)
}

fn transmit<C: Can>(can: &mut C, id: Id, data: &[u8]) -> Result<(), CanLinkError<C::Error>> {
    let frame = C::Frame::new(id, data).ok_or(CanLinkError::FrameRefused { len: data.len() })?;
    can.transmit(&frame).map_err(CanLinkError::Bus)
}

/// Frame `message`, segment it and send it, obeying the host's flow control; the host's data
/// frames arriving meanwhile go to the receiving half.
#[allow(clippy::too_many_arguments)]
fn send<C: Can>(
    format: CanFormat,
    rx_id: Id,
    tx_id: Id,
    can: &mut C,
    out: &mut [u8; MAX_FRAME],
    rx: &mut Rx,
    message: &WireMessage,
    delay_us: &mut impl FnMut(u32),
) -> Result<(), CanLinkError<C::Error>> {
    let len = wire::encode(message, out).map_err(CanLinkError::Encode)?;
    let mut transfer =
        Transfer::new(format, out.get(..len).unwrap_or(&[])).map_err(CanLinkError::Segment)?;
    loop {
        match transfer.next_step() {
            SendStep::Frame { frame, gap_us } => {
                if gap_us > 0 {
                    delay_us(gap_us);
                }
                transmit(can, tx_id, frame.bytes())?;
            }
            SendStep::AwaitFlowControl => {
                let f = can.receive().map_err(CanLinkError::Bus)?;
                if f.id() != rx_id || f.is_remote_frame() {
                    continue;
                }
                if is_flow_control(f.data()) {
                    transfer
                        .on_flow_control(f.data())
                        .map_err(CanLinkError::FlowControl)?;
                } else {
                    rx.take(can, tx_id, f.data())?;
                }
            }
            SendStep::Done => return Ok(()),
        }
    }
}
