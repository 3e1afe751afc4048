//! One tick's record: the connected vehicles on the air (the *stations*), what each perceived,
//! how loaded it found the channel and what it sent, and every message in the order the channel
//! carries them. The simulation loop builds it once per tick ([`crate::sim`]); the channel reads
//! its transmissions and stations, the metrics and the training rewards read it together with the
//! channel's outcome ([`Aired`]).
//!
//! Stations are addressed by [`StationIndex`], the index the channel's deliveries name
//! ([`Delivery::station`]); per-station values live in a [`PerStation`], indexed by it, so a
//! station's vehicle, decision, reward and inbox cannot be confused with a position in some other
//! list.

use std::ops::Index;

pub use crate::channel::StationIndex;
use crate::channel::{Delivery, MessageKind, Station, TickOutcome, Transmission};
use crate::world::Point;

/// One value per station of a tick, indexed by [`StationIndex`].
#[derive(Clone, Debug, PartialEq)]
pub struct PerStation<T>(Vec<T>);

impl<T> Default for PerStation<T> {
    fn default() -> Self {
        PerStation(Vec::new())
    }
}

impl<T> PerStation<T> {
    /// An empty list.
    pub fn new() -> Self {
        PerStation(Vec::new())
    }

    /// Station `i`'s value, `None` beyond the stations.
    pub fn get(&self, i: StationIndex) -> Option<&T> {
        self.0.get(i.get())
    }

    /// Station `i`'s value, mutably.
    pub fn get_mut(&mut self, i: StationIndex) -> Option<&mut T> {
        self.0.get_mut(i.get())
    }

    /// Number of stations.
    pub fn len(&self) -> usize {
        self.0.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// The values in station order.
    pub fn iter(&self) -> std::slice::Iter<'_, T> {
        self.0.iter()
    }

    /// The values in station order, mutably.
    pub fn iter_mut(&mut self) -> std::slice::IterMut<'_, T> {
        self.0.iter_mut()
    }

    /// Every station's index with its value.
    pub fn indexed(&self) -> impl Iterator<Item = (StationIndex, &T)> {
        (0u32..).map(StationIndex::new).zip(&self.0)
    }

    /// Every station's index with its value, mutably.
    pub fn indexed_mut(&mut self) -> impl Iterator<Item = (StationIndex, &mut T)> {
        (0u32..).map(StationIndex::new).zip(&mut self.0)
    }

    /// The values in station order, as a slice (for parallel iteration).
    pub fn as_slice(&self) -> &[T] {
        &self.0
    }

    /// The values in station order, as a mutable slice (for parallel iteration).
    pub fn as_mut_slice(&mut self) -> &mut [T] {
        &mut self.0
    }

    /// Add the next station's value: its index is the length before the push.
    pub fn push(&mut self, value: T) {
        self.0.push(value);
    }

    /// Remove every value, in station order.
    pub fn drain(&mut self) -> std::vec::Drain<'_, T> {
        self.0.drain(..)
    }

    /// The values in station order, as a `Vec` (for parallel iteration by value).
    pub fn into_vec(self) -> Vec<T> {
        self.0
    }

    /// The same stations' values through `f`.
    pub fn map<'s, U>(&'s self, f: impl FnMut(&'s T) -> U) -> PerStation<U> {
        PerStation(self.0.iter().map(f).collect())
    }
}

impl<T> FromIterator<T> for PerStation<T> {
    fn from_iter<I: IntoIterator<Item = T>>(iter: I) -> Self {
        PerStation(iter.into_iter().collect())
    }
}

impl<T> IntoIterator for PerStation<T> {
    type Item = T;
    type IntoIter = std::vec::IntoIter<T>;
    fn into_iter(self) -> Self::IntoIter {
        self.0.into_iter()
    }
}

impl<'a, T> IntoIterator for &'a PerStation<T> {
    type Item = &'a T;
    type IntoIter = std::slice::Iter<'a, T>;
    fn into_iter(self) -> Self::IntoIter {
        self.0.iter()
    }
}

/// Station `i`'s value. Panics beyond the stations: use [`PerStation::get`] for an index that
/// did not come from the same tick's stations.
impl<T> Index<StationIndex> for PerStation<T> {
    type Output = T;
    fn index(&self, i: StationIndex) -> &T {
        &self.0[i.get()]
    }
}

/// A CPM one station sent this tick, as the metrics and rewards count it.
#[derive(Clone, Debug, PartialEq)]
pub struct SentCpm {
    /// Size on air, bytes.
    pub bytes: u32,
    /// Number of object records (obstacles included).
    pub objects: u32,
    /// Ground-truth agent ids behind its objects (street furniture left out).
    pub agents: Vec<u32>,
}

/// One connected vehicle at one tick.
#[derive(Clone, Debug, PartialEq)]
pub struct StationTick {
    /// Station id (= agent id).
    pub id: u32,
    /// Position, world frame, metres.
    pub position: Point,
    /// Ids of the agents its own cameras detect this tick (ground truth behind the detections).
    pub detected: Vec<u32>,
    /// Its network-load level ψ this tick, 1–5 (from the bits it received the tick before).
    pub psi: u8,
    /// The CPM it sent this tick, if any (for `drl`: a Transmit with an object to report).
    pub cpm: Option<SentCpm>,
}

/// One message on the air this tick.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Message {
    /// The sending station.
    pub from: StationIndex,
    /// What it is: a CPM's content is its sender's [`StationTick::cpm`].
    pub kind: MessageKind,
    /// Size on air, bits.
    pub bits: u32,
}

/// Everything the stations did in one tick, before the channel carries it. Every message is
/// from one of its stations (the constructors check it), so the channel's groups of deliveries
/// line up with [`TickRecord::messages`] one for one.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TickRecord {
    tick: u32,
    stations: PerStation<StationTick>,
    messages: Vec<Message>,
}

/// A message of a hand-built [`TickRecord`] names no station of it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("message {index} is from {from}, but the tick has {stations} stations")]
pub struct MessageFromNoStation {
    /// The message's position.
    pub index: usize,
    /// The station it names.
    pub from: StationIndex,
    /// How many stations the tick has.
    pub stations: usize,
}

impl TickRecord {
    /// A record with the given messages (in the order the channel carries them), each from one
    /// of `stations`; a message from no station is refused.
    pub fn with_messages(
        tick: u32,
        stations: PerStation<StationTick>,
        messages: Vec<Message>,
    ) -> Result<Self, MessageFromNoStation> {
        if let Some((index, m)) =
            (messages.iter().enumerate()).find(|(_, m)| stations.get(m.from).is_none())
        {
            return Err(MessageFromNoStation {
                index,
                from: m.from,
                stations: stations.len(),
            });
        }
        Ok(TickRecord {
            tick,
            stations,
            messages,
        })
    }

    /// The tick.
    pub fn tick(&self) -> u32 {
        self.tick
    }

    /// The connected vehicles present, in the order the channel is given them.
    pub fn stations(&self) -> &PerStation<StationTick> {
        &self.stations
    }

    /// Every message of the tick, in the order the channel carries (and groups) them.
    pub fn messages(&self) -> &[Message] {
        &self.messages
    }

    /// The tick's record: every station's BSM of `bsm_bits`, then its CPM if it sent one, in
    /// station order.
    pub fn new(tick: u32, stations: PerStation<StationTick>, bsm_bits: u32) -> Self {
        let mut messages = Vec::with_capacity(stations.len() * 2);
        for (from, s) in stations.indexed() {
            messages.push(Message {
                from,
                kind: MessageKind::Bsm,
                bits: bsm_bits,
            });
            if let Some(cpm) = &s.cpm {
                messages.push(Message {
                    from,
                    kind: MessageKind::Cpm,
                    bits: cpm.bytes * 8,
                });
            }
        }
        TickRecord {
            tick,
            stations,
            messages,
        }
    }

    /// The CPM a message carries (`None` for a BSM).
    pub fn cpm_of(&self, m: &Message) -> Option<&SentCpm> {
        match m.kind {
            MessageKind::Bsm => None,
            MessageKind::Cpm => self.stations.get(m.from)?.cpm.as_ref(),
        }
    }

    /// Every CPM of the tick with its sender, in station order.
    pub fn cpms(&self) -> impl Iterator<Item = (StationIndex, &SentCpm)> {
        (self.stations.indexed()).filter_map(|(i, s)| s.cpm.as_ref().map(|c| (i, c)))
    }

    /// The stations as the channel takes them.
    pub fn channel_stations(&self) -> Vec<Station> {
        (self.stations.iter())
            .map(|s| Station {
                id: s.id,
                position: s.position,
            })
            .collect()
    }

    /// The messages as the channel takes them, in the same order (one for one: every message is
    /// from a station of the record).
    pub fn transmissions(&self) -> Vec<Transmission> {
        (self.messages.iter())
            .map(|m| {
                let s = &self.stations[m.from];
                Transmission {
                    sender: s.id,
                    position: s.position,
                    kind: m.kind,
                    bits: m.bits,
                }
            })
            .collect()
    }
}

/// A tick's record with what the channel made of it: its `outcome` for exactly the record's
/// [`TickRecord::transmissions`] and [`TickRecord::channel_stations`].
#[derive(Clone, Copy, Debug)]
pub struct Aired<'a> {
    /// The stations and their messages.
    pub record: &'a TickRecord,
    /// The channel's deliveries (grouped by message, in the record's order) and loads.
    pub outcome: &'a TickOutcome,
}

impl<'a> Aired<'a> {
    /// Every message with its attempted receptions (one per station within range, the sender
    /// left out; [`Delivery::station`] names the receiving station).
    pub fn messages(&self) -> impl Iterator<Item = (&'a Message, &'a [Delivery])> + 'a {
        let outcome = self.outcome;
        (self.record.messages.iter().enumerate()).map(move |(k, m)| (m, outcome.of(k)))
    }

    /// Message `k` of the record with its receptions.
    pub fn message(&self, k: usize) -> Option<(&'a Message, &'a [Delivery])> {
        Some((self.record.messages.get(k)?, self.outcome.of(k)))
    }

    /// The bits station `i` received this tick from the others (for its next ψ).
    pub fn received_bits(&self, i: StationIndex) -> u64 {
        self.outcome
            .received_bits
            .get(i.get())
            .copied()
            .unwrap_or(0)
    }
}
