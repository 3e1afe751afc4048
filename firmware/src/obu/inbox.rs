//! The OBU side of one tick's exchange: collect `SensorFrame`, `V2xBsm` and `V2xCpm` until
//! `EndOfTick`, then hand the tick's inputs to the decision.
//!
//! Capacities are const parameters (defaults [`MAX_RECEIVED_BSMS`], [`MAX_RECEIVED_CPMS`]);
//! messages beyond them are dropped and counted, and reported by [`Inbox::faults`]. With the
//! defaults an inbox takes about 150 KB (64 CPMs of up to 64 objects): a host-side OBU process
//! uses it as is, a microcontroller picks smaller capacities.

use heapless::Vec;

use crate::config::{MAX_RECEIVED_BSMS, MAX_RECEIVED_CPMS};
use crate::messages::{Bsm, Cpm, Cpms, ObjectList};
use crate::policy::TickInputs;

use crate::wire::{Fault, FaultKind, WireMessage};

/// What [`Inbox::accept`] made of a message.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InboxEvent {
    /// Stored for the open tick.
    Stored,
    /// `EndOfTick` for the open tick: [`Inbox::inputs`] now returns its inputs.
    TickReady {
        /// The tick.
        tick: u32,
    },
    /// The host asked to reset the state window.
    Reset,
    /// The host pinged; answer `Pong` with this nonce.
    Ping {
        /// Nonce to echo.
        nonce: u32,
    },
    /// The host asked for the session's counters.
    GetCounters,
    /// The message could not be used; answer with this fault.
    Fault(Fault),
}

/// One tick's inputs under collection.
#[derive(Clone, Debug, Default)]
pub struct Inbox<const B: usize = MAX_RECEIVED_BSMS, const C: usize = MAX_RECEIVED_CPMS> {
    sensor: Option<(u32, Bsm, ObjectList)>,
    bsms: Vec<Bsm, B>,
    cpms: Vec<Cpm, C>,
    dropped_bsms: u32,
    dropped_cpms: u32,
    ready: bool,
}

impl<const B: usize, const C: usize> Inbox<B, C> {
    /// An empty inbox.
    pub const fn new() -> Self {
        Inbox {
            sensor: None,
            bsms: Vec::new(),
            cpms: Vec::new(),
            dropped_bsms: 0,
            dropped_cpms: 0,
            ready: false,
        }
    }

    /// Take one message from the host.
    ///
    /// A `SensorFrame` opens a tick and discards whatever an unfinished earlier tick collected
    /// (V2X messages arriving before the first sensor frame are kept for it). Messages only the
    /// OBU sends (`Decision`, `TransmitCpm`, `Fault`, `Pong`) are refused.
    pub fn accept(&mut self, message: WireMessage) -> InboxEvent {
        let open_tick = self.sensor.as_ref().map_or(0, |s| s.0);
        if self.ready {
            self.clear();
        }
        match message {
            WireMessage::SensorFrame {
                tick,
                ego,
                detections,
            } => {
                if self.sensor.is_some() {
                    self.clear();
                }
                self.sensor = Some((tick, ego, detections));
                InboxEvent::Stored
            }
            WireMessage::V2xBsm(b) => {
                if self.bsms.push(b).is_err() {
                    self.dropped_bsms = self.dropped_bsms.saturating_add(1);
                }
                InboxEvent::Stored
            }
            WireMessage::V2xCpm(c) => {
                if self.cpms.push(c).is_err() {
                    self.dropped_cpms = self.dropped_cpms.saturating_add(1);
                }
                InboxEvent::Stored
            }
            WireMessage::EndOfTick { tick } => match &self.sensor {
                None => InboxEvent::Fault(Fault {
                    tick,
                    kind: FaultKind::NoSensorFrame,
                }),
                Some((open, ..)) if *open != tick => InboxEvent::Fault(Fault {
                    tick,
                    kind: FaultKind::TickMismatch {
                        sensor_frame: *open,
                    },
                }),
                Some(_) => {
                    self.ready = true;
                    InboxEvent::TickReady { tick }
                }
            },
            WireMessage::Reset => {
                self.clear();
                InboxEvent::Reset
            }
            WireMessage::Ping { nonce } => InboxEvent::Ping { nonce },
            WireMessage::GetCounters => InboxEvent::GetCounters,
            WireMessage::Decision(_)
            | WireMessage::TransmitCpm(_)
            | WireMessage::Fault(_)
            | WireMessage::Pong { .. }
            | WireMessage::Counters(_) => InboxEvent::Fault(Fault {
                tick: open_tick,
                kind: FaultKind::UnexpectedMessage,
            }),
        }
    }

    /// The inputs of the tick made ready by the last `EndOfTick`, if any. The next message
    /// accepted starts a fresh collection.
    pub fn inputs(&self) -> Option<TickInputs<'_>> {
        if !self.ready {
            return None;
        }
        let (tick, ego, detections) = self.sensor.as_ref()?;
        Some(TickInputs {
            tick: *tick,
            ego: *ego,
            detections,
            bsms: &self.bsms,
            cpms: Cpms::Slice(&self.cpms),
        })
    }

    /// Whether a `SensorFrame` has opened a tick that has not been decided yet (a new
    /// `SensorFrame` now would discard its collection).
    pub fn is_collecting(&self) -> bool {
        self.sensor.is_some() && !self.ready
    }

    /// Overflow faults of the collected tick (at most one for BSMs and one for CPMs).
    pub fn faults(&self) -> impl Iterator<Item = Fault> + '_ {
        let tick = self.sensor.as_ref().map_or(0, |s| s.0);
        let bsm = (self.dropped_bsms > 0).then_some(FaultKind::TooManyBsms {
            dropped: self.dropped_bsms,
        });
        let cpm = (self.dropped_cpms > 0).then_some(FaultKind::TooManyCpms {
            dropped: self.dropped_cpms,
        });
        bsm.into_iter()
            .chain(cpm)
            .map(move |kind| Fault { tick, kind })
    }

    fn clear(&mut self) {
        self.sensor = None;
        self.bsms.clear();
        self.cpms.clear();
        self.dropped_bsms = 0;
        self.dropped_cpms = 0;
        self.ready = false;
    }
}
