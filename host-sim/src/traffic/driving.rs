//! Vehicle state, leader search, and the position update of one tick.

use civs_firmware::messages::Pose;
use rand::Rng;

use crate::world::{Agent, AgentKind};

use super::geometry::Chain;
use super::idm::Leader;
use super::junction::{Junctions, STOP_BACKOFF_M};
use super::BuiltinTraffic;

/// Where a vehicle's front is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Segment {
    /// On a lane (index in `Map::lanes`).
    Lane(usize),
    /// On a junction movement's turn path (index in [`Junctions::movements`]).
    Movement(usize),
}

/// A road vehicle.
#[derive(Clone, Debug, PartialEq)]
pub struct Vehicle {
    /// Agent id (also its index in the agent list).
    pub id: u32,
    /// Kind.
    pub kind: AgentKind,
    /// Outline length, metres.
    pub length: f32,
    /// Outline width, metres.
    pub width: f32,
    /// Size class in [`Junctions::classes`].
    pub class: usize,
    /// Where its front is.
    pub segment: Segment,
    /// Arc length of its front along `segment`, metres.
    pub s: f32,
    /// Speed, m/s.
    pub v: f32,
    /// Acceleration over the last tick, m/s².
    pub a: f32,
    /// The movement it takes at the end of its current lane.
    pub next: usize,
    /// The movement it entered its current lane through (for the outline's rear part).
    pub came_from: Option<usize>,
    /// The movement it holds a junction reservation for.
    pub holding: Option<usize>,
    /// When it asked for its junction (stop signs: when it stopped at the line), seconds.
    pub arrival_s: Option<f64>,
    /// Whether it has stopped at the stop line of its current lane.
    pub stopped_at_line: bool,
    /// How long it has been standing, seconds.
    pub waiting_s: f32,
    /// Let through this tick but not yet committed (still able to stop before the line).
    pub tentative: bool,
}

impl Vehicle {
    /// A vehicle at rest with its front at `s` on `lane`, heading for movement `next`.
    pub fn new(
        id: usize,
        kind: AgentKind,
        (length, width): (f32, f32),
        class: usize,
        lane: usize,
        s: f32,
        next: usize,
    ) -> Vehicle {
        Vehicle {
            id: id as u32,
            kind,
            length,
            width,
            class,
            segment: Segment::Lane(lane),
            s,
            v: 0.0,
            a: 0.0,
            next,
            came_from: None,
            holding: None,
            arrival_s: None,
            stopped_at_line: false,
            waiting_s: 0.0,
            tentative: false,
        }
    }

    /// Whether it holds the junction at the end of its lane for its next movement.
    pub fn committed(&self) -> bool {
        self.holding == Some(self.next)
    }

    /// Whether it may drive on towards the junction at the end of its lane without braking
    /// for the line (committed, or let through this tick).
    pub fn granted(&self) -> bool {
        self.committed() || self.tentative
    }
}

/// Per-tick indexes, kept to avoid reallocating.
#[derive(Clone, Debug, Default)]
pub struct Scratch {
    /// Per lane, vehicles with their front on it, front-most first.
    pub on_lane: Vec<Vec<usize>>,
    /// Per entry lane, vehicles with their front on a movement leaving it, front-most first.
    pub in_box: Vec<Vec<usize>>,
    /// Per lane, packed length of its vehicles and claims (length + s0 + slack each), metres.
    pub occupancy: Vec<f32>,
    /// Per lane, the claims of vehicles holding a way into it that are not on it yet, metres.
    pub pending: Vec<f32>,
    /// Per junction, vehicles holding a reservation.
    pub holders: Vec<Vec<usize>>,
    /// Per vehicle, its rank on its lane or in its box list.
    pub rank: Vec<usize>,
}

impl Scratch {
    /// Empty indexes for a map and fleet size.
    pub fn new(lanes: usize, junctions: usize, vehicles: usize) -> Scratch {
        Scratch {
            on_lane: vec![Vec::new(); lanes],
            in_box: vec![Vec::new(); lanes],
            occupancy: vec![0.0; lanes],
            pending: vec![0.0; lanes],
            holders: vec![Vec::new(); junctions],
            rank: vec![0; vehicles],
        }
    }
}

/// Extra length counted per vehicle in a lane's occupancy beyond length + s0, metres: IDM
/// queues settle a little above s0.
pub const QUEUE_SLACK_M: f32 = 0.5;

/// What `v` takes of `lane`'s queue ([`BuiltinTraffic::has_room`]).
fn claim_of(v: &Vehicle, junctions: &Junctions, lane: usize, min_gap: f32) -> f32 {
    v.length + min_gap + QUEUE_SLACK_M + junctions.extra_claim(lane, v.class)
}

/// Draw the movement a vehicle takes at the end of `lane`, uniformly among the ways on.
pub fn draw_next(junctions: &Junctions, lane: usize, rng: &mut impl Rng) -> usize {
    let ways = &junctions.from_lane[lane];
    ways[rng.gen_range(0..ways.len())]
}

impl BuiltinTraffic {
    /// What one vehicle takes of a lane's queue: length + s0 + slack + its class's extra.
    pub(super) fn claim(&self, vehicle: usize, lane: usize) -> f32 {
        claim_of(
            &self.vehicles[vehicle],
            &self.junctions,
            lane,
            self.cfg.idm.min_gap_m,
        )
    }

    /// Whether `lane` has room for `vehicle`, so that once it enters the junction it can always
    /// get its rear past the release point: either the lane's vehicles and claims, packed at
    /// standstill gaps from its stop line, leave its claim free (the queue can only pack
    /// tighter), or the space behind the last vehicle on the lane, less the claims of those
    /// still on their way into it, already holds it (vehicles only move forward).
    pub(super) fn has_room(&self, lane: usize, vehicle: usize) -> bool {
        let claim = self.claim(vehicle, lane);
        if self.junctions.capacity(lane) - self.scratch.occupancy[lane] >= claim {
            return true;
        }
        let v = &self.vehicles[vehicle];
        let Some(&last) = self.scratch.on_lane[lane].last() else {
            return false;
        };
        let rear = self.vehicles[last].s - self.vehicles[last].length;
        let need = self.junctions.release_at[lane][v.class]
            + v.length
            + self.cfg.idm.min_gap_m
            + QUEUE_SLACK_M;
        rear - self.scratch.pending[lane] >= need
    }

    fn index(&mut self) {
        let sc = &mut self.scratch;
        for list in sc.on_lane.iter_mut().chain(sc.in_box.iter_mut()) {
            list.clear();
        }
        for (i, v) in self.vehicles.iter().enumerate() {
            match v.segment {
                Segment::Lane(l) => sc.on_lane[l].push(i),
                Segment::Movement(m) => sc.in_box[self.junctions.movements[m].from].push(i),
            }
        }
        let vehicles = &self.vehicles;
        for list in sc.on_lane.iter_mut().chain(sc.in_box.iter_mut()) {
            list.sort_by(|&a, &b| vehicles[b].s.total_cmp(&vehicles[a].s).then(a.cmp(&b)));
            for (k, &i) in list.iter().enumerate() {
                sc.rank[i] = k;
            }
        }
        let (j, s0) = (&self.junctions, self.cfg.idm.min_gap_m);
        for (l, occ) in sc.occupancy.iter_mut().enumerate() {
            *occ = sc.on_lane[l]
                .iter()
                .map(|&i| claim_of(&vehicles[i], j, l, s0))
                .sum();
        }
        sc.pending.iter_mut().for_each(|p| *p = 0.0);
        for v in vehicles {
            if let Some(m) = v.holding {
                let to = j.movements[m].to;
                if v.segment != Segment::Lane(to) {
                    let c = claim_of(v, j, to, s0);
                    sc.occupancy[to] += c;
                    sc.pending[to] += c;
                }
            }
        }
    }

    /// The leader of vehicle `i` and, if it may not enter its junction, the distance to its
    /// stop line.
    fn leader(&self, i: usize) -> (Option<Leader>, Option<f32>) {
        let me = &self.vehicles[i];
        let sc = &self.scratch;
        let lead = |j: usize, gap: f32| Leader {
            gap_m: gap,
            speed_mps: self.vehicles[j].v,
        };
        let nearest = |a: Option<Leader>, b: Option<Leader>| match (a, b) {
            (Some(x), Some(y)) => Some(if y.gap_m < x.gap_m { y } else { x }),
            (x, None) => x,
            (None, y) => y,
        };
        let rear = |j: usize| self.vehicles[j].s - self.vehicles[j].length;
        // The last vehicle on a lane, as a leader `offset` metres ahead of the lane's start.
        let last_on =
            |lane: usize, offset: f32| sc.on_lane[lane].last().map(|&j| lead(j, offset + rear(j)));
        match me.segment {
            Segment::Lane(l) => {
                let k = sc.rank[i];
                if k > 0 {
                    let j = sc.on_lane[l][k - 1];
                    return (Some(lead(j, rear(j) - me.s)), None);
                }
                let to_end = self.lanes[l].length() - me.s;
                let mv = &self.junctions.movements[me.next];
                let in_box = sc.in_box[l].last().map(|&j| lead(j, to_end + rear(j)));
                let beyond = last_on(mv.to, to_end + mv.path.length());
                let leader = nearest(in_box, beyond);
                let stop = (!me.granted()).then_some(self.junctions.stop_line[l][me.class] - me.s);
                (leader, stop)
            }
            Segment::Movement(m) => {
                let mv = &self.junctions.movements[m];
                let k = sc.rank[i];
                let ahead = (k > 0).then(|| {
                    let j = sc.in_box[mv.from][k - 1];
                    lead(j, rear(j) - me.s)
                });
                let beyond = last_on(mv.to, mv.path.length() - me.s);
                (nearest(ahead, beyond), None)
            }
        }
    }

    /// Advance the vehicles and pedestrians by one tick.
    pub(super) fn advance(&mut self, dt: f32) {
        self.time_s += dt as f64;
        self.index();
        self.grant_right_of_way(dt);
        let idm = self.cfg.idm;
        let approach = self.cfg.junction_approach_m;
        let mut updates = Vec::with_capacity(self.vehicles.len());
        for i in 0..self.vehicles.len() {
            let me = &self.vehicles[i];
            let (leader, stop) = self.leader(i);
            let v0 = match me.segment {
                Segment::Lane(l) => {
                    let lane_v0 = self.cfg.desired_speed(me.kind, self.lane_limits[l]);
                    let to_line = self.lanes[l].length() - me.s;
                    let turn_v = self
                        .cfg
                        .desired_speed(me.kind, self.junctions.movements[me.next].max_speed);
                    // Brake ahead of a turn to reach its speed at the line.
                    if self.scratch.rank[i] == 0 && to_line <= approach {
                        lane_v0.min(
                            (turn_v * turn_v + 2.0 * idm.comfortable_decel_mps2 * to_line.max(0.0))
                                .sqrt(),
                        )
                    } else {
                        lane_v0
                    }
                }
                Segment::Movement(m) => {
                    let mv = &self.junctions.movements[m];
                    self.cfg.desired_speed(me.kind, mv.max_speed)
                }
            };
            // Braking for the stop line: a standing obstacle just past the line, so that IDM
            // stops the front STOP_BACKOFF_M before it.
            let virtual_stop = stop.filter(|&d| d <= approach).map(|d| Leader {
                gap_m: d + idm.min_gap_m - STOP_BACKOFF_M,
                speed_mps: 0.0,
            });
            let effective = match (leader, virtual_stop) {
                (Some(a), Some(b)) => Some(if b.gap_m < a.gap_m { b } else { a }),
                (a, None) => a,
                (None, b) => b,
            };
            let acc = idm.acceleration(me.v, v0, effective);
            // Hard cap on the advance: never past the leader's present rear (leaders only move
            // forward), never over a stop line one may not cross.
            let mut cap = f32::INFINITY;
            if let Some(l) = leader {
                cap = cap.min((l.gap_m - 0.2).max(0.0));
            }
            if let Some(d) = stop {
                cap = cap.min(d.max(0.0));
            }
            updates.push((acc, cap));
        }
        for (i, (acc, cap)) in updates.into_iter().enumerate() {
            self.integrate(i, acc, cap, dt);
        }
        self.walk(dt);
    }

    fn integrate(&mut self, i: usize, acc: f32, cap: f32, dt: f32) {
        let v_old = self.vehicles[i].v;
        let (mut ds, mut v_new) = if v_old + acc * dt < 0.0 {
            (v_old * v_old / (-2.0 * acc), 0.0)
        } else {
            (v_old * dt + 0.5 * acc * dt * dt, v_old + acc * dt)
        };
        if ds > cap {
            ds = cap;
            v_new = v_new.min(cap / dt);
        }
        ds = ds.max(0.0);
        let me = &mut self.vehicles[i];
        me.a = (v_new - v_old) / dt;
        me.v = v_new;
        me.s += ds;
        me.waiting_s = if v_new < 0.1 { me.waiting_s + dt } else { 0.0 };
        match me.segment {
            Segment::Lane(l) => {
                let len = self.lanes[l].length();
                if me.s > len && me.committed() {
                    me.s -= len;
                    me.segment = Segment::Movement(me.next);
                } else if me.s > len {
                    me.s = len;
                }
            }
            Segment::Movement(m) => {
                let mv = &self.junctions.movements[m];
                let len = mv.path.length();
                if me.s > len {
                    me.s -= len;
                    me.segment = Segment::Lane(mv.to);
                    me.came_from = Some(m);
                    me.next = draw_next(&self.junctions, mv.to, &mut self.rng);
                    me.arrival_s = None;
                    me.stopped_at_line = false;
                }
            }
        }
        // Release the junction once the rear is clear of the box.
        if let Some(m) = me.holding {
            let mv = &self.junctions.movements[m];
            let clear = match me.segment {
                Segment::Lane(l) if l == mv.to => {
                    me.s - me.length >= self.junctions.release_at[l][me.class]
                }
                Segment::Lane(l) => l != mv.from,
                Segment::Movement(_) => false,
            };
            if clear {
                me.holding = None;
                let id = i;
                self.scratch.holders[mv.junction].retain(|&h| h != id);
            }
        }
    }

    fn walk(&mut self, dt: f32) {
        let speed = self.cfg.pedestrian_speed_mps;
        for w in &mut self.walkers {
            let len = self.tracks[w.track].length();
            w.s = (w.s + speed * dt) % len;
        }
    }

    /// Pose of a vehicle's outline centre: centred on its path and tangent to it
    /// ([`Chain::body`]), smooth through junctions.
    fn vehicle_pose(&self, v: &Vehicle) -> Pose {
        let chain = |m: usize| {
            let mv = &self.junctions.movements[m];
            Chain {
                entry: &self.lanes[mv.from],
                turn: &mv.path,
                exit: &self.lanes[mv.to],
            }
        };
        let ((x, y), heading) = match v.segment {
            Segment::Lane(l) => match v.came_from {
                Some(m) if v.s < v.length * 0.5 => {
                    let c = chain(m);
                    c.body(c.turn.length() + v.s, v.length)
                }
                _ => self.lanes[l].body(v.s, v.length),
            },
            Segment::Movement(m) => chain(m).body(v.s, v.length),
        };
        Pose { x, y, heading }
    }

    /// Every agent's state now, in id order.
    pub(super) fn current_agents(&self) -> Vec<Agent> {
        let mut out = Vec::with_capacity(self.vehicles.len() + self.walkers.len());
        for v in &self.vehicles {
            out.push(Agent {
                id: v.id,
                kind: v.kind,
                pose: self.vehicle_pose(v),
                speed: v.v,
                acceleration: v.a,
                length: v.length,
                width: v.width,
            });
        }
        let first = self.vehicles.len() as u32;
        for (k, w) in self.walkers.iter().enumerate() {
            let ((x, y), heading) = self.tracks[w.track].pose_at(w.s);
            out.push(Agent {
                id: first + k as u32,
                kind: AgentKind::Pedestrian,
                pose: Pose { x, y, heading },
                speed: self.cfg.pedestrian_speed_mps,
                acceleration: 0.0,
                length: super::PEDESTRIAN_SIZE_M.0,
                width: super::PEDESTRIAN_SIZE_M.1,
            });
        }
        out
    }
}
