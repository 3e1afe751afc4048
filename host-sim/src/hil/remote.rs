//! A vehicle whose decisions are made by a remote OBU: each tick its inputs go over the wire,
//! and the answer is checked against the in-process firmware fed the very same datagrams.
//!
//! The reference is a [`Session`] of the same firmware in this process (the mirror). It is
//! handed exactly the datagrams that were put on the wire, after fault injection, so that even
//! under loss, duplication, reordering and corruption the remote OBU must answer bit for bit as
//! the mirror does: the same replies in the same order (decisions with the same action and
//! bit-identical Q-values, the same CPM, the same faults). Replies are compared as their encoded
//! bytes, so `-0.0` against `0.0` or two NaNs count as different.

use std::sync::{Arc, Mutex, MutexGuard, PoisonError};

use civs_firmware::config::{ObuConfig, MAX_FRAME};
use civs_firmware::messages::{Cpm, ObjectList};
use civs_firmware::obu::Session;
use civs_firmware::policy::Decision;
use civs_firmware::qnet::Plan;
use civs_firmware::wire::{self, FaultKind, ObuCounters, WireMessage};
use civs_hil::{FaultInjector, InjectedCounts, Link, LinkError};

use crate::protocols::{ObuView, Protocol};

/// Mismatches described in full per OBU (the rest are only counted).
pub const MISMATCH_EXAMPLES: usize = 5;

/// One OBU's link and fault injector while no vehicle uses it, or while one does.
pub struct ObuSlot {
    /// Its index among the run's OBUs.
    pub index: usize,
    /// The link (UDP, CAN).
    pub link: Box<dyn Link>,
    /// Faults on the host → OBU path.
    pub faults: FaultInjector,
}

/// What the host saw of one OBU over the run.
#[derive(Clone, Debug, Default)]
pub struct ObuStats {
    /// The OBU's name.
    pub name: String,
    /// Its address.
    pub addr: String,
    /// Vehicles it decided for, one after another.
    pub vehicles: Vec<u32>,
    /// Ticks exchanged.
    pub ticks: u64,
    /// Decisions compared with the mirror.
    pub decisions_checked: u64,
    /// Replies that differ from the mirror's (or are missing, or extra).
    pub mismatches: u64,
    /// The first few mismatches, described.
    pub mismatch_examples: Vec<String>,
    /// Faults the OBU reported, by kind: frames rejected (the sum of the counts), ticks without
    /// a sensor frame, tick mismatches, inbox overflows.
    pub reported_rejected_frames: u64,
    /// `Fault` messages of any other kind.
    pub reported_faults: u64,
    /// Why and when the host gave up on it, if it did.
    pub lost: Option<String>,
    /// Faults injected on its link.
    pub injected: InjectedCounts,
    /// Its session's counters at the end, when it answered.
    pub counters: Option<ObuCounters>,
}

/// The run's OBUs: free slots, and each OBU's statistics.
pub struct ObuPool {
    free: Mutex<Vec<Option<ObuSlot>>>,
    stats: Mutex<Vec<ObuStats>>,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // A panicking vehicle thread already fails the run; the data stays usable for the report.
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

impl ObuPool {
    /// A pool of `slots`, all free.
    pub fn new(slots: Vec<ObuSlot>) -> Self {
        let stats = slots
            .iter()
            .map(|s| ObuStats {
                name: s.link.name().into(),
                addr: s.link.place(),
                ..ObuStats::default()
            })
            .collect();
        ObuPool {
            free: Mutex::new(slots.into_iter().map(Some).collect()),
            stats: Mutex::new(stats),
        }
    }

    /// The lowest-numbered free OBU that has not been lost, if any.
    pub fn claim(&self) -> Option<ObuSlot> {
        let lost: Vec<bool> = lock(&self.stats).iter().map(|s| s.lost.is_some()).collect();
        let mut free = lock(&self.free);
        let at = free
            .iter()
            .enumerate()
            .position(|(i, s)| s.is_some() && !lost.get(i).copied().unwrap_or(true))?;
        free.get_mut(at)?.take()
    }

    fn release(&self, slot: ObuSlot) {
        let index = slot.index;
        if let Some(stats) = lock(&self.stats).get_mut(index) {
            stats.injected = slot.faults.counts();
        }
        if let Some(place) = lock(&self.free).get_mut(index) {
            *place = Some(slot);
        }
    }

    fn with_stats(&self, index: usize, f: impl FnOnce(&mut ObuStats)) {
        if let Some(stats) = lock(&self.stats).get_mut(index) {
            f(stats);
        }
    }

    /// Ask every OBU not lost for its counters (all vehicles must be gone), and return the
    /// statistics.
    pub fn finish(&self) -> Vec<ObuStats> {
        let mut free = lock(&self.free);
        let mut stats = lock(&self.stats);
        for (slot, s) in free.iter_mut().zip(stats.iter_mut()) {
            let Some(slot) = slot else { continue };
            s.injected = slot.faults.counts();
            if s.lost.is_none() {
                match slot.link.counters() {
                    Ok(c) => s.counters = c,
                    Err(e) => s.lost = Some(format!("at the end of the run: {e}")),
                }
            }
        }
        stats.clone()
    }
}

/// A vehicle decided by a remote OBU, checked against the in-process firmware.
pub struct RemoteObu<'a> {
    slot: Option<ObuSlot>,
    pool: Arc<ObuPool>,
    mirror: Box<Session<'a>>,
    station: Option<u32>,
    lost: bool,
}

impl<'a> RemoteObu<'a> {
    /// A vehicle on `slot` (its OBU is told to forget its window), with a fresh mirror.
    pub fn new(
        mut slot: ObuSlot,
        pool: Arc<ObuPool>,
        config: ObuConfig,
        plan: Plan<'a>,
        float_check: bool,
    ) -> Self {
        let mut decision = Decision::new(config, plan);
        decision.set_float_check(float_check);
        let lost = match slot.link.reset() {
            Ok(()) => false,
            Err(e) => {
                lose(&pool, slot.index, None, &e);
                true
            }
        };
        RemoteObu {
            slot: Some(slot),
            pool,
            mirror: Box::new(Session::new(decision)),
            station: None,
            lost,
        }
    }
}

fn lose(pool: &ObuPool, index: usize, tick: Option<u32>, e: &LinkError) {
    let when = tick.map_or("when starting a vehicle".to_string(), |t| {
        format!("at tick {t}")
    });
    // The whole chain: "OBU … over CAN: CAN bus: Timeout".
    let mut why = format!("{when}: {e}");
    let mut source = std::error::Error::source(e);
    while let Some(s) = source {
        why += &format!(": {s}");
        source = s.source();
    }
    pool.with_stats(index, |s| {
        eprintln!(
            "civs hil: OBU {} lost {why}; its vehicle decides in-process from now on, the run goes on",
            s.name
        );
        s.lost = Some(why);
    });
}

impl Drop for RemoteObu<'_> {
    fn drop(&mut self) {
        if let Some(slot) = self.slot.take() {
            self.pool.release(slot);
        }
    }
}

/// The tick's messages to the OBU, as `wire/FORMAT.md` orders them.
fn tick_messages(view: &ObuView<'_>) -> Vec<WireMessage> {
    let mut detections = ObjectList::new();
    for d in view.detections {
        // The simulator hands at most MAX_OBJECTS detections, the list's capacity.
        if detections.push(*d).is_err() {
            break;
        }
    }
    let mut out = Vec::with_capacity(2 + view.received_bsms.len() + view.received_cpms.len());
    out.push(WireMessage::SensorFrame {
        tick: view.tick,
        ego: view.own,
        detections,
    });
    out.extend(view.received_bsms.iter().map(|b| WireMessage::V2xBsm(*b)));
    out.extend(
        view.received_cpms
            .iter()
            .map(|c| WireMessage::V2xCpm(c.clone())),
    );
    out.push(WireMessage::EndOfTick { tick: view.tick });
    out
}

fn encoded(m: &WireMessage) -> Vec<u8> {
    let mut out = vec![0u8; MAX_FRAME];
    let n = wire::encode(m, &mut out).unwrap_or(0);
    out.truncate(n);
    out
}

fn transmitted(replies: &[WireMessage]) -> Option<Cpm> {
    replies.iter().find_map(|m| match m {
        WireMessage::TransmitCpm(c) => Some(c.clone()),
        _ => None,
    })
}

impl Protocol for RemoteObu<'_> {
    fn decide(&mut self, view: &ObuView<'_>) -> Option<Cpm> {
        let slot = self.slot.as_mut()?;
        let index = slot.index;
        let frames: Vec<Vec<u8>> = tick_messages(view).iter().map(encoded).collect();
        let sent = slot.faults.apply(frames);
        let mut expected = Vec::new();
        for d in &sent {
            let _ = self
                .mirror
                .on_datagram(d, &mut |m: &WireMessage| -> Result<(), ()> {
                    expected.push(m.clone());
                    Ok(())
                });
        }
        if self.lost {
            return transmitted(&expected);
        }
        if self.station.is_none() {
            self.station = Some(view.own.station);
            let station = view.own.station;
            self.pool.with_stats(index, |s| s.vehicles.push(station));
        }
        let replies = match slot.link.exchange(&sent) {
            Ok(replies) => replies,
            Err(e) => {
                self.lost = true;
                lose(&self.pool, index, Some(view.tick), &e);
                return transmitted(&expected);
            }
        };
        let checked = expected
            .iter()
            .filter(|m| matches!(m, WireMessage::Decision(_)))
            .count() as u64;
        let mut mismatches = Vec::new();
        for k in 0..expected.len().max(replies.len()) {
            let (want, got) = (expected.get(k), replies.get(k));
            if want.map(encoded) != got.map(encoded) {
                mismatches.push(format!(
                    "tick {} vehicle {} reply {k}: OBU sent {got:?}, the in-process firmware {want:?}",
                    view.tick, view.own.station
                ));
            }
        }
        let (mut rejected, mut other_faults) = (0u64, 0u64);
        for m in &replies {
            if let WireMessage::Fault(f) = m {
                match f.kind {
                    FaultKind::FramesRejected { count } => rejected += u64::from(count),
                    _ => other_faults += 1,
                }
            }
        }
        let injected = slot.faults.counts();
        self.pool.with_stats(index, |s| {
            s.ticks += 1;
            s.decisions_checked += checked;
            s.mismatches += mismatches.len() as u64;
            s.reported_rejected_frames += rejected;
            s.reported_faults += other_faults;
            s.injected = injected;
            let room = MISMATCH_EXAMPLES.saturating_sub(s.mismatch_examples.len());
            s.mismatch_examples
                .extend(mismatches.into_iter().take(room));
        });
        // The device decides: its CPM goes on the channel.
        transmitted(&replies)
    }
}
