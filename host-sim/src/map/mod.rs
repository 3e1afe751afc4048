//! Built-in maps: `town01` and `town02`, grids with the scale and layout of CARLA's towns.
//!
//! Both are grids of junctions joined by two-way roads with one 3.5 m lane each way (right-hand
//! traffic). A lane runs from the edge of one junction box to the edge of the next, its centre
//! line 1.75 m right of the road's centre line; what happens inside a junction box (the turn
//! paths) belongs to the traffic model, which derives it from the lane ends ([`graph`]).
//!
//! | map | grid | spacing (x × y) | road-surface bounds | junctions |
//! | --- | --- | --- | --- | --- |
//! | `town01` | 5 × 4, the vertical segments between rows 1 and 2 of the inner columns missing | 96.75 m × 107.33 m | 394 m × 329 m | 20: 16 T-junctions, 4 corner bends |
//! | `town02` | 4 × 4 | 65 m × 65 m (SUMO `netgenerate --grid.length 65`) | 202 m × 202 m | 16: 4 crossroads, 8 T-junctions, 4 corner bends |
//!
//! Every grid node is a [`Junction`](crate::world::Junction), as in a SUMO grid network, so
//! `town02` has the 16 junctions of a 4 × 4 grid. Control, the same rule on both maps:
//! nodes inside the outer ring get traffic lights, T-junctions on the outer ring get stop
//! signs, and the four corner bends (only turns, nothing conflicts) are `Priority`.
//!
//! Blocks are filled with buildings inset from the road edge by a 3 m sidewalk; street
//! furniture (trees, poles, signs, bus stops) stands in the kerb-side strip of the sidewalks
//! ([`furniture`]). Everything is deterministic: the furniture pattern is drawn from a fixed
//! per-map seed, never from the run seed.

pub mod furniture;
pub mod graph;
pub mod grid;

use crate::world::Map;

/// The names [`builtin`] accepts.
pub const BUILTIN_NAMES: [&str; 2] = ["town01", "town02"];

/// Why a map could not be built or analysed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MapError {
    /// The name is not one of the built-in maps.
    #[error("unknown built-in map `{name}`; allowed: {}", BUILTIN_NAMES.join(", "))]
    UnknownMap {
        /// The name asked for.
        name: String,
    },
    /// A lane has fewer than two points or zero length.
    #[error("lane `{lane}` has a degenerate shape ({points} points, {length_m:.2} m)")]
    DegenerateLane {
        /// Lane id.
        lane: String,
        /// Points in its shape.
        points: usize,
        /// Its length, metres.
        length_m: f32,
    },
    /// A lane's end is not near any junction, so no lane can follow it.
    #[error("lane `{lane}` ends at ({x:.1}, {y:.1}), {distance_m:.1} m from the nearest junction (limit {limit_m:.1} m)")]
    LaneEndsNowhere {
        /// Lane id.
        lane: String,
        /// End point x.
        x: f32,
        /// End point y.
        y: f32,
        /// Distance to the nearest junction centre, metres (infinite if the map has none).
        distance_m: f32,
        /// How near a lane end must be to a junction centre.
        limit_m: f32,
    },
    /// A lane starts away from every junction, so no lane leads into it.
    #[error("lane `{lane}` starts at ({x:.1}, {y:.1}), {distance_m:.1} m from the nearest junction (limit {limit_m:.1} m)")]
    LaneStartsNowhere {
        /// Lane id.
        lane: String,
        /// Start point x.
        x: f32,
        /// Start point y.
        y: f32,
        /// Distance to the nearest junction centre, metres.
        distance_m: f32,
        /// How near a lane start must be to a junction centre.
        limit_m: f32,
    },
    /// A lane has no successor at its junction (not even a U-turn).
    #[error("lane `{lane}` ends at junction `{junction}` where no lane leaves")]
    NoSuccessor {
        /// Lane id.
        lane: String,
        /// Junction id.
        junction: String,
    },
}

/// Build a built-in map by name: `town01` or `town02` (see the module docs for their layout).
pub fn builtin(name: &str) -> Result<Map, MapError> {
    match name {
        "town01" => Ok(grid::GridSpec::town01().build()),
        "town02" => Ok(grid::GridSpec::town02().build()),
        _ => Err(MapError::UnknownMap {
            name: name.to_string(),
        }),
    }
}
