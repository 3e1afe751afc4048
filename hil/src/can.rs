//! The host's end of ISO-TP over CAN (any `embedded-can` bus: the in-memory [`crate::bus`] in
//! tests, SocketCAN on Linux), and the OBU's SocketCAN loop.

use embedded_can::blocking::Can;
use embedded_can::{Frame, Id};

use civs_firmware::config::MAX_FRAME;
use civs_firmware::wire::isotp::{CanFormat, IsoTpError, Reassembler, SendStep, Transfer};
use civs_firmware::wire::{self, FrameError, WireMessage};

/// Why a host-side ISO-TP exchange failed.
#[derive(Debug, thiserror::Error)]
pub enum CanHostError<E: std::fmt::Debug> {
    /// The bus failed or timed out.
    #[error("CAN bus: {0:?}")]
    Bus(E),
    /// ISO-TP refused a frame or the flow control.
    #[error(transparent)]
    IsoTp(#[from] IsoTpError),
    /// A reassembled message is not a wire frame.
    #[error(transparent)]
    Frame(#[from] FrameError),
    /// A message could not be framed or segmented.
    #[error("cannot send: {0}")]
    Send(String),
}

/// The host's ISO-TP end: sends on `tx`, receives on `rx`.
pub struct IsoTpHost {
    format: CanFormat,
    rx: Id,
    tx: Id,
    reassembler: Reassembler,
}

impl IsoTpHost {
    /// A host end sending `format` frames on `tx` and receiving the OBU's on `rx`.
    pub fn new(format: CanFormat, rx: Id, tx: Id) -> Self {
        IsoTpHost {
            format,
            rx,
            tx,
            reassembler: Reassembler::new(),
        }
    }

    /// Send one message, waiting for the OBU's flow control (STmin honoured by sleeping).
    pub fn send<C: Can>(
        &mut self,
        can: &mut C,
        message: &WireMessage,
    ) -> Result<(), CanHostError<C::Error>> {
        let mut out = vec![0u8; MAX_FRAME];
        let len = wire::encode(message, &mut out).map_err(|e| CanHostError::Send(e.to_string()))?;
        out.truncate(len);
        let mut t =
            Transfer::new(self.format, &out).map_err(|e| CanHostError::Send(e.to_string()))?;
        loop {
            match t.next_step() {
                SendStep::Frame { frame, gap_us } => {
                    if gap_us > 0 {
                        std::thread::sleep(std::time::Duration::from_micros(u64::from(gap_us)));
                    }
                    let f = C::Frame::new(self.tx, frame.bytes())
                        .ok_or_else(|| CanHostError::Send("frame refused by the driver".into()))?;
                    can.transmit(&f).map_err(CanHostError::Bus)?;
                }
                SendStep::AwaitFlowControl => {
                    let f = can.receive().map_err(CanHostError::Bus)?;
                    if f.id() == self.rx && f.data().first().is_some_and(|p| p >> 4 == 3) {
                        t.on_flow_control(f.data())?;
                    }
                }
                SendStep::Done => return Ok(()),
            }
        }
    }

    /// Receive the next complete message from the OBU, answering its first frames with flow
    /// control.
    pub fn receive<C: Can>(&mut self, can: &mut C) -> Result<WireMessage, CanHostError<C::Error>> {
        loop {
            let f = can.receive().map_err(CanHostError::Bus)?;
            if f.id() != self.rx {
                continue;
            }
            let done = match self.reassembler.push(f.data()) {
                Ok(Some(payload)) => Some(wire::decode(payload).map(|(m, _)| m)),
                Ok(None) => None,
                Err(e) => return Err(e.into()),
            };
            if let Some(fc) = self.reassembler.flow_control_due() {
                let fc = C::Frame::new(self.tx, fc.to_frame().bytes())
                    .ok_or_else(|| CanHostError::Send("frame refused by the driver".into()))?;
                can.transmit(&fc).map_err(CanHostError::Bus)?;
            }
            if let Some(m) = done {
                return Ok(m?);
            }
        }
    }
}
