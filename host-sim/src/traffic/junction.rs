//! Junctions as the traffic model sees them: movements (lane → turn path → lane), which
//! movements conflict, and traffic-light phases.
//!
//! Conflicts come from swept outlines: a movement's sweep is the outline of the largest road
//! vehicle of the run (inflated by [`SWEEP_MARGIN_M`]) sampled every metre from its front at the
//! end of its entry lane until its rear is [`MAX_RELEASE_M`] into the exit lane. Two movements
//! conflict when their sweeps overlap or they share the exit lane; movements from the same entry
//! lane never conflict (their vehicles follow each other). A second table does the same with
//! car-sized sweeps, for when both vehicles are no bigger than a car ([`Junctions::conflict`]).
//!
//! Long vehicles cut inside curves and swing out at their ends, so a bus turning at a small
//! junction can reach over a vehicle waiting at another approach. Each entry lane therefore
//! gets, per vehicle size class, a stop line set back from its end just far enough (in 0.5 m
//! steps up to [`MAX_SETBACK_M`]) that no other movement's sweep reaches a vehicle of that
//! class waiting there, and each exit lane a release point (at least [`RELEASE_MARGIN_M`], at
//! most [`MAX_RELEASE_M`] in) past which a vehicle's rear is clear of every other sweep. This
//! is what makes "vehicles on compatible movements, waiting or
//! released, never overlap" true by construction.

use serde::{Deserialize, Serialize};

use crate::map::graph::{LaneGraph, Turn};
use crate::world::{JunctionControl, Map};

use super::geometry::{Chain, Obb, Path};
use super::BuiltinTrafficError;

/// Vehicles stopped for a line stand this far before it, metres.
pub const STOP_BACKOFF_M: f32 = 0.5;

/// Inflation of swept outlines on every side, metres.
pub const SWEEP_MARGIN_M: f32 = 0.1;
/// A vehicle holds its junction reservation at least until its rear is this far into the exit
/// lane, metres.
pub const RELEASE_MARGIN_M: f32 = 1.0;
/// Farthest release point into an exit lane, metres.
pub const MAX_RELEASE_M: f32 = 6.0;
/// Farthest a stop line is set back from its lane's end, metres.
pub const MAX_SETBACK_M: f32 = 8.0;
/// Lateral acceleration that sets the speed through a turn, `v = sqrt(a_lat · R)`, m/s².
pub const TURN_LATERAL_ACCEL_MPS2: f32 = 2.0;

/// Traffic-light timing, per axis; the cycle is green, amber, all-red for east–west, then the
/// same for north–south. Junction `k` starts its cycle [`SignalTiming::offset_step_s`] × `k` late.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SignalTiming {
    /// Green per axis, seconds.
    pub green_s: f32,
    /// Amber after each green, seconds.
    pub amber_s: f32,
    /// All-red after each amber, seconds.
    pub all_red_s: f32,
    /// Cycle offset between consecutive junctions, seconds.
    pub offset_step_s: f32,
}

impl Default for SignalTiming {
    fn default() -> Self {
        SignalTiming {
            green_s: 12.0,
            amber_s: 3.0,
            all_red_s: 2.0,
            offset_step_s: 7.0,
        }
    }
}

impl SignalTiming {
    /// Length of the whole cycle, seconds.
    pub fn cycle_s(&self) -> f32 {
        2.0 * (self.green_s + self.amber_s + self.all_red_s)
    }
}

/// Signal axis of an approach, from the heading of the lane's end.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Axis {
    /// Heading within 45° of east or west.
    EastWest,
    /// Heading within 45° of north or south.
    NorthSouth,
}

impl Axis {
    /// The axis of a heading (radians).
    pub fn of_heading(h: f32) -> Axis {
        if h.cos().abs() >= h.sin().abs() {
            Axis::EastWest
        } else {
            Axis::NorthSouth
        }
    }
}

/// What a traffic light shows an approach.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Aspect {
    /// Go.
    Green,
    /// Stop unless too close to stop comfortably.
    Amber,
    /// Stop.
    Red,
}

/// One way through a junction.
#[derive(Clone, Debug, PartialEq)]
pub struct Movement {
    /// Entry lane.
    pub from: usize,
    /// Exit lane.
    pub to: usize,
    /// Junction index.
    pub junction: usize,
    /// Index among the junction's movements.
    pub local: usize,
    /// Kind of turn.
    pub turn: Turn,
    /// Turn path, from the entry lane's end to the exit lane's start.
    pub path: Path,
    /// Speed through the turn, m/s (lane limit, lowered for curves).
    pub max_speed: f32,
}

/// A junction's movements and their conflicts.
#[derive(Clone, Debug, PartialEq)]
pub struct JunctionPlan {
    /// Control.
    pub control: JunctionControl,
    /// Global movement indices.
    pub movements: Vec<usize>,
    /// `conflicts[a][b]` over local indices, for the largest vehicles.
    pub conflicts: Vec<Vec<bool>>,
    /// The same for two vehicles no bigger than a car.
    pub car_conflicts: Vec<Vec<bool>>,
    /// Signal offset, seconds.
    pub offset_s: f32,
}

/// All movements of a map and the junction plans.
#[derive(Clone, Debug, PartialEq)]
pub struct Junctions {
    /// Every movement.
    pub movements: Vec<Movement>,
    /// Per lane, the movements leaving its end (rightmost first).
    pub from_lane: Vec<Vec<usize>>,
    /// Per junction.
    pub plans: Vec<JunctionPlan>,
    /// Vehicle size classes `(length, width)` the analysis was made for; class 0 is the car.
    pub classes: Vec<(f32, f32)>,
    /// Per lane and class, the arc length of its stop line (its end, or set back from it).
    pub stop_line: Vec<Vec<f32>>,
    /// Per lane and class, how far into it a vehicle's rear must be to release the junction, m.
    pub release_at: Vec<Vec<f32>>,
    timing: SignalTiming,
}

fn sweep(m: &Movement, lanes: &[Path], length: f32, width: f32) -> Vec<Obb> {
    let chain = Chain {
        entry: &lanes[m.from],
        turn: &m.path,
        exit: &lanes[m.to],
    };
    let path_len = m.path.length();
    let mut out = Vec::new();
    let mut front = 0.0;
    while front <= path_len + length + MAX_RELEASE_M {
        let (center, heading) = chain.body(front, length);
        out.push(Obb {
            center,
            heading,
            half_length: length * 0.5 + SWEEP_MARGIN_M,
            half_width: width * 0.5 + SWEEP_MARGIN_M,
        });
        front += 1.0;
    }
    out
}

fn any_overlap(a: &[Obb], b: &[Obb]) -> bool {
    a.iter().any(|x| b.iter().any(|y| x.overlaps(y)))
}

impl Junctions {
    /// Build movements from the lane graph and analyse every junction for vehicles of the size
    /// `classes` (`(length, width)`, class 0 the car): sweeps with the largest length and width,
    /// stop lines and release points per class.
    pub fn build(
        map: &Map,
        graph: &LaneGraph,
        lanes: &[Path],
        classes: &[(f32, f32)],
        timing: SignalTiming,
    ) -> Result<Junctions, BuiltinTrafficError> {
        let (length, width) = classes
            .iter()
            .fold((0.0f32, 0.0f32), |(l, w), &(cl, cw)| (l.max(cl), w.max(cw)));
        let mut movements = Vec::new();
        let mut from_lane = vec![Vec::new(); map.lanes.len()];
        let mut per_junction: Vec<Vec<usize>> = vec![Vec::new(); map.junctions.len()];
        for (from, succ) in graph.successors.iter().enumerate() {
            for c in succ {
                let (entry, exit) = (&lanes[from], &lanes[c.to]);
                let path = Path::turn(
                    entry.end(),
                    entry.end_heading(),
                    exit.start(),
                    exit.start_heading(),
                );
                let limit = map.lanes[from].speed_limit.min(map.lanes[c.to].speed_limit);
                let max_speed = if c.angle.abs() < 0.3 {
                    limit
                } else {
                    let radius = path.length() / c.angle.abs();
                    limit.min((TURN_LATERAL_ACCEL_MPS2 * radius).sqrt())
                };
                let index = movements.len();
                let local = per_junction[c.junction].len();
                per_junction[c.junction].push(index);
                from_lane[from].push(index);
                movements.push(Movement {
                    from,
                    to: c.to,
                    junction: c.junction,
                    local,
                    turn: c.turn,
                    path,
                    max_speed,
                });
            }
        }
        let mut plans = Vec::with_capacity(map.junctions.len());
        let mut stop_line: Vec<Vec<f32>> = lanes
            .iter()
            .map(|p| vec![p.length(); classes.len()])
            .collect();
        let mut release_at = vec![vec![RELEASE_MARGIN_M; classes.len()]; lanes.len()];
        for (j, list) in per_junction.into_iter().enumerate() {
            let sweeps: Vec<Vec<Obb>> = list
                .iter()
                .map(|&m| sweep(&movements[m], lanes, length, width))
                .collect();
            let entries: Vec<usize> = (0..lanes.len())
                .filter(|&l| graph.end_junction[l] == j)
                .collect();
            let exits: Vec<usize> = (0..lanes.len())
                .filter(|&l| graph.start_junction[l] == j)
                .collect();
            let vehicle_at = |lane: usize, front_s: f32, (length, width): (f32, f32)| {
                let (center, heading) = lanes[lane].body(front_s, length);
                Obb {
                    center,
                    heading,
                    half_length: length * 0.5,
                    half_width: width * 0.5,
                }
            };
            // Whether a vehicle on `lane` with its front at `front_s` is clear of every sweep
            // of this junction's movements that neither come from nor go to `lane`.
            let clear = |lane: usize, front_s: f32, class: (f32, f32)| {
                let obb = vehicle_at(lane, front_s, class);
                list.iter().zip(&sweeps).all(|(&m, sw)| {
                    let mv = &movements[m];
                    mv.from == lane || mv.to == lane || !sw.iter().any(|s| s.overlaps(&obb))
                })
            };
            let tight = |lane: usize| BuiltinTrafficError::JunctionTooTight {
                junction: map.junctions[j].id.clone(),
                lane: map.lanes[lane].id.clone(),
                max_setback_m: MAX_SETBACK_M,
                max_release_m: MAX_RELEASE_M,
            };
            for (c, &class) in classes.iter().enumerate() {
                for &e in &entries {
                    let len = lanes[e].length();
                    let setback = (0..=(MAX_SETBACK_M * 2.0) as usize)
                        .map(|k| k as f32 * 0.5)
                        .find(|&b| clear(e, len - b, class))
                        .ok_or_else(|| tight(e))?;
                    stop_line[e][c] = len - setback;
                }
                for &x in &exits {
                    let release = (0..=((MAX_RELEASE_M - RELEASE_MARGIN_M) * 2.0) as usize)
                        .map(|k| RELEASE_MARGIN_M + k as f32 * 0.5)
                        .find(|&r| clear(x, r + class.0, class))
                        .ok_or_else(|| tight(x))?;
                    release_at[x][c] = release;
                }
            }
            let car_sweeps: Vec<Vec<Obb>> = list
                .iter()
                .map(|&m| sweep(&movements[m], lanes, classes[0].0, classes[0].1))
                .collect();
            let n = list.len();
            let mut conflicts = vec![vec![false; n]; n];
            let mut car_conflicts = vec![vec![false; n]; n];
            for a in 0..n {
                for b in (a + 1)..n {
                    let (ma, mb) = (&movements[list[a]], &movements[list[b]]);
                    let apart = ma.from == mb.from;
                    let merge = ma.to == mb.to;
                    let c = !apart && (merge || any_overlap(&sweeps[a], &sweeps[b]));
                    conflicts[a][b] = c;
                    conflicts[b][a] = c;
                    let c = !apart && (merge || any_overlap(&car_sweeps[a], &car_sweeps[b]));
                    car_conflicts[a][b] = c;
                    car_conflicts[b][a] = c;
                }
            }
            let offset_s =
                (j as f32 * timing.offset_step_s) % timing.cycle_s().max(f32::MIN_POSITIVE);
            plans.push(JunctionPlan {
                control: map.junctions[j].control,
                movements: list,
                conflicts,
                car_conflicts,
                offset_s,
            });
        }
        Ok(Junctions {
            movements,
            from_lane,
            plans,
            classes: classes.to_vec(),
            stop_line,
            release_at,
            timing,
        })
    }

    /// Length of `lane` a queue of cars can use: from its release point to its stop line less
    /// the standing distance before the line, metres.
    pub fn capacity(&self, lane: usize) -> f32 {
        self.stop_line[lane][0] - STOP_BACKOFF_M - self.release_at[lane][0]
    }

    /// What a vehicle of `class` costs a lane's queue beyond a car's accounting: its stop line
    /// set back further (if it ends up first) and its release point further in (if last),
    /// metres. Counting both for every such vehicle keeps the room check conservative.
    pub fn extra_claim(&self, lane: usize, class: usize) -> f32 {
        (self.stop_line[lane][0] - self.stop_line[lane][class]).max(0.0)
            + (self.release_at[lane][class] - self.release_at[lane][0]).max(0.0)
    }

    /// Whether a class is no bigger than a car (class 0) in both length and width.
    pub fn car_sized(&self, class: usize) -> bool {
        let (car, c) = (self.classes[0], self.classes[class]);
        c.0 <= car.0 && c.1 <= car.1
    }

    /// Whether movement `a` taken by a vehicle of class `class_a` conflicts with movement `b`
    /// taken by one of class `class_b` (global movement indices; movements of different
    /// junctions never conflict).
    pub fn conflict(&self, (a, class_a): (usize, usize), (b, class_b): (usize, usize)) -> bool {
        let (ma, mb) = (&self.movements[a], &self.movements[b]);
        if ma.junction != mb.junction {
            return false;
        }
        let plan = &self.plans[ma.junction];
        let table = if self.car_sized(class_a) && self.car_sized(class_b) {
            &plan.car_conflicts
        } else {
            &plan.conflicts
        };
        table[ma.local][mb.local]
    }

    /// What junction `junction`'s light shows the approach on `axis` at time `t_s`
    /// (`Green` at junctions without lights).
    pub fn aspect(&self, junction: usize, axis: Axis, t_s: f64) -> Aspect {
        let plan = &self.plans[junction];
        if plan.control != JunctionControl::TrafficLight {
            return Aspect::Green;
        }
        let tm = &self.timing;
        let cycle = tm.cycle_s() as f64;
        let mut phase = (t_s + plan.offset_s as f64).rem_euclid(cycle);
        if axis == Axis::NorthSouth {
            phase = (phase + cycle * 0.5).rem_euclid(cycle);
        }
        if phase < tm.green_s as f64 {
            Aspect::Green
        } else if phase < (tm.green_s + tm.amber_s) as f64 {
            Aspect::Amber
        } else {
            Aspect::Red
        }
    }
}
