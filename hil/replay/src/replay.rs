//! The replay loop: wire frames → the firmware's [`Inbox`] → [`Decision`] stage by stage → one
//! [`Record`] line per tick.
//!
//! The script is a byte string of wire frames (`firmware/src/wire/FORMAT.md`), exactly what a
//! host sends an OBU: per tick a `SensorFrame`, the received `V2xBsm` / `V2xCpm`, `EndOfTick`.
//! [`step`] runs the Decision's public stages in the order of [`Decision::tick`] (project →
//! estimate_load → push_window → forward_i8 → forward_f32 → decide → cpm_of), reading the
//! meter between them; a host test checks it gives the same outcome as `Decision::tick`.

use core::fmt::Write;

use civs_firmware::config::MAX_RECEIVED_BSMS;
use civs_firmware::obu::{Inbox, InboxEvent};
use civs_firmware::policy::{cpm_of, decide, Action, Decision, TickInputs};
use civs_firmware::wire::{self, Fault, FrameError};

use crate::record::{Cost, Record, Verdict};
use crate::Meter;

/// CPMs one replayed tick may carry. The firmware's default (64 CPMs of 64 objects, ~150 kB) is
/// for a host-side OBU; the image keeps its inbox in RAM with room for 8 (~24 kB with the 256
/// BSMs), and the host replay uses the same capacities so overflow behaves alike.
pub const REPLAY_MAX_CPMS: usize = 8;

/// The inbox both sides of the replay use.
pub type ReplayInbox = Inbox<MAX_RECEIVED_BSMS, REPLAY_MAX_CPMS>;

/// Why a replay stopped; offsets are bytes from the start of the script.
#[derive(Clone, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum ReplayError {
    /// The frame at `offset` does not decode.
    Frame {
        /// Where the frame starts.
        offset: usize,
        /// The decoder's reason.
        error: FrameError,
    },
    /// The inbox refused the message of the frame at `offset`, or a tick overflowed it.
    Fault {
        /// Where the frame starts.
        offset: usize,
        /// The OBU's fault.
        fault: Fault,
    },
    /// The script ended with a tick still open (no `EndOfTick` after its last frames).
    UnfinishedTick,
    /// The tracker refused the sensor frame at `offset`.
    Tracker {
        /// Where the frame starts.
        offset: usize,
        /// The tracker's reason.
        error: civs_firmware::tracker::TrackerError,
    },
    /// Writing a record failed.
    Output,
}

impl core::fmt::Display for ReplayError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            ReplayError::Frame { offset, error } => write!(f, "frame at byte {offset}: {error}"),
            ReplayError::Fault { offset, fault } => {
                write!(f, "frame at byte {offset}: OBU fault {fault:?}")
            }
            ReplayError::UnfinishedTick => write!(f, "the script ends inside a tick"),
            ReplayError::Tracker { offset, error } => {
                write!(f, "frame at byte {offset}: {error}")
            }
            ReplayError::Output => write!(f, "writing a record failed"),
        }
    }
}

// The frame error is part of the message (the image prints only the top error).
impl core::error::Error for ReplayError {}

/// Totals of a replay.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Summary {
    /// States (ticks) decided.
    pub states: u32,
    /// Of which Transmit.
    pub transmits: u32,
    /// Sum of the per-stage costs.
    pub cost: Cost,
}

/// Decide one tick, timing each stage; `state` is its index in the script.
pub fn step(
    decision: &mut Decision<'_>,
    inputs: &TickInputs<'_>,
    state: u32,
    meter: &mut impl Meter,
) -> Record {
    let t0 = meter.now();
    let cells = decision.project(inputs);
    let t1 = meter.now();
    let psi = decision.estimate_load(inputs);
    let t2 = meter.now();
    decision.push_window(inputs.tick, cells, psi);
    let t3 = meter.now();
    let q = decision.forward_i8();
    let t4 = meter.now();
    let q_f32 = decision.forward_f32();
    let t5 = meter.now();
    let action = decide(&q);
    let objects = cpm_of(action, inputs).map_or(0, |cpm| cpm.objects.len() as u16);
    Record {
        state,
        tick: inputs.tick,
        psi: psi.level(),
        verdict: match action {
            Action::Transmit => Verdict::Transmit,
            Action::Discard => Verdict::Discard,
        },
        objects,
        raw: q.raw,
        q_i8: q.q,
        q_f32,
        cost: Cost {
            projection: meter.elapsed(t0, t1),
            psi: meter.elapsed(t1, t2),
            forward_i8: meter.elapsed(t3, t4),
            forward_f32: meter.elapsed(t4, t5),
        },
    }
}

/// Replay a whole script, writing one record line per decided tick to `out`.
pub fn run(
    script: &[u8],
    decision: &mut Decision<'_>,
    inbox: &mut ReplayInbox,
    meter: &mut impl Meter,
    out: &mut impl Write,
) -> Result<Summary, ReplayError> {
    let mut summary = Summary::default();
    let mut offset = 0;
    let mut open = false;
    while let Some(rest) = script.get(offset..).filter(|r| !r.is_empty()) {
        let (message, used) =
            wire::decode(rest).map_err(|error| ReplayError::Frame { offset, error })?;
        match inbox.accept(message) {
            InboxEvent::Stored => open = true,
            InboxEvent::Reset | InboxEvent::Ping { .. } | InboxEvent::GetCounters => {}
            InboxEvent::Fault(fault) => return Err(ReplayError::Fault { offset, fault }),
            InboxEvent::TickReady { .. } => {
                if let Some(fault) = inbox.faults().next() {
                    return Err(ReplayError::Fault { offset, fault });
                }
                let Some(inputs) = inbox.inputs() else {
                    return Err(ReplayError::UnfinishedTick);
                };
                let record = step(decision, &inputs, summary.states, meter);
                writeln!(out, "{record}").map_err(|_| ReplayError::Output)?;
                open = false;
                summary.states += 1;
                summary.transmits += u32::from(record.verdict == Verdict::Transmit);
                let (total, c) = (&mut summary.cost, &record.cost);
                total.projection += c.projection;
                total.psi += c.psi;
                total.forward_i8 += c.forward_i8;
                total.forward_f32 += c.forward_f32;
            }
        }
        offset += used;
    }
    if open {
        return Err(ReplayError::UnfinishedTick);
    }
    Ok(summary)
}
