//! The messages between a host and an OBU. Variants are only ever appended (postcard encodes an
//! enum variant by its index), and any change that is not an append bumps
//! [`WIRE_VERSION`](super::WIRE_VERSION).

use serde::{Deserialize, Serialize};

use crate::config::CELLS;
use crate::congestion::NetworkLoad;
use crate::messages::{Action, Bsm, Cpm, ObjectList};
use crate::projection::Category;
use crate::window::Continuity;

/// One message on the wire; see `FORMAT.md` for the exchange of one tick.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum WireMessage {
    /// Host → OBU, opens a tick: the ego's own state and its local detections (ego frame).
    SensorFrame {
        /// Tick number (100 ms).
        tick: u32,
        /// The ego's own state.
        ego: Bsm,
        /// Local detections.
        detections: ObjectList,
    },
    /// Host → OBU: a BSM received during the tick.
    V2xBsm(Bsm),
    /// Host → OBU: a CPM received during the tick.
    V2xCpm(Cpm),
    /// Host → OBU: every input of `tick` has been sent; decide now.
    EndOfTick {
        /// The tick to decide; equals the tick of the preceding `SensorFrame`.
        tick: u32,
    },
    /// OBU → host: the decision of a tick.
    Decision(DecisionReport),
    /// OBU → host, right after a Transmit decision with an object to report (`policy::cpm_of`):
    /// the CPM to broadcast.
    TransmitCpm(Cpm),
    /// Host → OBU: forget the state window (a new scenario).
    Reset,
    /// OBU → host: a tick could not be handled as sent.
    Fault(Fault),
    /// Either way: a liveness probe; the peer answers [`WireMessage::Pong`] with the same nonce.
    Ping {
        /// Echoed back.
        nonce: u32,
    },
    /// The answer to [`WireMessage::Ping`].
    Pong {
        /// The nonce of the ping.
        nonce: u32,
    },
    /// Host → OBU: report the session's counters ([`WireMessage::Counters`]).
    GetCounters,
    /// OBU → host: what the session has seen since it started, by kind.
    Counters(ObuCounters),
}

/// What an OBU session has seen since it started: good frames, decisions, and every kind of bad
/// frame or message it refused, each counted on its own (saturating at `u32::MAX`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ObuCounters {
    /// Frames that decoded into a message.
    pub frames_ok: u32,
    /// Ticks decided (`Decision` reports sent).
    pub decisions: u32,
    /// Frames shorter than their header or than the length it gives ([`FrameError::Truncated`](super::FrameError::Truncated)).
    pub truncated: u32,
    /// Frames not starting with the magic byte.
    pub bad_magic: u32,
    /// Frames of another wire version.
    pub unsupported_version: u32,
    /// Frames whose length field exceeds the largest payload.
    pub too_long: u32,
    /// Frames whose CRC-32 does not match (corrupted on the way).
    pub bad_crc: u32,
    /// Frames with a good CRC whose payload is not a message (postcard refused it, or bytes were
    /// left over).
    pub bad_payload: u32,
    /// CAN frames the ISO-TP reassembly refused (bad PCI, length or sequence number).
    pub isotp_refused: u32,
    /// ISO-TP receptions abandoned because a new message started before the last one ended.
    pub isotp_aborted: u32,
    /// Messages only an OBU sends, received from the host.
    pub unexpected_messages: u32,
    /// `EndOfTick` with no `SensorFrame` before it (the sensor frame was lost).
    pub no_sensor_frame: u32,
    /// `EndOfTick` for another tick than the open `SensorFrame`.
    pub tick_mismatch: u32,
    /// A `SensorFrame` that replaced an open tick's collection (a duplicate, or the previous
    /// tick's `EndOfTick` was lost).
    pub sensor_frames_replaced: u32,
    /// BSMs dropped because the inbox was full.
    pub dropped_bsms: u32,
    /// CPMs dropped because the inbox was full.
    pub dropped_cpms: u32,
}

impl ObuCounters {
    /// Every kind of refused frame or message, summed (saturating).
    pub fn rejected(&self) -> u32 {
        [
            self.truncated,
            self.bad_magic,
            self.unsupported_version,
            self.too_long,
            self.bad_crc,
            self.bad_payload,
            self.isotp_refused,
            self.unexpected_messages,
        ]
        .iter()
        .fold(0u32, |sum, &n| sum.saturating_add(n))
    }
}

/// The decision of one tick as reported to the host.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct DecisionReport {
    /// The tick decided.
    pub tick: u32,
    /// Transmit or Discard.
    pub action: Action,
    /// Int8 path: `[Q(Transmit), Q(Discard)]` as int32 accumulators.
    pub q_raw: [i32; 2],
    /// Int8 path, dequantised.
    pub q: [f32; 2],
    /// F32 path, when the OBU runs the float check.
    pub q_f32: Option<[f32; 2]>,
    /// Network load ψ of the tick.
    pub psi: NetworkLoad,
    /// The tick's circular projection.
    pub cells: [Category; CELLS],
    /// How the tick continued the state window.
    pub continuity: Continuity,
}

/// An OBU-side problem with one tick's inputs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Fault {
    /// The tick concerned.
    pub tick: u32,
    /// What went wrong.
    pub kind: FaultKind,
}

/// What went wrong with a tick's inputs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[non_exhaustive]
pub enum FaultKind {
    /// More BSMs arrived than the inbox holds; this many were dropped.
    TooManyBsms {
        /// Dropped BSMs.
        dropped: u32,
    },
    /// More CPMs arrived than the inbox holds; this many were dropped.
    TooManyCpms {
        /// Dropped CPMs.
        dropped: u32,
    },
    /// `EndOfTick` arrived with no `SensorFrame` before it; nothing was decided.
    NoSensorFrame,
    /// `EndOfTick` named another tick than the open `SensorFrame`; nothing was decided.
    TickMismatch {
        /// Tick of the open sensor frame.
        sensor_frame: u32,
    },
    /// A frame was rejected (bad CRC, bad magic, …) since the last decision; this many.
    FramesRejected {
        /// Rejected frames.
        count: u32,
    },
    /// The OBU sent this message kind only; the host sent it.
    UnexpectedMessage,
}
