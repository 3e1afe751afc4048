//! The directed lane graph of a map: which lanes leave the end of each lane, through which
//! junction, with which turn.
//!
//! It is derived from geometry alone, so it works for any [`Map`] whose lanes start and end
//! near junction centres: a lane belongs at its end to the nearest junction centre (within
//! [`JUNCTION_REACH_M`]), and its successors are the other lanes that start at that junction.
//! U-turns are kept only where a lane has no other way on (a dead end).

use crate::world::{Map, Point};

use super::MapError;

/// How near a lane's end (or start) must be to a junction centre to belong to it, metres.
pub const JUNCTION_REACH_M: f32 = 25.0;

/// The kind of movement from one lane into the next, from the change of heading.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Turn {
    /// Heading change within ±30°.
    Straight,
    /// Clockwise by 30° to 150°.
    Right,
    /// Counter-clockwise by 30° to 150°.
    Left,
    /// More than 150° either way.
    UTurn,
}

/// One way on from the end of a lane.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Connection {
    /// Index of the next lane in `Map::lanes`.
    pub to: usize,
    /// Index of the junction passed, in `Map::junctions`.
    pub junction: usize,
    /// The kind of turn.
    pub turn: Turn,
    /// Heading change, radians, counter-clockwise positive, in (-π, π].
    pub angle: f32,
}

/// The lane graph.
#[derive(Clone, Debug, PartialEq)]
pub struct LaneGraph {
    /// Per lane, its successors, sorted from the rightmost turn to the leftmost.
    pub successors: Vec<Vec<Connection>>,
    /// Per lane, the junction at its start.
    pub start_junction: Vec<usize>,
    /// Per lane, the junction at its end.
    pub end_junction: Vec<usize>,
}

/// Heading of the segment `a → b`, radians counter-clockwise from east.
pub fn heading(a: Point, b: Point) -> f32 {
    (b.1 - a.1).atan2(b.0 - a.0)
}

/// `angle` wrapped into (-π, π].
pub fn wrap_angle(angle: f32) -> f32 {
    let tau = core::f32::consts::TAU;
    let mut a = angle % tau;
    if a <= -core::f32::consts::PI {
        a += tau;
    } else if a > core::f32::consts::PI {
        a -= tau;
    }
    a
}

/// Classify a heading change (radians, counter-clockwise positive).
pub fn classify_turn(angle: f32) -> Turn {
    let deg = wrap_angle(angle).to_degrees();
    if deg.abs() <= 30.0 {
        Turn::Straight
    } else if deg.abs() > 150.0 {
        Turn::UTurn
    } else if deg > 0.0 {
        Turn::Left
    } else {
        Turn::Right
    }
}

fn nearest_junction(map: &Map, p: Point) -> Option<(usize, f32)> {
    map.junctions
        .iter()
        .enumerate()
        .map(|(k, j)| {
            (
                k,
                ((j.center.0 - p.0).powi(2) + (j.center.1 - p.1).powi(2)).sqrt(),
            )
        })
        .min_by(|a, b| a.1.total_cmp(&b.1))
}

impl LaneGraph {
    /// Derive the lane graph from the map's geometry (see the module docs).
    pub fn build(map: &Map) -> Result<LaneGraph, MapError> {
        let n = map.lanes.len();
        let mut start_junction = Vec::with_capacity(n);
        let mut end_junction = Vec::with_capacity(n);
        for lane in &map.lanes {
            let (first, last) = match (lane.shape.first(), lane.shape.last()) {
                (Some(&f), Some(&l)) if lane.shape.len() >= 2 && f != l => (f, l),
                _ => {
                    return Err(MapError::DegenerateLane {
                        lane: lane.id.clone(),
                        points: lane.shape.len(),
                        length_m: 0.0,
                    })
                }
            };
            let (js, ds) = nearest_junction(map, first).unwrap_or((usize::MAX, f32::INFINITY));
            if ds > JUNCTION_REACH_M {
                return Err(MapError::LaneStartsNowhere {
                    lane: lane.id.clone(),
                    x: first.0,
                    y: first.1,
                    distance_m: ds,
                    limit_m: JUNCTION_REACH_M,
                });
            }
            let (je, de) = nearest_junction(map, last).unwrap_or((usize::MAX, f32::INFINITY));
            if de > JUNCTION_REACH_M {
                return Err(MapError::LaneEndsNowhere {
                    lane: lane.id.clone(),
                    x: last.0,
                    y: last.1,
                    distance_m: de,
                    limit_m: JUNCTION_REACH_M,
                });
            }
            start_junction.push(js);
            end_junction.push(je);
        }
        let mut successors = Vec::with_capacity(n);
        for (a, lane) in map.lanes.iter().enumerate() {
            let s = &lane.shape;
            let end_heading = heading(s[s.len() - 2], s[s.len() - 1]);
            let j = end_junction[a];
            let mut next: Vec<Connection> = (0..n)
                .filter(|&b| b != a && start_junction[b] == j)
                .map(|b| {
                    let t = &map.lanes[b].shape;
                    let angle = wrap_angle(heading(t[0], t[1]) - end_heading);
                    Connection {
                        to: b,
                        junction: j,
                        turn: classify_turn(angle),
                        angle,
                    }
                })
                .collect();
            if next.iter().any(|c| c.turn != Turn::UTurn) {
                next.retain(|c| c.turn != Turn::UTurn);
            }
            if next.is_empty() {
                return Err(MapError::NoSuccessor {
                    lane: lane.id.clone(),
                    junction: map.junctions[j].id.clone(),
                });
            }
            next.sort_by(|x, y| x.angle.total_cmp(&y.angle));
            successors.push(next);
        }
        Ok(LaneGraph {
            successors,
            start_junction,
            end_junction,
        })
    }
}
