//! A uniform grid over axis-aligned boxes, for "what is near this point" queries.
//!
//! Built once from a list of boxes (static obstacles once per map, agents once per tick, V2X
//! stations once per tick) into a compressed layout: one offset per cell into one item array, so
//! a query touches only the cells overlapping the query box and never allocates. An item whose box
//! spans several cells is listed in each of them, so query results may repeat an item; callers
//! that need a set sort and deduplicate.

use crate::world::Point;

/// Most cells along one axis; beyond this the cell size grows so memory stays bounded even for
/// stray coordinates (a vehicle teleported far away by SUMO).
const MAX_CELLS_PER_AXIS: usize = 1024;

/// A uniform grid of square cells holding item indices.
#[derive(Clone, Debug)]
pub struct UniformGrid {
    /// World position of the lower-left corner of cell (0, 0).
    origin: Point,
    /// Cell side, metres.
    cell_m: f32,
    /// Cells along x.
    nx: usize,
    /// Cells along y.
    ny: usize,
    /// `starts[c]..starts[c + 1]` indexes `items` for cell `c = iy * nx + ix`.
    starts: Vec<u32>,
    /// Item indices, grouped by cell.
    items: Vec<u32>,
}

impl UniformGrid {
    /// Builds a grid with cells of about `cell_m` metres over `boxes` (`(min, max)` corners);
    /// item `i` is `boxes[i]`. Boxes with a non-finite coordinate are left out (never found).
    pub fn from_boxes(cell_m: f32, boxes: &[(Point, Point)]) -> Self {
        let finite = |b: &(Point, Point)| {
            b.0 .0.is_finite() && b.0 .1.is_finite() && b.1 .0.is_finite() && b.1 .1.is_finite()
        };
        let mut lo = (f32::INFINITY, f32::INFINITY);
        let mut hi = (f32::NEG_INFINITY, f32::NEG_INFINITY);
        for b in boxes.iter().filter(|b| finite(b)) {
            lo = (lo.0.min(b.0 .0), lo.1.min(b.0 .1));
            hi = (hi.0.max(b.1 .0), hi.1.max(b.1 .1));
        }
        if lo.0 > hi.0 {
            // No finite box: a single empty cell.
            lo = (0.0, 0.0);
            hi = (0.0, 0.0);
        }
        let cell_m = if cell_m.is_finite() && cell_m > 0.0 {
            cell_m
        } else {
            1.0
        };
        let extent = (hi.0 - lo.0).max(hi.1 - lo.1);
        let cell_m = cell_m.max(extent / MAX_CELLS_PER_AXIS as f32);
        let nx = (((hi.0 - lo.0) / cell_m) as usize + 1).min(MAX_CELLS_PER_AXIS);
        let ny = (((hi.1 - lo.1) / cell_m) as usize + 1).min(MAX_CELLS_PER_AXIS);
        UniformGrid::with_cells(lo, cell_m, nx, ny, boxes)
    }

    /// The grid of `nx` × `ny` cells of side `cell_m` from `origin` holding `boxes` (the finite
    /// ones; a box beyond the cells goes to the nearest cell).
    fn with_cells(
        origin: Point,
        cell_m: f32,
        nx: usize,
        ny: usize,
        boxes: &[(Point, Point)],
    ) -> Self {
        let finite = |b: &(Point, Point)| {
            b.0 .0.is_finite() && b.0 .1.is_finite() && b.1 .0.is_finite() && b.1 .1.is_finite()
        };
        let mut grid = UniformGrid {
            origin,
            cell_m,
            nx,
            ny,
            starts: vec![0; nx * ny + 1],
            items: Vec::new(),
        };
        // Two passes: count per cell, then place (counting sort), so `items` is one allocation.
        for b in boxes.iter().filter(|b| finite(b)) {
            let (x0, y0, x1, y1) = grid.cell_range(b.0, b.1);
            for iy in y0..=y1 {
                for ix in x0..=x1 {
                    grid.starts[iy * nx + ix + 1] += 1;
                }
            }
        }
        for c in 0..nx * ny {
            grid.starts[c + 1] += grid.starts[c];
        }
        let mut fill = grid.starts.clone();
        grid.items = vec![0; grid.starts[nx * ny] as usize];
        for (i, b) in boxes.iter().enumerate().filter(|(_, b)| finite(b)) {
            let (x0, y0, x1, y1) = grid.cell_range(b.0, b.1);
            for iy in y0..=y1 {
                for ix in x0..=x1 {
                    let c = iy * nx + ix;
                    grid.items[fill[c] as usize] = i as u32;
                    fill[c] += 1;
                }
            }
        }
        grid
    }

    /// Builds a grid over points (boxes of zero size).
    pub fn from_points(cell_m: f32, points: &[Point]) -> Self {
        let boxes: Vec<(Point, Point)> = points.iter().map(|&p| (p, p)).collect();
        Self::from_boxes(cell_m, &boxes)
    }

    /// The cell index range `(x0, y0, x1, y1)` the box `(min, max)` overlaps, or `None` for an
    /// empty (or NaN) box or one wholly outside the grid.
    fn overlapped_cells(&self, min: Point, max: Point) -> Option<(usize, usize, usize, usize)> {
        if !(min.0 <= max.0 && min.1 <= max.1) {
            return None;
        }
        let far_x = self.origin.0 + self.cell_m * self.nx as f32;
        let far_y = self.origin.1 + self.cell_m * self.ny as f32;
        if max.0 < self.origin.0 || max.1 < self.origin.1 || min.0 > far_x || min.1 > far_y {
            return None;
        }
        Some(self.cell_range(min, max))
    }

    /// Appends to `out` every item whose box may overlap the box `(min, max)`: all items of the
    /// cells the query box overlaps (a superset, possibly with repeats).
    pub fn query(&self, min: Point, max: Point, out: &mut Vec<u32>) {
        let Some((x0, y0, x1, y1)) = self.overlapped_cells(min, max) else {
            return;
        };
        for iy in y0..=y1 {
            let row = iy * self.nx;
            let (a, b) = (
                self.starts[row + x0] as usize,
                self.starts[row + x1 + 1] as usize,
            );
            // Cells of one row are contiguous in `items`.
            out.extend_from_slice(&self.items[a..b]);
        }
    }

    /// Calls `f(cell_min, cell_max, items)` for every cell the box `(min, max)` overlaps, with the
    /// cell's bounds and its items, so a caller can skip whole cells.
    pub fn for_each_cell(&self, min: Point, max: Point, mut f: impl FnMut(Point, Point, &[u32])) {
        let Some((x0, y0, x1, y1)) = self.overlapped_cells(min, max) else {
            return;
        };
        for iy in y0..=y1 {
            for ix in x0..=x1 {
                let c = iy * self.nx + ix;
                let (a, b) = (self.starts[c] as usize, self.starts[c + 1] as usize);
                if a == b {
                    continue;
                }
                let lo = (
                    self.origin.0 + ix as f32 * self.cell_m,
                    self.origin.1 + iy as f32 * self.cell_m,
                );
                f(
                    lo,
                    (lo.0 + self.cell_m, lo.1 + self.cell_m),
                    &self.items[a..b],
                );
            }
        }
    }

    /// Builds a grid over points on the cells of `lattice`: the same cell side, the origin moved
    /// by whole cells, so this grid's cell `(ix, iy)` is `lattice`'s cell `(ix + dx, iy + dy)`
    /// (extended beyond its bounds as needed); returns the grid and `(dx, dy)`. `None` when the
    /// points would need more than `MAX_CELLS_PER_AXIS` cells along an axis (stray
    /// coordinates): then [`from_points`](Self::from_points) is the fallback.
    pub fn from_points_on(lattice: &UniformGrid, points: &[Point]) -> Option<(Self, (i64, i64))> {
        let finite = |p: &&Point| p.0.is_finite() && p.1.is_finite();
        let mut lo = (f32::INFINITY, f32::INFINITY);
        let mut hi = (f32::NEG_INFINITY, f32::NEG_INFINITY);
        for p in points.iter().filter(finite) {
            lo = (lo.0.min(p.0), lo.1.min(p.1));
            hi = (hi.0.max(p.0), hi.1.max(p.1));
        }
        if lo.0 > hi.0 {
            lo = lattice.origin;
            hi = lattice.origin;
        }
        let cell_m = lattice.cell_m;
        let whole = |x: f32, o: f32| ((x - o) / cell_m).floor();
        let (dx, dy) = (whole(lo.0, lattice.origin.0), whole(lo.1, lattice.origin.1));
        let cells = |h: f32, l: f32| ((h - l) / cell_m).floor() + 2.0;
        let (nx, ny) = (cells(hi.0, lo.0).max(1.0), cells(hi.1, lo.1).max(1.0));
        let limit = MAX_CELLS_PER_AXIS as f32;
        if !(nx <= limit && ny <= limit && dx.abs() < 1e9 && dy.abs() < 1e9) {
            return None;
        }
        let (nx, ny) = (nx as usize, ny as usize);
        let origin = (
            lattice.origin.0 + dx * cell_m,
            lattice.origin.1 + dy * cell_m,
        );
        let boxes: Vec<(Point, Point)> = points.iter().map(|&p| (p, p)).collect();
        let grid = UniformGrid::with_cells(origin, cell_m, nx, ny, &boxes);
        Some((grid, (dx as i64, dy as i64)))
    }

    /// Calls `f(cell_min, cell_max, a_items, b_items)` for every cell of `a` that the box
    /// `(min, max)` overlaps (cells beyond `a`'s bounds included) where `a` or `b` has items;
    /// `b` lies on `a`'s cells, its cell `(ix, iy)` being `a`'s `(ix + offset.0, iy + offset.1)`
    /// (see [`from_points_on`](Self::from_points_on)). The bounds are `a`'s cell's.
    pub fn for_each_cell_pair(
        a: &UniformGrid,
        b: &UniformGrid,
        offset: (i64, i64),
        min: Point,
        max: Point,
        mut f: impl FnMut(Point, Point, &[u32], &[u32]),
    ) {
        if !(min.0 <= max.0 && min.1 <= max.1) {
            return;
        }
        let cell = |x: f32, o: f32| ((x - o) / a.cell_m).floor();
        // The box in `a`'s cell indices, cut to the cells either grid has (as floats first, so a
        // far box cannot overflow).
        let lo_x = (offset.0 as f32).min(0.0);
        let lo_y = (offset.1 as f32).min(0.0);
        let hi_x = (offset.0 as f32 + b.nx as f32).max(a.nx as f32) - 1.0;
        let hi_y = (offset.1 as f32 + b.ny as f32).max(a.ny as f32) - 1.0;
        let x0 = cell(min.0, a.origin.0).max(lo_x);
        let x1 = cell(max.0, a.origin.0).min(hi_x);
        let y0 = cell(min.1, a.origin.1).max(lo_y);
        let y1 = cell(max.1, a.origin.1).min(hi_y);
        if !(x0 <= x1 && y0 <= y1) {
            return;
        }
        let (x0, x1, y0, y1) = (x0 as i64, x1 as i64, y0 as i64, y1 as i64);
        for iy in y0..=y1 {
            for ix in x0..=x1 {
                let (ia, ib) = (
                    a.cell_items(ix, iy),
                    b.cell_items(ix - offset.0, iy - offset.1),
                );
                if ia.is_empty() && ib.is_empty() {
                    continue;
                }
                let lo = (
                    a.origin.0 + ix as f32 * a.cell_m,
                    a.origin.1 + iy as f32 * a.cell_m,
                );
                f(lo, (lo.0 + a.cell_m, lo.1 + a.cell_m), ia, ib);
            }
        }
    }

    /// The items of cell `(ix, iy)`; none beyond the grid.
    #[inline]
    fn cell_items(&self, ix: i64, iy: i64) -> &[u32] {
        if ix < 0 || iy < 0 || ix >= self.nx as i64 || iy >= self.ny as i64 {
            return &[];
        }
        let c = iy as usize * self.nx + ix as usize;
        &self.items[self.starts[c] as usize..self.starts[c + 1] as usize]
    }

    /// Appends every item whose box may overlap the disc of `radius` around `center`.
    pub fn query_radius(&self, center: Point, radius: f32, out: &mut Vec<u32>) {
        self.query(
            (center.0 - radius, center.1 - radius),
            (center.0 + radius, center.1 + radius),
            out,
        );
    }

    /// Inclusive cell index range `(x0, y0, x1, y1)` covered by a box, clamped to the grid.
    fn cell_range(&self, min: Point, max: Point) -> (usize, usize, usize, usize) {
        let ix = |x: f32| (((x - self.origin.0) / self.cell_m).max(0.0) as usize).min(self.nx - 1);
        let iy = |y: f32| (((y - self.origin.1) / self.cell_m).max(0.0) as usize).min(self.ny - 1);
        (ix(min.0), iy(min.1), ix(max.0), iy(max.1))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn query_finds_boxes_overlapping_the_query_and_skips_far_ones() {
        // Cells of 10 m from the lowest corner (1, 1): box 0 in cell (0, 0), box 1 spans cells
        // x 1..=3, box 2 far away in cell (9, 9).
        let boxes = [
            ((1.0, 1.0), (2.0, 2.0)),
            ((15.0, 5.0), (35.0, 6.0)),
            ((95.0, 95.0), (96.0, 96.0)),
        ];
        let grid = UniformGrid::from_boxes(10.0, &boxes);
        let mut out = Vec::new();
        grid.query((30.0, 0.0), (31.0, 9.0), &mut out);
        // Cells x 2 and 3 both list box 1: repeats are allowed.
        assert_eq!(out, vec![1, 1]);
        out.clear();
        grid.query((0.0, 0.0), (25.0, 9.0), &mut out);
        out.sort_unstable();
        out.dedup();
        assert_eq!(out, vec![0, 1]);
        out.clear();
        grid.query_radius((95.5, 95.5), 1.0, &mut out);
        assert_eq!(out, vec![2]);
        // Cells visited with their bounds: box 0's cell is [1, 11] × [1, 11].
        let mut cells = Vec::new();
        grid.for_each_cell((0.0, 0.0), (5.0, 5.0), |lo, hi, items| {
            cells.push((lo, hi, items.to_vec()))
        });
        assert_eq!(cells, vec![((1.0, 1.0), (11.0, 11.0), vec![0])]);
    }

    #[test]
    fn points_on_another_grids_cells_are_visited_in_those_cells() {
        let boxes = [((0.0, 0.0), (25.0, 3.0)), ((47.0, 41.0), (48.0, 42.0))];
        let statics = UniformGrid::from_boxes(10.0, &boxes);
        // Points left of, inside and right of the static grid's cells.
        let points = [(-31.0, 5.0), (4.0, 4.0), (47.5, 41.5), (95.0, -12.0)];
        let (agents, offset) = UniformGrid::from_points_on(&statics, &points).unwrap();
        let mut seen = Vec::new();
        UniformGrid::for_each_cell_pair(
            &statics,
            &agents,
            offset,
            (-100.0, -100.0),
            (200.0, 200.0),
            |lo, hi, a, b| {
                for &i in b {
                    let p = points[i as usize];
                    // Each point lies in the cell it is reported with (up to rounding).
                    assert!(p.0 >= lo.0 - 1e-3 && p.0 <= hi.0 + 1e-3, "{p:?} {lo:?}");
                    assert!(p.1 >= lo.1 - 1e-3 && p.1 <= hi.1 + 1e-3, "{p:?} {lo:?}");
                    seen.push(i);
                }
                // The static grid's own cells and items.
                let mut own = Vec::new();
                statics.for_each_cell(lo, lo, |l, _, items| {
                    if l == lo {
                        own.extend_from_slice(items);
                    }
                });
                assert_eq!(a, &own[..], "{lo:?}");
            },
        );
        seen.sort_unstable();
        assert_eq!(seen, vec![0, 1, 2, 3]);
        // Stray coordinates would need too many cells: no grid on these cells.
        assert!(UniformGrid::from_points_on(&statics, &[(0.0, 0.0), (1e7, 0.0)]).is_none());
    }

    #[test]
    fn non_finite_boxes_are_never_found_and_empty_grids_answer_nothing() {
        let grid = UniformGrid::from_points(10.0, &[(f32::NAN, 0.0), (5.0, 5.0)]);
        let mut out = Vec::new();
        grid.query((-1e9, -1e9), (1e9, 1e9), &mut out);
        assert_eq!(out, vec![1]);
        let empty = UniformGrid::from_points(10.0, &[]);
        out.clear();
        empty.query((-1.0, -1.0), (1.0, 1.0), &mut out);
        assert!(out.is_empty());
    }
}
