//! Pedestrians walking round the blocks on the sidewalks, not interacting with vehicles.
//!
//! A block's sidewalk is found from the lane graph: following the rightmost way on from a lane
//! again and again circles a block clockwise (the outer boundary of the network is circled
//! counter-clockwise and is left out). Each block has two walking tracks behind the furniture
//! strip: [`WITH_LANES_OFFSET_M`] from the kerb walked clockwise and [`AGAINST_LANES_OFFSET_M`]
//! walked counter-clockwise, so walkers meeting each other never collide; walkers on one track
//! all walk at the same speed at least [`MIN_SPACING_M`] apart, so they never catch up.

use crate::map::graph::LaneGraph;
use crate::world::{Map, Point};

use super::geometry::Path;

/// Offset of the clockwise track from the kerb, metres (sidewalk: 3 m, furniture at 0.6 m).
pub const WITH_LANES_OFFSET_M: f32 = 1.5;
/// Offset of the counter-clockwise track from the kerb, metres.
pub const AGAINST_LANES_OFFSET_M: f32 = 2.3;
/// Least arc-length spacing of walkers on one track, metres.
pub const MIN_SPACING_M: f32 = 2.0;

/// The clockwise lane cycles around blocks, each as lane indices in walking order.
pub fn block_cycles(map: &Map, graph: &LaneGraph) -> Vec<Vec<usize>> {
    let mut used = vec![false; map.lanes.len()];
    let mut cycles = Vec::new();
    for start in 0..map.lanes.len() {
        if used[start] {
            continue;
        }
        let mut cycle = vec![start];
        let mut at = start;
        let closed = loop {
            let Some(next) = graph.successors[at].first().map(|c| c.to) else {
                break false;
            };
            if next == start {
                break true;
            }
            if cycle.contains(&next) || cycle.len() > map.lanes.len() {
                break false;
            }
            cycle.push(next);
            at = next;
        };
        for &l in &cycle {
            used[l] = true;
        }
        if closed && signed_area(&polygon(map, &cycle, WITH_LANES_OFFSET_M)) < 0.0 {
            cycles.push(cycle);
        }
    }
    cycles
}

/// The walking polygon of a cycle at `kerb_offset`: each lane's line and each turn path between
/// consecutive lanes, moved to the right of travel by half the lane width plus `kerb_offset`.
/// Round the corners the track is concentric with the right-turn path, so it keeps the same
/// distance from turning vehicles as from the kerb.
fn polygon(map: &Map, cycle: &[usize], kerb_offset: f32) -> Vec<Point> {
    let mut pts = Vec::new();
    for (k, &lane) in cycle.iter().enumerate() {
        let next = cycle[(k + 1) % cycle.len()];
        let (a, b) = (
            Path::polyline(&map.lanes[lane].shape),
            Path::polyline(&map.lanes[next].shape),
        );
        let off = map.lanes[lane].width * 0.5 + kerb_offset;
        let right = |(p, h): (Point, f32)| (p.0 + h.sin() * off, p.1 - h.cos() * off);
        pts.push(right((a.start(), a.start_heading())));
        let turn = Path::turn(a.end(), a.end_heading(), b.start(), b.start_heading());
        for q in 0..=CORNER_SAMPLES {
            pts.push(right(
                turn.pose_at(turn.length() * q as f32 / CORNER_SAMPLES as f32),
            ));
        }
    }
    pts
}

/// Samples of a track round one corner.
const CORNER_SAMPLES: usize = 8;

fn signed_area(pts: &[Point]) -> f32 {
    let n = pts.len();
    (0..n)
        .map(|k| pts[k].0 * pts[(k + 1) % n].1 - pts[(k + 1) % n].0 * pts[k].1)
        .sum::<f32>()
        * 0.5
}

/// Both walking tracks of every block, as closed paths (first point repeated at the end).
pub fn tracks(map: &Map, graph: &LaneGraph) -> Vec<Path> {
    let mut out = Vec::new();
    for cycle in block_cycles(map, graph) {
        let mut with = polygon(map, &cycle, WITH_LANES_OFFSET_M);
        with.push(with[0]);
        out.push(Path::polyline(&with));
        let mut against = polygon(map, &cycle, AGAINST_LANES_OFFSET_M);
        against.reverse();
        against.push(against[0]);
        out.push(Path::polyline(&against));
    }
    out
}

/// One pedestrian: a track and an arc-length position on it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Walker {
    /// Track index.
    pub track: usize,
    /// Arc length along the track, metres, in `[0, track length)`.
    pub s: f32,
}

/// Spread `count` walkers over the tracks, each track's share by its length, evenly spaced on
/// it with a phase drawn from `phase` (in `[0, 1)`). If they do not fit at [`MIN_SPACING_M`],
/// the error is how many would.
pub fn place(tracks: &[Path], count: usize, phase: f32) -> Result<Vec<Walker>, usize> {
    let capacity: Vec<usize> = tracks
        .iter()
        .map(|t| (t.length() / MIN_SPACING_M).floor() as usize)
        .collect();
    let total: usize = capacity.iter().sum();
    if count > total {
        return Err(total);
    }
    let mut per_track = vec![0usize; tracks.len()];
    for _ in 0..count {
        // The track with the most free length per walker after adding one more.
        let best = (0..tracks.len())
            .filter(|&t| per_track[t] < capacity[t])
            .max_by(|&a, &b| {
                let fa = tracks[a].length() / (per_track[a] + 1) as f32;
                let fb = tracks[b].length() / (per_track[b] + 1) as f32;
                fa.total_cmp(&fb).then(b.cmp(&a))
            });
        if let Some(t) = best {
            per_track[t] += 1;
        }
    }
    let mut walkers = Vec::with_capacity(count);
    for (t, &n) in per_track.iter().enumerate() {
        let len = tracks[t].length();
        for k in 0..n {
            let s = ((k as f32 + phase) * len / n as f32) % len;
            walkers.push(Walker { track: t, s });
        }
    }
    Ok(walkers)
}
