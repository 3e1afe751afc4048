//! What every connected vehicle received over the last W ticks, as bit matrices over *agent
//! slots*: per road user, the set of receivers that learnt of it, so "which receivers know this
//! road user from V2X, and since when?" is a handful of word operations per window tick.
//!
//! An agent keeps one slot (a bit column) for as long as it is present and for W ticks after it
//! was last seen; only then may another agent take the slot. Every bit of a window tick's rows
//! therefore names the same agent at every tick of the window, and the rows of different ticks
//! can be OR-ed as they are.

use crate::ids::IdMap;

/// "No slot" / "no row".
pub(super) const NONE: u32 = u32::MAX;

/// Stable bit columns for agent ids (see the module docs).
#[derive(Clone, Debug, Default)]
pub(super) struct Slots {
    slot_of: IdMap<u32, u32>,
    /// Per slot: its agent's id, or [`NONE`] when free.
    ids: Vec<u32>,
    /// Per slot: the last tick its agent was present.
    last_seen: Vec<u32>,
    /// Free slots, taken from the back.
    free: Vec<u32>,
}

impl Slots {
    /// Slots in use or kept (every slot index is below this).
    pub fn len(&self) -> usize {
        self.ids.len()
    }

    /// Account the agents present at `tick`: keep their slots, free the slots of agents absent
    /// for `window` ticks, give newcomers a slot. Returns each agent's slot, in input order.
    pub fn update(&mut self, tick: u32, ids: &[u32], window: u32) -> Vec<u32> {
        let mut slots = Vec::with_capacity(ids.len());
        for &id in ids {
            let slot = self.slot_of.get(&id).copied().unwrap_or(NONE);
            if slot != NONE {
                self.last_seen[slot as usize] = tick;
            }
            slots.push(slot);
        }
        for slot in 0..self.ids.len() {
            let id = self.ids[slot];
            if id != NONE && tick.saturating_sub(self.last_seen[slot]) >= window {
                self.slot_of.remove(&id);
                self.ids[slot] = NONE;
                self.free.push(slot as u32);
            }
        }
        for (slot, &id) in slots.iter_mut().zip(ids) {
            if *slot != NONE {
                continue;
            }
            // A repeated id of this tick has its slot already.
            if let Some(&s) = self.slot_of.get(&id) {
                *slot = s;
                continue;
            }
            let s = self.free.pop().unwrap_or_else(|| {
                self.ids.push(NONE);
                self.last_seen.push(0);
                self.ids.len() as u32 - 1
            });
            self.ids[s as usize] = id;
            self.last_seen[s as usize] = tick;
            self.slot_of.insert(id, s);
            *slot = s;
        }
        slots
    }
}

/// Sets bit `slot` of `row`.
#[inline]
pub(super) fn set_bit(row: &mut [u64], slot: usize) {
    if let Some(word) = row.get_mut(slot / 64) {
        *word |= 1 << (slot % 64);
    }
}

/// `a |= b` word by word.
#[inline]
pub(super) fn or_into(a: &mut [u64], b: &[u64]) {
    for (x, y) in a.iter_mut().zip(b) {
        *x |= y;
    }
}

/// One tick's deliveries: per agent slot, the receivers (connected vehicles, as slots) that
/// learnt of it.
#[derive(Clone, Debug)]
pub(super) struct TickHistory {
    /// The tick (all its CPMs were generated in it).
    pub tick: u32,
    /// Words per row (the slots of the tick, in 64-bit words).
    words: usize,
    /// Agent slot × receiver slot: the agent was reported in a CPM delivered to the receiver.
    known: Vec<u64>,
    /// Sender slot × receiver slot: a BSM or CPM from that connected vehicle reached the receiver.
    heard: Vec<u64>,
}

impl TickHistory {
    /// Empty matrices over `n_slots` slots.
    pub fn new(tick: u32, n_slots: usize) -> Self {
        let words = n_slots.div_ceil(64).max(1);
        TickHistory {
            tick,
            words,
            known: vec![0; n_slots * words],
            heard: vec![0; n_slots * words],
        }
    }

    /// Words per row.
    pub fn words(&self) -> usize {
        self.words
    }

    /// The receivers that got a CPM reporting the agent in `slot` this tick (empty beyond).
    #[inline]
    pub fn known_of(&self, slot: usize) -> &[u64] {
        row(&self.known, slot, self.words)
    }

    /// The receivers that heard from the connected vehicle in `slot` this tick.
    #[inline]
    pub fn heard_of(&self, slot: usize) -> &[u64] {
        row(&self.heard, slot, self.words)
    }

    /// Adds `receivers` (a row) to the agent in `slot`'s CPM knowledge.
    pub fn add_known(&mut self, slot: usize, receivers: &[u64]) {
        let start = slot * self.words;
        if let Some(dst) = self.known.get_mut(start..start + self.words) {
            or_into(dst, receivers);
        }
    }

    /// Adds `receivers` (a row) to those that heard from the sender in `slot`.
    pub fn add_heard(&mut self, slot: usize, receivers: &[u64]) {
        let start = slot * self.words;
        if let Some(dst) = self.heard.get_mut(start..start + self.words) {
            or_into(dst, receivers);
        }
    }
}

fn row(matrix: &[u64], slot: usize, words: usize) -> &[u64] {
    let start = slot * words;
    matrix.get(start..start + words).unwrap_or(&[])
}
