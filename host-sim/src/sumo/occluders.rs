//! Occluders placed along the roads of a SUMO network that came without an additional file.
//!
//! Deterministic (no random draws: positions follow from arc length along each road), and
//! placed on the kerb side (right-hand traffic) of every edge's rightmost lane (`…_0`):
//! - street furniture every [`FURNITURE_SPACING_M`] on the verge, cycling tree (octagon,
//!   radius 1 m) → pole (0.3 m square) → traffic sign (0.6 m × 0.15 m plate), class
//!   `StaticObstacle`;
//! - a row of buildings ([`BUILDING_LENGTH_M`] × [`BUILDING_DEPTH_M`], every
//!   [`BUILDING_SPACING_M`]) set back [`BUILDING_SETBACK_M`] from the kerb, class `None`.
//!
//! A candidate is dropped when it would come closer to any lane than that lane's half width plus
//! [`LANE_CLEARANCE_M`], overlap an occluder placed before it, leave the lanes' bounding box, or
//! sit within [`JUNCTION_GAP_M`] of a lane's ends (junction areas stay open).
//!
//! Note for the integrator: the built-in maps (`map.rs`) place their own occluders; this is a
//! separate, small implementation for arbitrary road geometry.

use std::collections::HashMap;

use civs_firmware::messages::ObjectClass;

use crate::world::{Lane, Obstacle, Point};

/// Distance between street-furniture items along a road, metres.
pub const FURNITURE_SPACING_M: f32 = 20.0;
/// Building footprint along the road, metres.
pub const BUILDING_LENGTH_M: f32 = 14.0;
/// Building footprint away from the road, metres.
pub const BUILDING_DEPTH_M: f32 = 10.0;
/// Start-to-start distance of buildings along a road, metres.
pub const BUILDING_SPACING_M: f32 = 18.0;
/// Pavement between kerb and building front, metres.
pub const BUILDING_SETBACK_M: f32 = 4.0;
/// Nothing is placed this close to either end of a lane (the junction area), metres.
pub const JUNCTION_GAP_M: f32 = 8.0;
/// Minimum gap between an occluder and the edge of any lane, metres.
pub const LANE_CLEARANCE_M: f32 = 0.3;

/// Place occluders along `lanes`, inside `bounds`.
pub fn place_along_roads(lanes: &[Lane], bounds: (Point, Point)) -> Vec<Obstacle> {
    let lane_index = SegmentGrid::of_lanes(lanes);
    let mut placed = PlacedIndex::default();
    let mut obstacles = Vec::new();
    let kerb_lanes = lanes.iter().filter(|l| l.id.ends_with("_0"));
    for lane in kerb_lanes {
        let length = polyline_length(&lane.shape);
        let kerb = lane.width * 0.5;
        let mut kind = 0usize;
        let mut s = JUNCTION_GAP_M + 2.0;
        while s <= length - JUNCTION_GAP_M {
            let (p, d) = point_at(&lane.shape, s);
            let outline = furniture(kind, p, d, kerb);
            kind += 1;
            try_place(
                outline,
                Some(ObjectClass::StaticObstacle),
                bounds,
                &lane_index,
                &mut placed,
                &mut obstacles,
            );
            s += FURNITURE_SPACING_M;
        }
        let mut s = JUNCTION_GAP_M;
        while s + BUILDING_LENGTH_M <= length - JUNCTION_GAP_M {
            let (p, d) = point_at(&lane.shape, s);
            let n = right_normal(d);
            let front = kerb + BUILDING_SETBACK_M;
            let outline = rectangle(
                p,
                d,
                n,
                (0.0, BUILDING_LENGTH_M),
                (front, front + BUILDING_DEPTH_M),
            );
            try_place(
                outline,
                None,
                bounds,
                &lane_index,
                &mut placed,
                &mut obstacles,
            );
            s += BUILDING_SPACING_M;
        }
    }
    obstacles
}

fn try_place(
    outline: Vec<Point>,
    class: Option<ObjectClass>,
    bounds: (Point, Point),
    lanes: &SegmentGrid,
    placed: &mut PlacedIndex,
    obstacles: &mut Vec<Obstacle>,
) {
    let ((x0, y0), (x1, y1)) = bounds;
    let inside = outline
        .iter()
        .all(|&(x, y)| x >= x0 && x <= x1 && y >= y0 && y <= y1);
    if !inside || lanes.too_close(&outline) || placed.overlaps(&outline, obstacles) {
        return;
    }
    placed.insert(obstacles.len(), &outline);
    obstacles.push(Obstacle {
        outline: counter_clockwise(outline),
        class,
    });
}

/// Tree, pole or sign number `kind % 3` on the verge at `p` (lane centre), road direction `d`.
fn furniture(kind: usize, p: Point, d: Point, kerb: f32) -> Vec<Point> {
    let n = right_normal(d);
    match kind % 3 {
        0 => {
            // A tree: octagon of radius 1 m, centre 1.5 m beyond the kerb.
            let c = add(p, scale(n, kerb + 1.5));
            (0..8)
                .map(|i| {
                    let a = i as f32 * std::f32::consts::FRAC_PI_4;
                    (c.0 + a.cos(), c.1 + a.sin())
                })
                .collect()
        }
        1 => rectangle(p, d, n, (-0.15, 0.15), (kerb + 0.65, kerb + 0.95)),
        _ => rectangle(p, d, n, (-0.3, 0.3), (kerb + 0.7, kerb + 0.85)),
    }
}

/// The rectangle spanning `along` × `across` in the frame at `p` with axes `d` and `n`.
fn rectangle(p: Point, d: Point, n: Point, along: (f32, f32), across: (f32, f32)) -> Vec<Point> {
    let at = |a: f32, b: f32| add(p, add(scale(d, a), scale(n, b)));
    vec![
        at(along.0, across.0),
        at(along.1, across.0),
        at(along.1, across.1),
        at(along.0, across.1),
    ]
}

fn counter_clockwise(mut outline: Vec<Point>) -> Vec<Point> {
    if signed_area(&outline) < 0.0 {
        outline.reverse();
    }
    outline
}

fn signed_area(poly: &[Point]) -> f32 {
    let n = poly.len();
    (0..n)
        .map(|i| {
            let (a, b) = (poly[i], poly[(i + 1) % n]);
            a.0 * b.1 - b.0 * a.1
        })
        .sum::<f32>()
        * 0.5
}

/// A lane centre-line segment and the distance occluders must keep from it, metres.
type ClearedSegment = (Point, Point, f32);

/// Uniform grid over lane centre-line segments, each with its clearance radius.
struct SegmentGrid {
    cells: HashMap<(i32, i32), Vec<ClearedSegment>>,
}

const CELL_M: f32 = 25.0;

fn cell_of(p: Point) -> (i32, i32) {
    ((p.0 / CELL_M).floor() as i32, (p.1 / CELL_M).floor() as i32)
}

fn cells_covering(points: &[Point], margin: f32) -> impl Iterator<Item = (i32, i32)> {
    let (mut lo, mut hi) = (
        (f32::INFINITY, f32::INFINITY),
        (f32::NEG_INFINITY, f32::NEG_INFINITY),
    );
    for &(x, y) in points {
        lo = (lo.0.min(x), lo.1.min(y));
        hi = (hi.0.max(x), hi.1.max(y));
    }
    let (a, b) = (
        cell_of((lo.0 - margin, lo.1 - margin)),
        cell_of((hi.0 + margin, hi.1 + margin)),
    );
    (a.0..=b.0).flat_map(move |i| (a.1..=b.1).map(move |j| (i, j)))
}

impl SegmentGrid {
    fn of_lanes(lanes: &[Lane]) -> Self {
        let mut cells: HashMap<(i32, i32), Vec<ClearedSegment>> = HashMap::new();
        for lane in lanes {
            let clearance = lane.width * 0.5 + LANE_CLEARANCE_M;
            for w in lane.shape.windows(2) {
                for c in cells_covering(&[w[0], w[1]], clearance) {
                    cells.entry(c).or_default().push((w[0], w[1], clearance));
                }
            }
        }
        SegmentGrid { cells }
    }

    /// Whether some lane segment comes within its clearance of the polygon.
    fn too_close(&self, poly: &[Point]) -> bool {
        cells_covering(poly, 0.0).any(|c| {
            self.cells.get(&c).is_some_and(|segs| {
                segs.iter()
                    .any(|&(a, b, clearance)| segment_polygon_distance(a, b, poly) < clearance)
            })
        })
    }
}

/// Grid of placed obstacles by bounding-box cells.
#[derive(Default)]
struct PlacedIndex {
    cells: HashMap<(i32, i32), Vec<usize>>,
}

impl PlacedIndex {
    fn insert(&mut self, index: usize, outline: &[Point]) {
        for c in cells_covering(outline, 0.0) {
            self.cells.entry(c).or_default().push(index);
        }
    }

    fn overlaps(&self, outline: &[Point], obstacles: &[Obstacle]) -> bool {
        cells_covering(outline, 0.0).any(|c| {
            self.cells.get(&c).is_some_and(|ids| {
                ids.iter()
                    .any(|&i| polygons_overlap(outline, &obstacles[i].outline))
            })
        })
    }
}

fn polygons_overlap(a: &[Point], b: &[Point]) -> bool {
    edges(a).any(|(p, q)| segment_polygon_distance(p, q, b) == 0.0)
        || contains(b, a[0])
        || contains(a, b[0])
}

fn edges(poly: &[Point]) -> impl Iterator<Item = (Point, Point)> + '_ {
    (0..poly.len()).map(move |i| (poly[i], poly[(i + 1) % poly.len()]))
}

/// Distance from segment `ab` to polygon `poly` (0 when they touch or `a` lies inside).
fn segment_polygon_distance(a: Point, b: Point, poly: &[Point]) -> f32 {
    if contains(poly, a) {
        return 0.0;
    }
    let mut best = f32::INFINITY;
    for (p, q) in edges(poly) {
        if segments_intersect(a, b, p, q) {
            return 0.0;
        }
        best = best
            .min(point_segment_distance(p, a, b))
            .min(point_segment_distance(q, a, b))
            .min(point_segment_distance(a, p, q))
            .min(point_segment_distance(b, p, q));
    }
    best
}

fn point_segment_distance(p: Point, a: Point, b: Point) -> f32 {
    let ab = sub(b, a);
    let len2 = dot(ab, ab);
    let t = if len2 > 0.0 {
        (dot(sub(p, a), ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let c = add(a, scale(ab, t));
    dot(sub(p, c), sub(p, c)).sqrt()
}

fn segments_intersect(a: Point, b: Point, c: Point, d: Point) -> bool {
    let cross =
        |o: Point, p: Point, q: Point| (p.0 - o.0) * (q.1 - o.1) - (p.1 - o.1) * (q.0 - o.0);
    let (d1, d2) = (cross(c, d, a), cross(c, d, b));
    let (d3, d4) = (cross(a, b, c), cross(a, b, d));
    (d1 > 0.0) != (d2 > 0.0) && (d3 > 0.0) != (d4 > 0.0)
}

/// Even-odd point-in-polygon test.
fn contains(poly: &[Point], p: Point) -> bool {
    let mut inside = false;
    for (a, b) in edges(poly) {
        if (a.1 > p.1) != (b.1 > p.1) && p.0 < a.0 + (p.1 - a.1) / (b.1 - a.1) * (b.0 - a.0) {
            inside = !inside;
        }
    }
    inside
}

fn polyline_length(shape: &[Point]) -> f32 {
    shape
        .windows(2)
        .map(|w| dot(sub(w[1], w[0]), sub(w[1], w[0])).sqrt())
        .sum()
}

/// Point and unit direction at arc length `s` along `shape`.
fn point_at(shape: &[Point], s: f32) -> (Point, Point) {
    let mut left = s;
    let mut last = ((0.0, 0.0), (1.0, 0.0));
    for w in shape.windows(2) {
        let seg = sub(w[1], w[0]);
        let len = dot(seg, seg).sqrt();
        if len <= 0.0 {
            continue;
        }
        let d = scale(seg, 1.0 / len);
        last = (w[1], d);
        if left <= len {
            return (add(w[0], scale(d, left)), d);
        }
        left -= len;
    }
    last
}

/// The unit normal to the right of direction `d`.
fn right_normal(d: Point) -> Point {
    (d.1, -d.0)
}

fn add(a: Point, b: Point) -> Point {
    (a.0 + b.0, a.1 + b.1)
}

fn sub(a: Point, b: Point) -> Point {
    (a.0 - b.0, a.1 - b.1)
}

fn scale(a: Point, k: f32) -> Point {
    (a.0 * k, a.1 * k)
}

fn dot(a: Point, b: Point) -> f32 {
    a.0 * b.0 + a.1 * b.1
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One straight two-way road of 100 m along y = 0 (eastbound lane at y = −1.6, westbound at
    /// y = +1.6), with bounds reaching 30 m either side.
    fn straight_road() -> (Vec<Lane>, (Point, Point)) {
        let lane = |id: &str, shape: Vec<Point>| Lane {
            id: id.into(),
            shape,
            width: 3.2,
            speed_limit: 13.89,
        };
        let lanes = vec![
            lane("east_0", vec![(0.0, -1.6), (100.0, -1.6)]),
            lane("west_0", vec![(100.0, 1.6), (0.0, 1.6)]),
        ];
        (lanes, ((0.0, -30.0), (100.0, 30.0)))
    }

    #[test]
    fn a_straight_road_gets_furniture_and_buildings_on_both_verges() {
        let (lanes, bounds) = straight_road();
        let obstacles = place_along_roads(&lanes, bounds);
        // Furniture at s = 10, 30, 50, 70, 90 (all ≤ 100 − 8 = 92): 5 per side.
        let furniture = obstacles.iter().filter(|o| o.class.is_some()).count();
        assert_eq!(furniture, 10);
        // Buildings start at s = 8, 26, 44, 62 (62 + 14 = 76 ≤ 92; 80 + 14 > 92): 4 per side.
        let buildings: Vec<_> = obstacles.iter().filter(|o| o.class.is_none()).collect();
        assert_eq!(buildings.len(), 8);
        // The eastbound kerb is at y = −3.2, so its buildings span y ∈ [−17.2, −7.2].
        let south = buildings
            .iter()
            .find(|b| b.outline.iter().all(|p| p.1 < 0.0))
            .unwrap();
        let ys: Vec<f32> = south.outline.iter().map(|p| p.1).collect();
        assert!(
            ys.iter().any(|y| (y + 7.2).abs() < 1e-4) && ys.iter().any(|y| (y + 17.2).abs() < 1e-4)
        );
        for o in &obstacles {
            assert!(
                signed_area(&o.outline) > 0.0,
                "outline not counter-clockwise"
            );
        }
    }

    #[test]
    fn nothing_is_placed_outside_the_bounds_or_on_a_lane() {
        let (lanes, _) = straight_road();
        // Bounds that end at y = 5: the north verge has room for furniture only.
        let obstacles = place_along_roads(&lanes, ((0.0, -30.0), (100.0, 5.0)));
        assert!(obstacles
            .iter()
            .all(|o| o.outline.iter().all(|p| p.1 <= 5.0)));
        let north_buildings = obstacles
            .iter()
            .filter(|o| o.class.is_none() && o.outline[0].1 > 0.0)
            .count();
        assert_eq!(north_buildings, 0);
        // No outline reaches into the carriageway |y| < 3.2 + 0.3.
        assert!(obstacles
            .iter()
            .all(|o| o.outline.iter().all(|p| p.1.abs() >= 3.5 - 1e-4)));
    }
}
