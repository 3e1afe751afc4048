//! Host ↔ OBU messages, postcard-encoded and framed with a CRC-32 (`DESIGN.md` §3).
//!
//! The format is written down in `firmware/src/wire/FORMAT.md`. Over UDP one frame travels per
//! datagram ([`encode`] / [`decode`]); over a byte stream [`StreamDecoder`] finds frames and
//! resynchronises after garbage; over CAN FD a frame is segmented into 64-byte ISO-TP-style
//! frames ([`isotp`]). The OBU side collects one tick's messages in an [`Inbox`].

mod frame;
mod inbox;
pub mod isotp;
mod message;
mod stream;

pub use frame::{decode, encode, frame_len, EncodeError, FrameError, MAGIC, WIRE_VERSION};
pub use inbox::{Inbox, InboxEvent};

pub use message::{DecisionReport, Fault, FaultKind, WireMessage};
pub use stream::StreamDecoder;
