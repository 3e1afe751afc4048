//! Host ↔ OBU messages, postcard-encoded and framed with a CRC-32 (`DESIGN.md` §3).
//!
//! The format is written down in `firmware/src/wire/FORMAT.md`. Over UDP one frame travels per
//! datagram ([`encode`] / [`decode`]); over a byte stream [`StreamDecoder`] finds frames and
//! resynchronises after garbage; over CAN FD a frame is segmented into 64-byte ISO-TP-style
//! frames ([`isotp`]). This module only frames and codes bytes: the OBU session that collects a
//! tick's messages and answers them is [`crate::obu`], above it.

mod frame;
pub mod isotp;
mod message;
mod stream;

pub use frame::{decode, encode, frame_len, EncodeError, FrameError, MAGIC, WIRE_VERSION};
pub use message::{DecisionReport, Fault, FaultKind, ObuCounters, WireMessage};
pub use stream::StreamDecoder;
