//! A session over CAN or CAN FD through the `embedded-can` traits: ISO-TP
//! ([`crate::wire::isotp`]) carries one wire frame per message, on a pair of CAN identifiers
//! (host → OBU and OBU → host), with flow control both ways.
//!
//! Time stays outside: the link asks its caller to wait (`delay_us`) for the receiver's STmin,
//! and a lost flow control surfaces as the bus driver's receive error or timeout.

use embedded_can::blocking::Can;
use embedded_can::{Frame, Id};

use crate::config::MAX_FRAME;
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

/// The CAN side of a session.
pub struct CanLink {
    format: CanFormat,
    rx: Id,
    tx: Id,
    reassembler: Reassembler,
    aborted_seen: u32,
    out: [u8; MAX_FRAME],
}

impl CanLink {
    /// A link sending frames of `format` on `tx`, receiving the host's on `rx`, answering first
    /// frames with "send all, no gap".
    pub fn new(format: CanFormat, rx: Id, tx: Id) -> Self {
        CanLink {
            format,
            rx,
            tx,
            reassembler: Reassembler::new(),
            aborted_seen: 0,
            out: [0; MAX_FRAME],
        }
    }

    /// Ask the host for blocks of `block_size` frames at least `st_min` (raw STmin byte) apart.
    pub fn with_flow_control(mut self, block_size: u8, st_min: u8) -> Self {
        self.reassembler = Reassembler::with_flow_control(block_size, st_min);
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
        if frame.id() != self.rx || frame.is_remote_frame() {
            return Ok(());
        }
        let CanLink {
            format,
            rx,
            tx,
            reassembler,
            aborted_seen,
            out,
        } = self;
        let mut refused_while_sending = 0u32;
        let result = match reassembler.push(frame.data()) {
            Ok(Some(payload)) => {
                let (len, decoded) = (payload.len(), wire::decode(payload));
                let mut emit = |m: &WireMessage| -> Result<(), CanLinkError<C::Error>> {
                    send(
                        *format,
                        *rx,
                        *tx,
                        can,
                        out,
                        m,
                        delay_us,
                        &mut refused_while_sending,
                    )
                };
                match decoded {
                    Ok((message, used)) if used == len => session.on_message(message, &mut emit),
                    Ok((_, used)) => {
                        session.reject(&FrameError::TrailingBytes { unused: len - used });
                        Ok(())
                    }
                    Err(e) => {
                        session.reject(&e);
                        Ok(())
                    }
                }
            }
            Ok(None) => Ok(()),
            Err(_) => {
                session.reject_can_frame();
                Ok(())
            }
        };
        for _ in 0..refused_while_sending {
            session.reject_can_frame();
        }
        let aborted = reassembler.aborted();
        session.count_isotp_aborted(aborted.saturating_sub(*aborted_seen));
        *aborted_seen = aborted;
        if let Some(fc) = reassembler.flow_control_due() {
            transmit(can, *tx, fc.to_frame().bytes())?;
        }
        result
    }
}

fn transmit<C: Can>(can: &mut C, id: Id, data: &[u8]) -> Result<(), CanLinkError<C::Error>> {
    let frame = C::Frame::new(id, data).ok_or(CanLinkError::FrameRefused { len: data.len() })?;
    can.transmit(&frame).map_err(CanLinkError::Bus)
}

/// Frame `message`, segment it and send it, obeying the host's flow control. Frames from the
/// host other than flow control, while one is awaited, are dropped and counted.
#[allow(clippy::too_many_arguments)]
fn send<C: Can>(
    format: CanFormat,
    rx: Id,
    tx: Id,
    can: &mut C,
    out: &mut [u8; MAX_FRAME],
    message: &WireMessage,
    delay_us: &mut impl FnMut(u32),
    refused: &mut u32,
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
                transmit(can, tx, frame.bytes())?;
            }
            SendStep::AwaitFlowControl => {
                let f = can.receive().map_err(CanLinkError::Bus)?;
                if f.id() != rx || f.is_remote_frame() {
                    continue;
                }
                if f.data().first().is_some_and(|p| p >> 4 == 3) {
                    transfer
                        .on_flow_control(f.data())
                        .map_err(CanLinkError::FlowControl)?;
                } else {
                    *refused = refused.saturating_add(1);
                }
            }
            SendStep::Done => return Ok(()),
        }
    }
}
