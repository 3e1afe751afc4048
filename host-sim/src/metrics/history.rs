//! What every connected vehicle received over the last W ticks, kept per tick as bit sets, so
//! "does ego v know agent a from V2X?" is a few lookups per window tick, read-only and parallel.

use super::ids::IdIndex;
use super::TickInput;

/// A fixed-size bit set.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
struct Bits(Vec<u64>);

impl Bits {
    fn with_len(n: usize) -> Self {
        Bits(vec![0; n.div_ceil(64)])
    }

    fn set(&mut self, i: usize) {
        if let Some(word) = self.0.get_mut(i / 64) {
            *word |= 1 << (i % 64);
        }
    }

    fn get(&self, i: usize) -> bool {
        self.0.get(i / 64).is_some_and(|w| w & (1 << (i % 64)) != 0)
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
    /// Per station index: the agents (by agent index) reported in the CPMs delivered to it.
    known: Vec<Bits>,
    /// Per station index: the stations (by index) it received a BSM or CPM from.
    heard: Vec<Bits>,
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
        let mut known = vec![Bits::with_len(input.agents.len()); n];
        let mut heard = vec![Bits::with_len(n); n];
        for r in input.cpm_receptions.iter().filter(|r| r.delivered) {
            let Some(rx) = station_index.get(r.receiver) else {
                continue;
            };
            for &a in cpm_agents.get(r.index).into_iter().flatten() {
                known[rx].set(a);
            }
            if let Some(tx) = station_index.get(r.sender) {
                heard[rx].set(tx);
            }
        }
        for r in input.bsm_receptions.iter().filter(|r| r.delivered) {
            if let (Some(rx), Some(tx)) =
                (station_index.get(r.receiver), station_index.get(r.sender))
            {
                heard[rx].set(tx);
            }
        }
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

    /// Whether the station at index `ego` received, this tick, a CPM reporting `agent`.
    pub fn cpm_reported(&self, ego: usize, agent: u32) -> bool {
        match (self.agent_index.get(agent), self.known.get(ego)) {
            (Some(a), Some(bits)) => bits.get(a),
            _ => false,
        }
    }

    /// Whether the station at index `ego` received, this tick, a BSM or CPM from station `from`.
    pub fn heard_from(&self, ego: usize, from: u32) -> bool {
        match (self.index_of(from), self.heard.get(ego)) {
            (Some(tx), Some(bits)) => bits.get(tx),
            _ => false,
        }
    }
}
