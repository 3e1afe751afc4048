//! Occlusion: which outline corners a sensor has line of sight to.
//!
//! Rule (Artery's FoV sensor): a corner of a target's outline is visible when it lies in a
//! camera's view and the segment from the sensor to it meets no other outline — no other agent,
//! no static obstacle (touching counts as blocking); the target's own outline and the observer's
//! do not block. Visible share = visible corners / corners of the outline (4 for road users).
//!
//! The fast path never tests a ray against everything: per observer, every outline near enough to
//! matter goes into an *angular index* — 256 bins of the full circle, each listing the outlines
//! whose angular extent (seen from the sensor, padded) overlaps it, nearest first. A ray is tested
//! exactly only against the outlines of its own bin, and the scan stops at the first outline
//! farther than the corner. Since the extent bounds are conservative, the result is the same as
//! the all-pairs test ([`super::SensingWorld::visibility_brute_force`]). Before any bin, a ray
//! consults the building horizon (`sensors/horizon.rs`), which ends most rays in a town without an exact test.

use core::f32::consts::{PI, TAU};

use super::geometry::{fast_atan2, floor_i64, segment_hits_outline, wrap_angle};
use super::horizon::Horizon;
use crate::world::Point;

pub use super::geometry::ANGULAR_BINS;

/// Angular padding of every extent, radians: covers the 2e-5 rad error of [`fast_atan2`] on both
/// the extent and the ray, and float rounding, with a wide margin.
const ANGLE_PAD: f32 = 1e-3;
/// Distance padding of every lower bound, metres.
const DISTANCE_PAD: f32 = 1e-3;
/// Outlines with a bounding radius above this get their exact extent from their vertices
/// (buildings); smaller ones use the bounding-circle bound (one angle instead of many).
const LARGE_RADIUS_M: f32 = 4.0;

/// An outline to test rays against, identified by a shape id (see [`ShapeId`]).
#[derive(Clone, Copy, Debug)]
pub(super) struct Occluder {
    /// Which shape.
    pub id: ShapeId,
    /// Lower bound of its distance from the sensor, metres.
    pub min_distance: f32,
}

/// Agents are `ShapeId(index)`, static obstacles `ShapeId(OBSTACLE_BIT | index)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub(super) struct ShapeId(pub u32);

/// The bit marking a static obstacle's shape id.
pub(super) const OBSTACLE_BIT: u32 = 1 << 31;

/// The angular extent of an outline seen from the sensor, radians, unwrapped (`lo <= hi`), or
/// `None` when it surrounds the sensor (every direction).
#[cfg(test)]
pub(super) fn angular_extent(
    sensor: Point,
    centre: Point,
    radius: f32,
    outline: &[Point],
) -> Option<(f32, f32)> {
    angular_extent_at(sensor, Offset::new(sensor, centre), radius, outline)
}

/// The offset from the sensor to an outline's centre and its length: computed once per outline
/// and shared by [`angular_extent_at`], [`circle_extent_at`] and [`min_distance_at`], which
/// would otherwise each compute the same square root (the same float operations, so the same
/// value: sharing it changes no bound).
#[derive(Clone, Copy, Debug)]
pub(super) struct Offset {
    /// `centre − sensor`.
    pub c: Point,
    /// `|c|`.
    pub d: f32,
}

impl Offset {
    #[inline]
    pub fn new(sensor: Point, centre: Point) -> Self {
        let c = (centre.0 - sensor.0, centre.1 - sensor.1);
        Offset {
            c,
            d: (c.0 * c.0 + c.1 * c.1).sqrt(),
        }
    }
}

/// The angular extent of an outline (as `angular_extent`, for the tests) with the centre's
/// [`Offset`] already computed.
#[inline]
pub(super) fn angular_extent_at(
    sensor: Point,
    offset: Offset,
    radius: f32,
    outline: &[Point],
) -> Option<(f32, f32)> {
    let Offset { c, d } = offset;
    if d <= radius * 1.001 + 1e-3 {
        // The bounding circle holds the sensor. Large outlines may still not: use the vertices.
        if radius <= LARGE_RADIUS_M || d < 1e-3 {
            return None;
        }
    }
    if radius <= LARGE_RADIUS_M || d > radius * 4.0 {
        return circle_extent_at(offset, radius);
    }
    let theta = fast_atan2(c.1, c.0);
    // Exact: each edge sweeps the (signed, < π) angle between its end points; unwrap along the
    // outline. A winding of ±2π means the sensor is inside.
    let rel = |v: &Point| {
        let p = (v.0 - sensor.0, v.1 - sensor.1);
        fast_atan2(c.0 * p.1 - c.1 * p.0, c.0 * p.0 + c.1 * p.1)
    };
    let first = rel(outline.first()?);
    let (mut lo, mut hi, mut cum, mut prev) = (first, first, first, first);
    // Back to the first vertex at the end: its direction is `first` again (the same value).
    let rest = outline[1..].iter().map(rel);
    for phi in rest.chain(core::iter::once(first)) {
        let step = wrap_angle(phi - prev);
        if step.abs() >= PI - 1e-4 {
            return None; // an edge passes (almost) through the sensor
        }
        cum += step;
        lo = lo.min(cum);
        hi = hi.max(cum);
        prev = phi;
    }
    if (cum - first).abs() > PI || hi - lo >= TAU - 2.0 * ANGLE_PAD {
        return None;
    }
    Some((theta + lo - ANGLE_PAD, theta + hi + ANGLE_PAD))
}

/// The angular extent of the disc of `radius` around the centre at `offset` from the sensor,
/// padded, or `None` when the disc holds the sensor.
#[inline]
pub(super) fn circle_extent_at(offset: Offset, radius: f32) -> Option<(f32, f32)> {
    let Offset { c, d } = offset;
    if d <= radius * 1.001 + 1e-3 {
        return None;
    }
    let theta = fast_atan2(c.1, c.0);
    // Every point of the disc is within asin(r/d) of the centre direction, and
    // asin(x) <= x / sqrt(1 - x²).
    let x = radius / d;
    let half = x / (1.0 - x * x).sqrt() + ANGLE_PAD;
    if half >= PI {
        return None;
    }
    Some((theta - half, theta + half))
}

/// Lower bound of the distance from `sensor` to an outline (exact for large outlines, the
/// bounding-circle bound for small ones), minus a small pad.
#[cfg(test)]
pub(super) fn min_distance(sensor: Point, centre: Point, radius: f32, outline: &[Point]) -> f32 {
    min_distance_at(sensor, Offset::new(sensor, centre), radius, outline)
}

/// Whether an outline of bounding radius `radius` gets its bounds from its vertices (the exact
/// extent and distance of [`angular_extent_at`] and [`min_distance_at`]) rather than from its
/// bounding circle.
#[inline]
pub(super) fn is_large(radius: f32) -> bool {
    radius > LARGE_RADIUS_M
}

/// The bounding-circle lower bound of the distance to an outline: what [`min_distance_at`]
/// gives a small outline, and never more than it gives a large one (it takes the larger of this
/// and the exact distance).
#[inline]
pub(super) fn circle_distance_at(offset: Offset, radius: f32) -> f32 {
    (offset.d - radius - DISTANCE_PAD).max(0.0)
}

/// The lower bound of `min_distance` (for the tests) with the centre's [`Offset`] already
/// computed.
#[inline]
pub(super) fn min_distance_at(
    sensor: Point,
    offset: Offset,
    radius: f32,
    outline: &[Point],
) -> f32 {
    let bound = offset.d - radius;
    if radius <= LARGE_RADIUS_M || outline.is_empty() {
        return circle_distance_at(offset, radius);
    }
    // The least squared distance, then one square root: the square root is correctly rounded,
    // hence monotonic, so this is the least of the edges' distances to the last bit.
    let mut best = f32::INFINITY;
    let mut prev = outline[outline.len() - 1];
    for &next in outline {
        best = best.min(point_segment_distance_squared(sensor, prev, next));
        prev = next;
    }
    (best.sqrt().max(bound) - DISTANCE_PAD).max(0.0)
}

/// The squared distance from `p` to the segment `a`–`b`.
fn point_segment_distance_squared(p: Point, a: Point, b: Point) -> f32 {
    let (ex, ey) = (b.0 - a.0, b.1 - a.1);
    let len2 = ex * ex + ey * ey;
    let t = if len2 > 0.0 {
        (((p.0 - a.0) * ex + (p.1 - a.1) * ey) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let (qx, qy) = (a.0 + t * ex - p.0, a.1 + t * ey - p.1);
    qx * qx + qy * qy
}

/// The bin of a direction `angle` in `[-π, π]`.
#[inline]
pub(super) fn bin_of(angle: f32) -> usize {
    let b = ((angle + PI) * (ANGULAR_BINS as f32 / TAU)) as i64;
    b.clamp(0, ANGULAR_BINS as i64 - 1) as usize
}

/// The bins an extent covers, unwrapped (`b0 <= b1`, taken modulo [`ANGULAR_BINS`]), or `None`
/// for every bin.
pub(super) fn bin_range(extent: Option<(f32, f32)>) -> Option<(i64, i64)> {
    let scale = ANGULAR_BINS as f32 / TAU;
    extent.and_then(|(lo, hi)| {
        let (b0, b1) = (floor_i64((lo + PI) * scale), floor_i64((hi + PI) * scale));
        (b1 - b0 + 1 < ANGULAR_BINS as i64).then_some((b0, b1))
    })
}

/// Per-observer angular index of occluders, reused between observers (no allocation once warm).
#[derive(Default)]
pub(super) struct AngularIndex {
    /// Building horizon of the current observer; consulted before any bin.
    pub horizon: Horizon,
    /// Occluders in ascending `min_distance` (ties by input order).
    occluders: Vec<Occluder>,
    /// Sort keys of `rebuild`: `min_distance` in total order, above the input index.
    order: Vec<u64>,
    /// 64-bit words per bin of `masks`: `⌈occluders / 64⌉`, at least 1.
    words: usize,
    /// Per bin, `words` words: bit `i` (word `i / 64`) set when occluder `i` is listed in the
    /// bin. Occluder indices ascend with distance, so the set bits in ascending order are the
    /// bin's occluders nearest first.
    masks: Vec<u64>,
}

impl AngularIndex {
    /// Rebuilds the bins from `(occluder, bin range)` pairs (any order); the horizon is kept.
    pub fn rebuild(&mut self, items: &[(Occluder, Option<(i64, i64)>)]) {
        // Nearest first, so a ray's scan stops at the first occluder beyond its corner. The keys
        // sort as `f32::total_cmp`, then by input index: plain integers, cheap to sort.
        self.order.clear();
        self.order
            .extend(items.iter().enumerate().map(|(i, (occ, _))| {
                let bits = occ.min_distance.to_bits();
                let total = bits ^ ((((bits as i32) >> 31) as u32) >> 1) ^ 0x8000_0000;
                (u64::from(total) << 32) | i as u64
            }));
        self.order.sort_unstable();
        self.occluders.clear();
        self.occluders
            .extend(self.order.iter().map(|&k| items[k as u32 as usize].0));
        // Each item's bins as at most two contiguous runs of 0..ANGULAR_BINS, its bit set in
        // each of them.
        let spans = |ext: &Option<(i64, i64)>| -> [(usize, usize); 2] {
            match *ext {
                Some((b0, b1)) if b1 - b0 + 1 < ANGULAR_BINS as i64 => {
                    let s = b0.rem_euclid(ANGULAR_BINS as i64) as usize;
                    let e = s + (b1 - b0 + 1).max(0) as usize;
                    if e <= ANGULAR_BINS {
                        [(s, e), (0, 0)]
                    } else {
                        [(s, ANGULAR_BINS), (0, e - ANGULAR_BINS)]
                    }
                }
                _ => [(0, ANGULAR_BINS), (0, 0)],
            }
        };
        let words = self.order.len().div_ceil(64).max(1);
        self.words = words;
        self.masks.clear();
        self.masks.resize(ANGULAR_BINS * words, 0);
        for (i, &k) in self.order.iter().enumerate() {
            let (word, bit) = (i / 64, 1u64 << (i % 64));
            let ext = &items[k as u32 as usize].1;
            for (s, e) in spans(ext) {
                for b in s..e {
                    self.masks[b * words + word] |= bit;
                }
            }
        }
    }

    /// What cuts the segment from `sensor` to `corner` (at `angle`, `distance` from the sensor):
    /// the building horizon, or an occluder other than `target` (`outline(id)` gives an
    /// occluder's outline); `None` if nothing does.
    ///
    /// `skip` is an occluder the caller has already tested against this segment and found not
    /// to cut it (the blocker of the target's previous corner): the scan passes it by.
    #[allow(clippy::too_many_arguments)]
    pub fn blocked<'a>(
        &self,
        sensor: Point,
        corner: Point,
        angle: f32,
        distance: f32,
        target: ShapeId,
        skip: Option<ShapeId>,
        outline: impl Fn(ShapeId) -> &'a [Point],
    ) -> Option<Cut> {
        let b = bin_of(angle);
        if distance > self.horizon.distance_at(b) {
            return Some(Cut::Horizon); // behind a building edge that covers the whole bin
        }
        let row = self.masks.get(b * self.words..(b + 1) * self.words)?;
        for (w, &word) in row.iter().enumerate() {
            let mut m = word;
            while m != 0 {
                let i = w * 64 + m.trailing_zeros() as usize;
                m &= m - 1;
                let occ = self.occluders[i];
                if occ.min_distance > distance {
                    return None; // nearest first: nothing farther can cut the segment
                }
                if occ.id != target
                    && Some(occ.id) != skip
                    && segment_hits_outline(sensor, corner, outline(occ.id))
                {
                    return Some(Cut::By(occ.id));
                }
            }
        }
        None
    }
}

/// What cuts a line of sight (see [`AngularIndex::blocked`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Cut {
    /// A building edge covering the whole bin, nearer than the corner.
    Horizon,
    /// This occluder's outline.
    By(ShapeId),
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square(cx: f32, cy: f32, half: f32) -> Vec<Point> {
        vec![
            (cx - half, cy - half),
            (cx + half, cy - half),
            (cx + half, cy + half),
            (cx - half, cy + half),
        ]
    }

    #[test]
    fn small_outline_extent_is_centred_on_its_direction() {
        // A 1 m-radius disc 10 m north: asin bound 0.1/sqrt(0.99) = 0.10050 rad either side.
        let (lo, hi) =
            angular_extent((0.0, 0.0), (0.0, 10.0), 1.0, &square(0.0, 10.0, 0.7)).unwrap();
        assert!((lo - (PI / 2.0 - 0.100_50 - ANGLE_PAD)).abs() < 1e-4);
        assert!((hi - (PI / 2.0 + 0.100_50 + ANGLE_PAD)).abs() < 1e-4);
    }

    #[test]
    fn large_outline_extent_comes_from_its_vertices_and_wraps_past_pi() {
        // A 20 m square west of the sensor, from x = -30 to -10, y = -10..10: seen between the
        // directions to (-10, 10) and (-10, -10), i.e. 135°..225°, across ±π.
        let outline = square(-20.0, 0.0, 10.0);
        let (lo, hi) = angular_extent((0.0, 0.0), (-20.0, 0.0), 14.15, &outline).unwrap();
        assert!(
            (hi - lo - (PI / 2.0 + 2.0 * ANGLE_PAD)).abs() < 1e-3,
            "{lo}..{hi}"
        );
        assert!((wrap_angle(lo) - 0.75 * PI).abs() < 2e-3);
        // Inside the square: every direction.
        assert_eq!(
            angular_extent((-20.0, 1.0), (-20.0, 0.0), 14.15, &outline),
            None
        );
        // The exact distance to it is 10 m.
        assert!((min_distance((0.0, 0.0), (-20.0, 0.0), 14.15, &outline) - 10.0).abs() < 2e-3);
    }

    #[test]
    fn index_finds_the_occluder_in_the_ray_bin_and_ignores_the_target() {
        let wall = square(5.0, 0.0, 1.0);
        let outlines = [wall.clone()];
        let ext = angular_extent((0.0, 0.0), (5.0, 0.0), 1.42, &wall);
        let occ = Occluder {
            id: ShapeId(0),
            min_distance: 3.5,
        };
        let mut index = AngularIndex::default();
        index.rebuild(&[(occ, bin_range(ext))]);
        let get = |id: ShapeId| outlines[id.0 as usize].as_slice();
        let target = ShapeId(7);
        assert_eq!(
            index.blocked((0.0, 0.0), (10.0, 0.0), 0.0, 10.0, target, None, get),
            Some(Cut::By(ShapeId(0)))
        );
        // Same ray, but the wall is the target itself, or already tested by the caller.
        let wall_id = ShapeId(0);
        assert_eq!(
            index.blocked((0.0, 0.0), (10.0, 0.0), 0.0, 10.0, wall_id, None, get),
            None
        );
        assert_eq!(
            index.blocked(
                (0.0, 0.0),
                (10.0, 0.0),
                0.0,
                10.0,
                target,
                Some(wall_id),
                get
            ),
            None
        );
        // Stops short of the wall.
        assert_eq!(
            index.blocked((0.0, 0.0), (3.0, 0.0), 0.0, 3.0, target, None, get),
            None
        );
        // Other direction.
        let north = (0.0, 10.0);
        assert_eq!(
            index.blocked((0.0, 0.0), north, PI / 2.0, 10.0, target, None, get),
            None
        );
    }
}
