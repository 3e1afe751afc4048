//! Right of way at junctions: who may enter the box this tick (rules in the module docs of
//! [`traffic`](super)).

use rand::Rng;

use crate::world::JunctionControl;

use super::junction::Aspect;
use super::BuiltinTraffic;

/// A vehicle counts as stopped at its line below this speed, m/s.
pub const STOPPED_SPEED_MPS: f32 = 0.2;
/// ... with its front at most this far before the line, metres.
pub const STOPPED_WITHIN_M: f32 = 2.0;

impl BuiltinTraffic {
    /// Update stop-sign and arrival bookkeeping and grant junction entries for this tick.
    pub(super) fn grant_right_of_way(&mut self, dt: f32) {
        let now = self.time_s;
        let b = self.cfg.idm.comfortable_decel_mps2;
        for v in &mut self.vehicles {
            v.tentative = false;
        }
        // Distance before the line within which a vehicle must know: it could no longer stop
        // comfortably (v²/2b), plus one tick of travel and a metre.
        let commit_distance = |v: f32| v * v / (2.0 * b) + v * dt + 1.0;
        // Candidates per junction: (arrival, id, vehicle).
        let mut candidates: Vec<Vec<(f64, u32, usize)>> =
            vec![Vec::new(); self.junctions.plans.len()];
        for lane in 0..self.lanes.len() {
            let Some(&i) = self.scratch.on_lane[lane].first() else {
                continue;
            };
            let j = self.graph.end_junction[lane];
            let control = self.junctions.plans[j].control;
            let to_line =
                self.junctions.stop_line[lane][self.vehicles[i].class] - self.vehicles[i].s;
            let v = &mut self.vehicles[i];
            if v.committed() || to_line > self.cfg.junction_approach_m {
                continue;
            }
            // A reservation still held from the last junction (very short lanes): wait.
            if v.holding.is_some() {
                continue;
            }
            if v.v < STOPPED_SPEED_MPS && to_line <= STOPPED_WITHIN_M {
                v.stopped_at_line = true;
            }
            let permitted = match control {
                JunctionControl::Priority => true,
                JunctionControl::StopSign => v.stopped_at_line,
                JunctionControl::TrafficLight => {
                    match self.junctions.aspect(j, self.lane_axis[lane], now) {
                        Aspect::Green => true,
                        // Amber: go only if stopping comfortably before the line is impossible.
                        Aspect::Amber => v.v * v.v / (2.0 * b) > to_line,
                        Aspect::Red => false,
                    }
                }
            };
            if v.arrival_s.is_none() && (control != JunctionControl::StopSign || v.stopped_at_line)
            {
                v.arrival_s = Some(now);
            }
            if !permitted {
                continue;
            }
            let id = v.id;
            let arrival = v.arrival_s.unwrap_or(now);
            // A vehicle that has stood long before a full exit picks another way on.
            let exit = self.junctions.movements[self.vehicles[i].next].to;
            if !self.has_room(exit, i) && self.vehicles[i].waiting_s >= self.cfg.reroute_after_s {
                let ways: Vec<usize> = self.junctions.from_lane[lane]
                    .iter()
                    .copied()
                    .filter(|&m| self.has_room(self.junctions.movements[m].to, i))
                    .collect();
                if !ways.is_empty() {
                    let pick = ways[self.rng.gen_range(0..ways.len())];
                    self.vehicles[i].next = pick;
                }
            }
            candidates[j].push((arrival, id, i));
        }
        for (j, mut list) in candidates.into_iter().enumerate() {
            if list.is_empty() {
                continue;
            }
            list.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            // An exit lane a vehicle has waited long for (a bus needs much of it) is kept for
            // that vehicle: no one else is let into it until it fits, so big vehicles are not
            // starved by small ones filling every gap.
            let mut kept_for: Vec<(usize, usize)> = Vec::new();
            for &(_, _, i) in &list {
                let exit = self.junctions.movements[self.vehicles[i].next].to;
                let starved = self.vehicles[i].waiting_s >= self.cfg.reroute_after_s
                    && !self.has_room(exit, i);
                if starved && !kept_for.iter().any(|&(x, _)| x == exit) {
                    kept_for.push((exit, i));
                }
            }
            // Movements of candidates earlier in arrival order, let through or not: a later
            // candidate conflicting with any of them waits (first come, first served).
            let mut earlier: Vec<(usize, usize)> = Vec::new();
            for (_, _, i) in list {
                let m = self.vehicles[i].next;
                let me = (m, self.vehicles[i].class);
                let exit = self.junctions.movements[m].to;
                if !self.has_room(exit, i) || kept_for.iter().any(|&(x, k)| x == exit && k != i) {
                    continue;
                }
                let held = self.scratch.holders[j].iter().filter_map(|&h| {
                    self.vehicles[h]
                        .holding
                        .map(|hm| (hm, self.vehicles[h].class))
                });
                let blocked = held
                    .chain(earlier.iter().copied())
                    .any(|other| self.junctions.conflict(me, other));
                earlier.push(me);
                if blocked {
                    continue;
                }
                let lane = self.junctions.movements[m].from;
                let to_line =
                    self.junctions.stop_line[lane][self.vehicles[i].class] - self.vehicles[i].s;
                if to_line > commit_distance(self.vehicles[i].v) {
                    // Free to go but still far: drive on without braking for the line, and
                    // decide again next tick; the junction is held only once committed.
                    self.vehicles[i].tentative = true;
                    continue;
                }
                self.vehicles[i].holding = Some(m);
                self.scratch.holders[j].push(i);
                let claim = self.claim(i, exit);
                self.scratch.occupancy[exit] += claim;
                self.scratch.pending[exit] += claim;
            }
        }
    }
}
