//! The OBU session: the code a real on-board unit runs between its transports and its decision.
//!
//! Layering (as in smoltcp, lowest first): [`crate::wire`] frames and codes bytes and knows
//! nothing of decisions; [`inbox`] collects one tick's messages; [`Session`] owns the
//! [`Decision`](crate::policy::Decision), takes frames in and gives frames out, and counts every
//! kind of bad frame ([`ObuCounters`](crate::wire::ObuCounters)). The transports drive a session:
//! - datagrams (UDP: one frame per datagram) with [`Session::on_datagram`];
//! - byte streams through the `embedded-io` [`Read`](embedded_io::Read) /
//!   [`Write`](embedded_io::Write) traits with [`stream::StreamLink`];
//! - CAN and CAN FD frames through the `embedded-can` traits with ISO-TP segmentation in
//!   [`can::CanLink`].
//!
//! Nothing here knows sockets, threads or clocks: the transports hand in bytes and the host's
//! messages carry the tick numbers.

pub mod can;
pub mod inbox;
mod session;
pub mod stream;

pub use inbox::{Inbox, InboxEvent};
pub use session::{Session, MAX_REPLIES};
