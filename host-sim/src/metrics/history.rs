//! What every connected vehicle received over the last W ticks, kept per tick as bit matrices,
//! so "does ego v know agent a from V2X?" is one bit test per window tick, read-only and parallel.

use rayon::prelude::*;

use super::ids::IdIndex;
use super::{Reception, TickInput};

/// Receptions per parallel chunk.
const RECEPTION_CHUNK: usize = 8192;

/// A rows × columns bit matrix in one allocation.
#[derive(Clone, Debug, PartialEq, Eq)]
struct BitMatrix {
    words_per_row: usize,
    words: Vec<u64>,
}

impl BitMatrix {
    fn new(rows: usize, columns: usize) -> Self {
        let words_per_row = columns.div_ceil(64);
        BitMatrix {
            words_per_row,
            words: vec![0; rows * words_per_row],
        }
    }

    /// Sets the bit if `on` (without a branch on `on`: reception outcomes are coin flips).
    #[inline]
    fn set_if(&mut self, row: usize, column: usize, on: bool) {
        if let Some(word) = self.words.get_mut(row * self.words_per_row + column / 64) {
            *word |= u64::from(on) << (column % 64);
        }
    }

    #[inline]
    fn get(&self, row: usize, column: usize) -> bool {
        if column / 64 >= self.words_per_row {
            return false;
        }
        self.words
            .get(row * self.words_per_row + column / 64)
            .is_some_and(|w| w & (1 << (column % 64)) != 0)
    }

    /// `self |= other` (same shape).
    fn or(mut self, other: BitMatrix) -> BitMatrix {
        for (a, b) in self.words.iter_mut().zip(&other.words) {
            *a |= b;
        }
        self
    }
}

/// One tick's receptions.
#[derive(Clone, Debug)]
pub(super) struct TickHistory {
    /// The tick (all its CPMs were generated in it).
    pub tick: u32,
    /// Connected vehicle id → its index this tick.
    station_index: IdIndex,
    /// Agent id → its index this tick.
    agent_index: IdIndex,
    /// Station index × agent index: the agent was reported in a CPM delivered to the station.
    known: BitMatrix,
    /// Station index × station index: a BSM or CPM from the second reached the first.
    heard: BitMatrix,
}

impl TickHistory {
    /// Index this tick's deliveries. Receptions at receivers that are not connected vehicles of
    /// the tick, and CPM objects that are no agent of the tick, are ignored.
    pub fn new(input: &TickInput<'_>) -> Self {
        let n = input.vehicles.len();
        let station_index = IdIndex::new(input.vehicles.iter().map(|v| v.id));
        let agent_index = IdIndex::new(input.agents.iter().map(|a| a.id));
        let cpm_agents: Vec<Vec<usize>> = input
            .cpms
            .iter()
            .map(|cpm| {
                cpm.agents
                    .iter()
                    .filter_map(|&a| agent_index.get(a))
                    .collect()
            })
            .collect();
        let stations = &station_index;
        // Each chunk of receptions fills its own matrices; merged by OR, so the result does
        // not depend on how rayon splits the work.
        let known = input
            .cpm_receptions
            .par_chunks(RECEPTION_CHUNK)
            .fold(
                || BitMatrix::new(n, input.agents.len()),
                |mut known, chunk| {
                    // The delivered ones first, compacted without branching on the outcome.
                    let mut kept = vec![(0usize, 0usize); chunk.len()];
                    let mut n = 0;
                    for (rx, r) in at_stations(chunk, stations) {
                        kept[n] = (rx, r.index);
                        n += usize::from(r.delivered);
                    }
                    for &(rx, index) in &kept[..n] {
                        for &a in cpm_agents.get(index).into_iter().flatten() {
                            known.set_if(rx, a, true);
                        }
                    }
                    known
                },
            )
            .reduce(|| BitMatrix::new(n, input.agents.len()), BitMatrix::or);
        let heard = input
            .cpm_receptions
            .par_chunks(RECEPTION_CHUNK)
            .chain(input.bsm_receptions.par_chunks(RECEPTION_CHUNK))
            .fold(
                || BitMatrix::new(n, n),
                |mut heard, chunk| {
                    for (rx, r) in at_stations(chunk, stations) {
                        if let Some(tx) = stations.get(r.sender) {
                            heard.set_if(rx, tx, r.delivered);
                        }
                    }
                    heard
                },
            )
            .reduce(|| BitMatrix::new(n, n), BitMatrix::or);
        TickHistory {
            tick: input.tick,
            station_index,
            agent_index,
            known,
            heard,
        }
    }

    /// The index of station `id` in this tick, if it was a connected vehicle then.
    pub fn index_of(&self, id: u32) -> Option<usize> {
        self.station_index.get(id)
    }

    /// The index of agent `id` in this tick (the column of [`cpm_reported_at`]).
    ///
    /// [`cpm_reported_at`]: Self::cpm_reported_at
    pub fn agent_column(&self, id: u32) -> Option<usize> {
        self.agent_index.get(id)
    }

    /// Whether the station at index `ego` received, this tick, a CPM reporting the agent at
    /// index `agent` of this tick.
    #[inline]
    pub fn cpm_reported_at(&self, ego: usize, agent: usize) -> bool {
        self.known.get(ego, agent)
    }

    /// Whether the station at index `ego` received, this tick, a BSM or CPM from the station at
    /// index `from`.
    #[inline]
    pub fn heard_from_at(&self, ego: usize, from: usize) -> bool {
        self.heard.get(ego, from)
    }
}

/// The receptions of `chunk` at connected vehicles of the tick, with the receiver's station
/// index; delivered or not (the callers set bits only for delivered ones, without branching).
fn at_stations<'r>(
    chunk: &'r [Reception],
    stations: &'r IdIndex,
) -> impl Iterator<Item = (usize, &'r Reception)> + 'r {
    chunk
        .iter()
        .filter_map(|r| stations.get(r.receiver).map(|rx| (rx, r)))
}
