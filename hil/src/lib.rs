//! # civs-hil — the OBU as a device
//!
//! The firmware's [`Session`](civs_firmware::obu::Session) behind real transports, and the
//! host's tools to drive it:
//! - [`udp`] — the `civs-obu` UDP shim (one frame per datagram);
//! - [`link`] — the host's end of one OBU: paced sends, a `Ping`/`Pong` barrier, a timeout;
//! - [`process`] — `civs-obu` as a child process;
//! - [`bus`] — an in-memory CAN bus with seeded drops, duplicates and reordering;
//! - [`can`] — the host's ISO-TP end over any `embedded-can` bus;
//! - [`faults`] — seeded loss, duplication, reordering and corruption on the host → OBU path.
//!
//! `civs hil` (in `civs-sim`) uses these to run the world with some vehicles' decisions made by
//! `civs-obu` processes and checks each against the in-process firmware.

pub mod bus;
pub mod can;
pub mod faults;
pub mod link;
pub mod process;
pub mod udp;

pub use faults::{FaultInjector, FaultSpec, FaultSpecError, InjectedCounts};
pub use link::{Link, LinkError, ObuLink};
pub use process::{default_obu_binary, ObuProcess, SpawnError};
