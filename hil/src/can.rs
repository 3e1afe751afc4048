//! The host's end of ISO-TP over CAN (any `embedded-can` bus: the in-memory [`crate::bus`] in
//! tests, SocketCAN on Linux), and the OBU's SocketCAN loop.

use std::collections::VecDeque;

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
    /// Messages completed while the host was sending (full duplex), oldest first.
    inbox: VecDeque<Result<WireMessage, FrameError>>,
}

impl IsoTpHost {
    /// A host end sending `format` frames on `tx` and receiving the OBU's on `rx`.
    pub fn new(format: CanFormat, rx: Id, tx: Id) -> Self {
        IsoTpHost {
            format,
            rx,
            tx,
            reassembler: Reassembler::new(),
            inbox: VecDeque::new(),
        }
    }

    /// Take one data frame from the OBU: reassemble, answer flow control, queue a complete
    /// message.
    fn take<C: Can>(&mut self, can: &mut C, data: &[u8]) -> Result<(), CanHostError<C::Error>> {
        let pushed = match self.reassembler.push(data) {
            Ok(Some(payload)) => Ok(Some(wire::decode(payload).map(|(m, _)| m))),
            Ok(None) => Ok(None),
            Err(e) => Err(e),
        };
        if let Some(fc) = self.reassembler.flow_control_due() {
            let fc = C::Frame::new(self.tx, fc.to_frame().bytes())
                .ok_or_else(|| CanHostError::Send("frame refused by the driver".into()))?;
            can.transmit(&fc).map_err(CanHostError::Bus)?;
        }
        if let Some(message) = pushed? {
            self.inbox.push_back(message);
        }
        Ok(())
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
        self.send_bytes(can, &out)
    }

    /// Send one wire frame as it is (possibly damaged on purpose by fault injection).
    pub fn send_bytes<C: Can>(
        &mut self,
        can: &mut C,
        bytes: &[u8],
    ) -> Result<(), CanHostError<C::Error>> {
        let mut t =
            Transfer::new(self.format, bytes).map_err(|e| CanHostError::Send(e.to_string()))?;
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
                    if f.id() != self.rx {
                        continue;
                    }
                    if f.data().first().is_some_and(|p| p >> 4 == 3) {
                        t.on_flow_control(f.data())?;
                    } else {
                        self.take(can, f.data())?;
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
            if let Some(m) = self.inbox.pop_front() {
                return Ok(m?);
            }
            let f = can.receive().map_err(CanHostError::Bus)?;
            // Stray flow control (nothing being sent) and other identifiers are ignored.
            if f.id() != self.rx || f.data().first().is_some_and(|p| p >> 4 == 3) {
                continue;
            }
            self.take(can, f.data())?;
        }
    }
}

/// One OBU over CAN as `civs hil` sees it: ISO-TP on its identifier pair, a `Ping`/`Pong`
/// barrier after each tick; the bus driver's receive timeout is the OBU's timeout.
pub struct CanObuLink<C> {
    name: String,
    place: String,
    can: C,
    host: IsoTpHost,
    nonce: u32,
}

impl<C: Can> CanObuLink<C> {
    /// A link on `can`, sending on `to_obu` and receiving on `from_obu`.
    pub fn new(
        name: &str,
        place: &str,
        can: C,
        format: CanFormat,
        to_obu: Id,
        from_obu: Id,
    ) -> Self {
        CanObuLink {
            name: name.into(),
            place: place.into(),
            can,
            host: IsoTpHost::new(format, from_obu, to_obu),
            nonce: 0,
        }
    }
}

impl<C> crate::link::Link for CanObuLink<C>
where
    C: Can + Send,
    C::Error: Send + Sync + 'static,
{
    fn name(&self) -> &str {
        &self.name
    }

    fn place(&self) -> String {
        self.place.clone()
    }

    fn exchange(&mut self, frames: &[Vec<u8>]) -> Result<Vec<WireMessage>, crate::LinkError> {
        let fail = |e: CanHostError<C::Error>| crate::LinkError::Can {
            name: self.name.clone(),
            addr: self.place.clone(),
            source: Box::new(e),
        };
        let mut replies = Vec::new();
        for f in frames {
            self.host.send_bytes(&mut self.can, f).map_err(fail)?;
        }
        self.nonce = self.nonce.wrapping_add(1);
        let nonce = self.nonce;
        self.host
            .send(&mut self.can, &WireMessage::Ping { nonce })
            .map_err(fail)?;
        loop {
            match self.host.receive(&mut self.can).map_err(fail)? {
                WireMessage::Pong { nonce: n } if n == nonce => return Ok(replies),
                WireMessage::Pong { .. } => {}
                other => replies.push(other),
            }
        }
    }
}
