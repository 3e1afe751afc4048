//! [`Session`]: the OBU's side of the exchange in `wire/FORMAT.md` — messages in, the decision,
//! replies out, and a count of everything refused.

use crate::config::{MAX_RECEIVED_BSMS, MAX_RECEIVED_CPMS};
use crate::policy::{Decision, TickOutcome};
use crate::wire::{self, DecisionReport, Fault, FaultKind, FrameError, ObuCounters, WireMessage};

use super::inbox::{Inbox, InboxEvent};

/// The most replies one host message can cause: a `Decision`, its `TransmitCpm`, the two inbox
/// overflow faults and one `FramesRejected` fault.
pub const MAX_REPLIES: usize = 5;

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

/// One OBU's session with its host: the decision maker, the tick under collection and the
/// counters of everything seen.
///
/// Bad input never stops it: a frame that does not decode is counted by kind (and reported to
/// the host as [`FaultKind::FramesRejected`] with the next decision); a message that makes no
/// sense now is counted and answered with a [`Fault`]; a tick whose `EndOfTick` never comes is
/// simply not decided. With whatever arrived of a tick, it decides.
pub struct Session<'a, const B: usize = MAX_RECEIVED_BSMS, const C: usize = MAX_RECEIVED_CPMS> {
    decision: Decision<'a>,
    inbox: Inbox<B, C>,
    counters: ObuCounters,
    /// Frames refused since the last `FramesRejected` report.
    unreported_rejections: u32,
}

impl<'a, const B: usize, const C: usize> Session<'a, B, C> {
    /// A session around `decision`, nothing collected or counted yet.
    pub fn new(decision: Decision<'a>) -> Self {
        Session {
            decision,
            inbox: Inbox::new(),
            counters: ObuCounters::default(),
            unreported_rejections: 0,
        }
    }

    /// The decision maker.
    pub fn decision(&self) -> &Decision<'a> {
        &self.decision
    }

    /// The decision maker, to change its settings (the f32 check).
    pub fn decision_mut(&mut self) -> &mut Decision<'a> {
        &mut self.decision
    }

    /// Everything counted since the session started.
    pub fn counters(&self) -> &ObuCounters {
        &self.counters
    }

    /// Count a frame that did not decode, by the kind of its error.
    pub fn reject(&mut self, error: &FrameError) {
        let c = &mut self.counters;
        let slot = match error {
            FrameError::Truncated { .. } => &mut c.truncated,
            FrameError::BadMagic { .. } => &mut c.bad_magic,
            FrameError::UnsupportedVersion { .. } => &mut c.unsupported_version,
            FrameError::TooLong { .. } => &mut c.too_long,
            FrameError::BadCrc { .. } => &mut c.bad_crc,
            FrameError::Postcard(_) | FrameError::TrailingBytes { .. } => &mut c.bad_payload,
        };
        *slot = slot.saturating_add(1);
        self.unreported_rejections = self.unreported_rejections.saturating_add(1);
    }

    /// Count a CAN frame the ISO-TP reassembly refused.
    pub fn reject_can_frame(&mut self) {
        self.counters.isotp_refused = self.counters.isotp_refused.saturating_add(1);
        self.unreported_rejections = self.unreported_rejections.saturating_add(1);
    }

    /// Count ISO-TP receptions abandoned for a newer message.
    pub fn count_isotp_aborted(&mut self, n: u32) {
        self.counters.isotp_aborted = self.counters.isotp_aborted.saturating_add(n);
    }

    /// One datagram, which must hold exactly one frame (UDP). `emit` gets each reply in order.
    pub fn on_datagram<E>(
        &mut self,
        datagram: &[u8],
        emit: &mut impl FnMut(&WireMessage) -> Result<(), E>,
    ) -> Result<(), E> {
        match wire::decode(datagram) {
            Ok((message, used)) if used == datagram.len() => self.on_message(message, emit),
            Ok((_, used)) => {
                self.reject(&FrameError::TrailingBytes {
                    unused: datagram.len() - used,
                });
                Ok(())
            }
            Err(e) => {
                self.reject(&e);
                Ok(())
            }
        }
    }

    /// One message from the host (from a frame that decoded). `emit` gets each reply in order:
    /// at most [`MAX_REPLIES`].
    pub fn on_message<E>(
        &mut self,
        message: WireMessage,
        emit: &mut impl FnMut(&WireMessage) -> Result<(), E>,
    ) -> Result<(), E> {
        self.counters.frames_ok = self.counters.frames_ok.saturating_add(1);
        if matches!(message, WireMessage::SensorFrame { .. }) && self.inbox.is_collecting() {
            self.counters.sensor_frames_replaced =
                self.counters.sensor_frames_replaced.saturating_add(1);
        }
        match self.inbox.accept(message) {
            InboxEvent::Stored => Ok(()),
            InboxEvent::TickReady { .. } => self.decide(emit),
            InboxEvent::Reset => {
                self.decision.reset();
                Ok(())
            }
            InboxEvent::Ping { nonce } => emit(&WireMessage::Pong { nonce }),
            InboxEvent::GetCounters => emit(&WireMessage::Counters(self.counters)),
            InboxEvent::Fault(fault) => {
                let c = &mut self.counters;
                let slot = match fault.kind {
                    FaultKind::NoSensorFrame => Some(&mut c.no_sensor_frame),
                    FaultKind::TickMismatch { .. } => Some(&mut c.tick_mismatch),
                    FaultKind::UnexpectedMessage => Some(&mut c.unexpected_messages),
                    _ => None,
                };
                if let Some(slot) = slot {
                    *slot = slot.saturating_add(1);
                }
                emit(&WireMessage::Fault(fault))
            }
        }
    }

    /// Decide the tick the inbox holds and send the decision, the CPM and the tick's faults.
    fn decide<E>(&mut self, emit: &mut impl FnMut(&WireMessage) -> Result<(), E>) -> Result<(), E> {
        let Some(inputs) = self.inbox.inputs() else {
            return Ok(());
        };
        let outcome = self.decision.tick(&inputs);
        self.counters.decisions = self.counters.decisions.saturating_add(1);
        emit(&WireMessage::Decision(DecisionReport::from(&outcome)))?;
        let tick = outcome.tick;
        if let Some(cpm) = outcome.cpm {
            emit(&WireMessage::TransmitCpm(cpm))?;
        }
        let mut overflow: [Option<Fault>; 2] = [None, None];
        for (slot, fault) in overflow.iter_mut().zip(self.inbox.faults()) {
            *slot = Some(fault);
        }
        for fault in overflow.into_iter().flatten() {
            let c = &mut self.counters;
            match fault.kind {
                FaultKind::TooManyBsms { dropped } => {
                    c.dropped_bsms = c.dropped_bsms.saturating_add(dropped)
                }
                FaultKind::TooManyCpms { dropped } => {
                    c.dropped_cpms = c.dropped_cpms.saturating_add(dropped)
                }
                _ => {}
            }
            emit(&WireMessage::Fault(fault))?;
        }
        if self.unreported_rejections > 0 {
            let count = core::mem::take(&mut self.unreported_rejections);
            emit(&WireMessage::Fault(Fault {
                tick,
                kind: FaultKind::FramesRejected { count },
            }))?;
        }
        Ok(())
    }
}
