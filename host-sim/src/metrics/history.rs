//! What every connected vehicle received over the last W ticks, kept per tick as bit sets, so
//! "does ego v know agent a from V2X?" is a few lookups per window tick, read-only and parallel.

use super::ids::{IdIndex, IdMap};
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
    /// Agent id → the indices of this tick's CPMs reporting it.
    reported_by: IdMap<u32, Vec<usize>>,
    /// Per station index: the CPMs (by index) delivered to it.
    cpm_delivered: Vec<Bits>,
    /// Per station index: the stations (by index) it received a BSM or CPM from.
    heard: Vec<Bits>,
}

impl TickHistory {
    /// Index this tick's deliveries. Receptions at receivers that are not connected vehicles of
    /// the tick are ignored.
    pub fn new(input: &TickInput<'_>) -> Self {
        let n = input.vehicles.len();
        let station_index = IdIndex::new(input.vehicles.iter().map(|v| v.id));
        let mut reported_by: IdMap<u32, Vec<usize>> = IdMap::default();
        for (c, cpm) in input.cpms.iter().enumerate() {
            for &agent in &cpm.agents {
                let list = reported_by.entry(agent).or_default();
                // An agent listed twice in one CPM counts once.
                if list.last() != Some(&c) {
                    list.push(c);
                }
            }
        }
        let mut cpm_delivered = vec![Bits::with_len(input.cpms.len()); n];
        let mut heard = vec![Bits::with_len(n); n];
        let delivered = input.cpm_receptions.iter().filter(|r| r.delivered);
        for r in delivered {
            if let Some(rx) = station_index.get(r.receiver) {
                cpm_delivered[rx].set(r.index);
                if let Some(tx) = station_index.get(r.sender) {
                    heard[rx].set(tx);
                }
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
            reported_by,
            cpm_delivered,
            heard,
        }
    }

    /// The index of station `id` in this tick, if it was a connected vehicle then.
    pub fn index_of(&self, id: u32) -> Option<usize> {
        self.station_index.get(id)
    }

    /// Whether the station at index `ego` received, this tick, a CPM reporting `agent`.
    pub fn cpm_reported(&self, ego: usize, agent: u32) -> bool {
        let (Some(list), Some(bits)) = (self.reported_by.get(&agent), self.cpm_delivered.get(ego))
        else {
            return false;
        };
        list.iter().any(|&c| bits.get(c))
    }

    /// Whether the station at index `ego` received, this tick, a BSM or CPM from station `from`.
    pub fn heard_from(&self, ego: usize, from: u32) -> bool {
        match (self.index_of(from), self.heard.get(ego)) {
            (Some(tx), Some(bits)) => bits.get(tx),
            _ => false,
        }
    }
}
