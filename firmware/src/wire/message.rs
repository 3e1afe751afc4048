//! The messages between a host and an OBU. Variants are only ever appended (postcard encodes an
//! enum variant by its index), and any change that is not an append bumps
//! [`WIRE_VERSION`](super::WIRE_VERSION).

use serde::{Deserialize, Serialize};

use crate::config::CELLS;
use crate::congestion::NetworkLoad;
use crate::messages::{Bsm, Cpm, ObjectList};
use crate::policy::{Action, TickOutcome};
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
    /// OBU → host, right after a Transmit decision: the CPM to broadcast.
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

impl From<&TickOutcome> for DecisionReport {
    fn from(o: &TickOutcome) -> Self {
        DecisionReport {
            tick: o.tick,
            action: o.action,
            q_raw: o.q.raw,
            q: o.q.q,
            q_f32: o.q_f32,
            psi: o.psi,
            cells: o.cells,
            continuity: o.continuity,
        }
    }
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
