//! "Which stations are within `r` of this point", in ascending slice order, fast for both a
//! small dense town (a linear scan) and a large sparse network (a uniform grid, then a sort).

use crate::sensors::grid::UniformGrid;
use crate::world::Point;

/// Grid cell side, metres.
const GRID_CELL_M: f32 = 100.0;

/// Points indexed for radius queries.
pub(super) struct Neighbourhood<'a> {
    points: &'a [Point],
    grid: UniformGrid,
    /// Side of the points' bounding box, metres: queries at least this wide scan linearly.
    extent: f32,
    /// The bounding box of the points, when every point is finite.
    bounds: Option<(Point, Point)>,
}

impl<'a> Neighbourhood<'a> {
    /// Indexes `points`.
    pub fn new(points: &'a [Point]) -> Self {
        let finite = points.iter().filter(|p| p.0.is_finite() && p.1.is_finite());
        let (mut lo, mut hi) = (
            (f32::INFINITY, f32::INFINITY),
            (f32::NEG_INFINITY, f32::NEG_INFINITY),
        );
        for p in finite {
            lo = (lo.0.min(p.0), lo.1.min(p.1));
            hi = (hi.0.max(p.0), hi.1.max(p.1));
        }
        let extent = (hi.0 - lo.0).max(hi.1 - lo.1).max(0.0);
        let all_finite = points.iter().all(|p| p.0.is_finite() && p.1.is_finite());
        Neighbourhood {
            points,
            grid: UniformGrid::from_points(GRID_CELL_M, points),
            extent,
            bounds: (all_finite && !points.is_empty()).then_some((lo, hi)),
        }
    }

    /// Whether [`for_each_within`](Self::for_each_within)`(centre, radius)` would report every
    /// point: true when the farthest corner of the points' bounding box is within `radius`, with
    /// a relative margin of 1e-9 that covers the rounding of each point's own squared distance
    /// (coordinates are `f32`, so their differences and squares are exact in `f64`; only the
    /// sum rounds). May answer false when every point is within after all.
    pub fn all_within(&self, centre: Point, radius: f64) -> bool {
        let Some((lo, hi)) = self.bounds else {
            return false;
        };
        let (cx, cy) = (f64::from(centre.0), f64::from(centre.1));
        let far = |a: f32, b: f32, c: f64| (f64::from(a) - c).abs().max((f64::from(b) - c).abs());
        let (dx, dy) = (far(lo.0, hi.0, cx), far(lo.1, hi.1, cy));
        dx * dx + dy * dy <= radius * radius * (1.0 - 1e-9)
    }

    /// Appends `(index, distance)` of every point within `radius` (inclusive) of `centre`, in
    /// ascending index order; distances are computed in f64 so boundary cases are exact.
    #[cfg(test)]
    pub fn within(
        &self,
        centre: Point,
        radius: f64,
        out: &mut Vec<(u32, f32)>,
        scratch: &mut Vec<u32>,
    ) {
        self.for_each_within(centre, radius, scratch, |i, d2| {
            out.push((i, d2.sqrt() as f32));
        });
    }

    /// Calls `found(index, squared distance)` for every point within `radius` (inclusive) of
    /// `centre`, in ascending index order: the points [`within`](Self::within) returns.
    pub fn for_each_within(
        &self,
        centre: Point,
        radius: f64,
        scratch: &mut Vec<u32>,
        mut found: impl FnMut(u32, f64),
    ) {
        let r2 = radius * radius;
        let (cx, cy) = (centre.0 as f64, centre.1 as f64);
        let mut test = |i: u32, p: Point| {
            let (dx, dy) = (p.0 as f64 - cx, p.1 as f64 - cy);
            let d2 = dx * dx + dy * dy;
            if d2 <= r2 {
                found(i, d2);
            }
        };
        if radius as f32 * 2.0 >= self.extent {
            // The query covers (nearly) everything: a scan is cheaper than cells and a sort.
            for (i, &p) in self.points.iter().enumerate() {
                test(i as u32, p);
            }
        } else {
            scratch.clear();
            self.grid.query_radius(centre, radius as f32 + 1.0, scratch);
            scratch.sort_unstable();
            for &i in scratch.iter() {
                test(i, self.points[i as usize]);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scan_and_grid_paths_give_the_same_ascending_answer() {
        // 50 points on a 2 km line, 40 m apart: within 100 m of x = 1000 are x = 920..1080.
        let points: Vec<Point> = (0..50).map(|i| (i as f32 * 40.0, 0.0)).collect();
        let n = Neighbourhood::new(&points);
        let (mut out, mut scratch) = (Vec::new(), Vec::new());
        n.within((1000.0, 0.0), 100.0, &mut out, &mut scratch);
        let idx: Vec<u32> = out.iter().map(|o| o.0).collect();
        assert_eq!(idx, vec![23, 24, 25, 26, 27]);
        assert_eq!(out[0].1, 80.0);
        // A radius wider than the extent takes the scan path: all 50, in order.
        out.clear();
        n.within((1000.0, 0.0), 1500.0, &mut out, &mut scratch);
        assert_eq!(out.len(), 50);
        assert!(out.windows(2).all(|w| w[0].0 < w[1].0));
    }

    #[test]
    fn all_within_needs_the_farthest_corner_of_the_box_in_reach() {
        // Points spanning the box (0, 0)–(30, 40); from the origin the far corner is 50 m away.
        let points = [(0.0, 0.0), (30.0, 0.0), (0.0, 40.0), (10.0, 10.0)];
        let n = Neighbourhood::new(&points);
        assert!(n.all_within((0.0, 0.0), 50.001));
        // Exactly 50 m falls inside the margin: not claimed (the scan would still find all).
        assert!(!n.all_within((0.0, 0.0), 50.0));
        assert!(!n.all_within((0.0, 0.0), 49.0));
        // From outside the box: the far corner (30, 40) is 50 m from (0, 0) and 60 m from (-6, -8).
        assert!(!n.all_within((-6.0, -8.0), 59.9));
        assert!(n.all_within((-6.0, -8.0), 60.01));
        // A non-finite point is never within: never all.
        let bad = [(0.0, 0.0), (f32::NAN, 1.0)];
        assert!(!Neighbourhood::new(&bad).all_within((0.0, 0.0), 1e9));
        assert!(!Neighbourhood::new(&[]).all_within((0.0, 0.0), 1e9));
    }
}
