//! The building horizon: per angular bin, a distance beyond which every point is hidden behind
//! a building edge. A conservative shortcut, never a different answer.
//!
//! For a building edge whose angular sweep (seen from the sensor) covers a whole bin, every ray of
//! that bin crosses the edge, at a distance no greater than the larger of its crossings on the two
//! bin boundaries (the crossing distance `r(θ) = p / cos(θ − φ)` is convex in θ). So a corner
//! farther than that in that bin has its line of sight cut by the edge — exactly what the
//! all-pairs test would find. The horizon of a bin is the least such bound over all building
//! edges, padded outward; objects entirely beyond the horizon are skipped as targets and as
//! occluders, and most corner rays in a town end here without any exact test.

use core::f32::consts::{PI, TAU};

use super::geometry::{ceil_i64, fast_atan2, floor_i64, wrap_angle, ANGULAR_BINS};

/// Bins of the horizon: coarser than the occluder index (each spans 2 of its bins), since the
/// horizon only has to be tight on whole building faces.
pub const HORIZON_BINS: usize = 128;
/// Occluder-index bins per horizon bin.
const PER: usize = ANGULAR_BINS / HORIZON_BINS;
use crate::world::Point;

/// Angular shrink of an edge's sweep before deciding which bins it covers: covers the error of
/// [`fast_atan2`] on the edge and on the corner rays, with a wide margin.
const SWEEP_SHRINK: f32 = 1e-3;
/// Relative and absolute outward pads of a horizon distance.
const RELATIVE_PAD: f32 = 1e-3;
const ABSOLUTE_PAD_M: f32 = 1e-2;
/// Edges seen closer than this to edge-on (|sin| of the angle between ray and edge) are not used:
/// their crossing distance changes too fast with the angle for the bound to be robust.
const MIN_SIN_INCIDENCE: f32 = 0.1;

/// Unit vectors of the bin boundaries `−π + k·2π/BINS`, `k = 0..=BINS`.
fn boundary_directions() -> &'static [Point; HORIZON_BINS + 1] {
    use std::sync::OnceLock;
    static TABLE: OnceLock<[Point; HORIZON_BINS + 1]> = OnceLock::new();
    TABLE.get_or_init(|| {
        let mut t = [(0.0, 0.0); HORIZON_BINS + 1];
        for (k, v) in t.iter_mut().enumerate() {
            let a = -PI + k as f64 as f32 * (TAU / HORIZON_BINS as f32);
            *v = (a.cos(), a.sin());
        }
        t
    })
}

/// Per-bin horizon distances of one sensor position, and how far the cameras reach per bin.
#[derive(Clone)]
pub(super) struct Horizon {
    /// Metres; `f32::INFINITY` where no building edge covers the bin.
    pub distance: [f32; HORIZON_BINS],
    /// Metres: the least of the horizon and the farthest camera range touching the bin; −1 where
    /// no camera looks. Nothing wholly beyond its bins' reach can be seen or hide anything seen.
    pub reach: [f32; HORIZON_BINS],
    /// The farthest [`reach`](Self::reach) over all bins (−1 if no camera looks anywhere).
    pub max_reach: f32,
    /// Range-maximum table of `reach` (cyclic): `levels[k][i]` is the farthest reach over
    /// the `2^k` bins from `i`, so [`reach_over`](Self::reach_over) takes two lookups.
    levels: [[f32; HORIZON_BINS]; LEVELS + 1],
}

/// Levels of the range-maximum table above the bins themselves: spans 2, 4, …, [`HORIZON_BINS`].
const LEVELS: usize = HORIZON_BINS.trailing_zeros() as usize;

impl Default for Horizon {
    fn default() -> Self {
        Horizon {
            distance: [f32::INFINITY; HORIZON_BINS],
            reach: [f32::INFINITY; HORIZON_BINS],
            max_reach: f32::INFINITY,
            levels: [[f32::INFINITY; HORIZON_BINS]; LEVELS + 1],
        }
    }
}

impl Horizon {
    /// Clears the horizon (nothing hidden).
    pub fn clear(&mut self) {
        self.distance.fill(f32::INFINITY);
    }

    /// Sets [`reach`](Self::reach) from the horizon and the cameras, given as world-frame
    /// `(centre direction, half-angle, range)`: a bin's camera range is the farthest range of
    /// the cameras whose view touches the bin (a bin of margin either side), −1 for none.
    pub fn set_reach(&mut self, cameras: impl Iterator<Item = (f32, f32, f32)>) {
        let width = TAU / HORIZON_BINS as f32;
        self.reach.fill(-1.0);
        for (centre, half, range) in cameras {
            if half >= PI - width {
                self.reach.iter_mut().for_each(|r| *r = r.max(range));
                continue;
            }
            let b0 = floor_i64((centre - half + PI) / width) - 1;
            let b1 = floor_i64((centre + half + PI) / width) + 1;
            for b in b0..=b1 {
                let r = &mut self.reach[b.rem_euclid(HORIZON_BINS as i64) as usize];
                *r = r.max(range);
            }
        }
        for (reach, &horizon) in self.reach.iter_mut().zip(self.distance.iter()) {
            *reach = reach.min(horizon);
        }
        self.max_reach = self.reach.iter().copied().fold(-1.0, f32::max);
        // Straight loops without a modulo (the wrapped tail apart), so they vectorise.
        fn span_max(src: &[f32; HORIZON_BINS], dst: &mut [f32; HORIZON_BINS], half: usize) {
            let n = HORIZON_BINS;
            for ((d, &x), &y) in dst[..n - half]
                .iter_mut()
                .zip(&src[..n - half])
                .zip(&src[half..])
            {
                *d = x.max(y);
            }
            for ((d, &x), &y) in dst[n - half..]
                .iter_mut()
                .zip(&src[n - half..])
                .zip(&src[..half])
            {
                *d = x.max(y);
            }
        }
        self.levels[0] = self.reach;
        for k in 1..=LEVELS {
            let (done, rest) = self.levels.split_at_mut(k);
            span_max(&done[k - 1], &mut rest[0], 1 << (k - 1));
        }
    }

    /// Lowers the horizon with the edges of a building `outline` that face `sensor`, out to
    /// `range` metres (edges farther than that cannot matter). `counter_clockwise` is the
    /// outline's orientation (the edges facing away lie behind the facing ones).
    pub fn add_outline(
        &mut self,
        sensor: Point,
        outline: &[Point],
        counter_clockwise: bool,
        range: f32,
    ) {
        let n = outline.len();
        if n < 2 {
            return;
        }
        let mut prev = outline[n - 1];
        // The direction of the shared vertex, when the previous edge computed it.
        let mut shared = None;
        for &next in outline {
            shared = self.add_edge(sensor, prev, next, counter_clockwise, range, shared);
            prev = next;
        }
    }

    /// Lowers the horizon with edge `a`–`b`; `alpha_a` is the direction of `a` if already known
    /// (the same value [`fast_atan2`] gives). Returns the direction of `b` if it computed it.
    fn add_edge(
        &mut self,
        sensor: Point,
        a: Point,
        b: Point,
        ccw: bool,
        range: f32,
        alpha_a: Option<f32>,
    ) -> Option<f32> {
        let a = (a.0 - sensor.0, a.1 - sensor.1);
        let b = (b.0 - sensor.0, b.1 - sensor.1);
        let e = (b.0 - a.0, b.1 - a.1);
        let len = (e.0 * e.0 + e.1 * e.1).sqrt();
        // cross(a, e) < 0: the sensor is right of the edge, outside a counter-clockwise outline.
        let cross_ae = a.0 * e.1 - a.1 * e.0;
        let facing = if ccw { cross_ae < 0.0 } else { cross_ae > 0.0 };
        // Perpendicular distance to the edge's line: skip edges wholly out of range.
        let perpendicular = (cross_ae / len).abs();
        if !facing || len <= 0.0 || perpendicular > range {
            return None;
        }
        let alpha_a = alpha_a.unwrap_or_else(|| fast_atan2(a.1, a.0));
        let alpha_b = fast_atan2(b.1, b.0);
        let sweep = wrap_angle(alpha_b - alpha_a);
        if sweep.abs() >= PI - 1e-3 {
            return Some(alpha_b); // passes (almost) through the sensor
        }
        let (lo, hi) = if sweep >= 0.0 {
            (alpha_a, alpha_a + sweep)
        } else {
            (alpha_a + sweep, alpha_a)
        };
        let (lo, hi) = (lo + SWEEP_SHRINK, hi - SWEEP_SHRINK);
        let width = TAU / HORIZON_BINS as f32;
        // Bins k with [−π + k·w, −π + (k+1)·w] inside [lo, hi].
        let k0 = ceil_i64((lo + PI) / width);
        let k1 = floor_i64((hi + PI) / width) - 1;
        if k1 < k0 {
            return Some(alpha_b);
        }
        let dirs = boundary_directions();
        // Ray u crosses the edge's line at t = cross(a, e) / cross(u, e).
        let crossing = |k: i64| {
            let u = dirs[k.rem_euclid(HORIZON_BINS as i64) as usize];
            let denom = u.0 * e.1 - u.1 * e.0;
            if denom.abs() < MIN_SIN_INCIDENCE * len {
                return f32::INFINITY;
            }
            let t = cross_ae / denom;
            if t > 0.0 {
                t
            } else {
                f32::INFINITY
            }
        };
        // A bin already at or within the edge's perpendicular distance keeps its horizon: every
        // crossing of the edge's line is at least that far (|cross(u, e)| ≤ |e| for a unit
        // ray), less a relative rounding of about 1e-6, which the padding of the bound (a
        // relative 1e-3 and 1 cm) more than covers; so the bound is farther and would not
        // replace it. Such bins skip their crossings (each a division): behind the nearest
        // buildings most are (profile of the SUMO co-simulation's street canyons, 2026-12-17).
        // The crossing at a bin's far boundary is kept for the next bin's near one, as before.
        let mut last = None;
        for k in k0..=k1 {
            let bin = &mut self.distance[k.rem_euclid(HORIZON_BINS as i64) as usize];
            if *bin <= perpendicular {
                continue;
            }
            let r_prev = match last {
                Some((at, r)) if at == k => r,
                _ => crossing(k),
            };
            let r_next = crossing(k + 1);
            let bound = r_prev.max(r_next) * (1.0 + RELATIVE_PAD) + ABSOLUTE_PAD_M;
            if bound < *bin {
                *bin = bound;
            }
            last = Some((k + 1, r_next));
        }
        Some(alpha_b)
    }

    /// The farthest [`reach`](Self::reach) over the bins of an extent (`None` = every bin),
    /// metres (−1 if no camera looks there).
    pub fn reach_over(&self, extent: Option<(i64, i64)>) -> f32 {
        match extent {
            Some((b0, b1))
                if (b1.div_euclid(PER as i64) - b0.div_euclid(PER as i64))
                    < HORIZON_BINS as i64 =>
            {
                // The maximum over the horizon bins a..=b (cyclic), from two overlapping spans
                // of 2^k bins: the same value as a scan (max is exact).
                let (a, b) = (b0.div_euclid(PER as i64), b1.div_euclid(PER as i64));
                let len = (b - a + 1) as u32;
                let k = 31 - len.leading_zeros();
                let wrap = |i: i64| i.rem_euclid(HORIZON_BINS as i64) as usize;
                // (Level 0 is `reach` itself: one bin is two lookups of the same value.)
                let level = &self.levels[k as usize];
                let r = level[wrap(a)].max(level[wrap(b + 1 - (1 << k))]);
                r.max(-1.0)
            }
            _ => self.max_reach,
        }
    }

    /// [`reach_over`](Self::reach_over) by a scan of the bins (the definition).
    #[cfg(test)]
    fn reach_over_scan(&self, extent: Option<(i64, i64)>) -> f32 {
        match extent {
            Some((b0, b1))
                if (b1.div_euclid(PER as i64) - b0.div_euclid(PER as i64))
                    < HORIZON_BINS as i64 =>
            {
                (b0.div_euclid(PER as i64)..=b1.div_euclid(PER as i64))
                    .map(|b| self.reach[b.rem_euclid(HORIZON_BINS as i64) as usize])
                    .fold(-1.0, f32::max)
            }
            _ => self.reach.iter().copied().fold(-1.0, f32::max),
        }
    }

    /// The horizon distance of occluder-index bin `bin` (see [`ANGULAR_BINS`]), metres.
    #[inline]
    pub fn distance_at(&self, bin: usize) -> f32 {
        self.distance[bin / PER]
    }

    /// The reach of occluder-index bin `bin`, metres.
    #[cfg(test)]
    pub fn reach_at(&self, bin: usize) -> f32 {
        self.reach[bin / PER]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sensors::occlusion::bin_of;

    #[test]
    fn a_wall_ten_metres_east_sets_the_horizon_of_the_bins_it_covers() {
        // Wall x = 10, y −5..5: covers directions atan(5/10) = ±26.6°. A ray at angle θ meets it
        // at 10 / cos θ; at 0° the bin's bound is 10 / cos(2.8°) · 1.001 + 0.01 ≈ 10.02 m.
        // Counter-clockwise: (10,−5) → (11,−5) → (11,5) → (10,5); the facing edge is x = 10.
        let mut h = Horizon::default();
        let wall = [(10.0, -5.0), (11.0, -5.0), (11.0, 5.0), (10.0, 5.0)];
        h.add_outline((0.0, 0.0), &wall, true, 100.0);
        let d0 = h.distance_at(bin_of(0.001));
        assert!(d0 > 10.0 && d0 < 10.04, "{d0}");
        // At 20° (bin 19.7°..22.5°): 10 / cos 20° = 10.64 m, the bound 10 / cos 22.5° = 10.82 m + pads.
        let d20 = h.distance_at(bin_of(20f32.to_radians()));
        assert!(d20 > 10.64 && d20 < 10.86, "{d20}");
        // Beyond the wall's sweep, and behind the sensor: no horizon.
        assert_eq!(h.distance_at(bin_of(30f32.to_radians())), f32::INFINITY);
        assert_eq!(h.distance_at(bin_of(PI - 0.01)), f32::INFINITY);
    }

    #[test]
    fn only_edges_facing_the_sensor_count() {
        // The same wall given clockwise but flagged counter-clockwise: its far edge x = 11 is then
        // taken as facing, giving a horizon just beyond 11 m, still conservative.
        let mut h = Horizon::default();
        let clockwise = [(10.0, -5.0), (10.0, 5.0), (11.0, 5.0), (11.0, -5.0)];
        h.add_outline((0.0, 0.0), &clockwise, true, 100.0);
        let d0 = h.distance_at(bin_of(0.001));
        assert!(d0 > 11.0 && d0 < 11.04, "{d0}");
        h.clear();
        h.add_outline((0.0, 0.0), &clockwise, false, 100.0);
        assert!(h.distance_at(bin_of(0.001)) < 10.04);
    }

    #[test]
    fn out_of_range_edges_do_not_count() {
        let mut h = Horizon::default();
        let far = [(150.0, -5.0), (151.0, -5.0), (151.0, 5.0), (150.0, 5.0)];
        h.add_outline((0.0, 0.0), &far, true, 100.0);
        assert!(h.distance.iter().all(|d| d.is_infinite()));
    }

    #[test]
    fn reach_is_the_nearer_of_horizon_and_camera_range() {
        let mut h = Horizon::default();
        let wall = [(10.0, -5.0), (11.0, -5.0), (11.0, 5.0), (10.0, 5.0)];
        h.add_outline((0.0, 0.0), &wall, true, 100.0);
        // One camera seeing 50 m over directions 0..1 rad (centre 0.5, half-angle 0.5).
        h.set_reach([(0.5, 0.5, 50.0)].into_iter());
        assert!(h.reach_at(bin_of(0.001)) < 10.04);
        assert_eq!(h.reach_at(bin_of(0.9)), 50.0);
        assert_eq!(h.reach_at(bin_of(-0.1)), -1.0);
        assert_eq!(h.reach_at(bin_of(1.1)), -1.0);
        assert_eq!(h.reach_over(Some((0, 3 * PER as i64))), -1.0);
    }

    #[test]
    fn reach_over_equals_the_scan_for_every_bin_range() {
        let mut h = Horizon::default();
        let wall = [(10.0, -5.0), (11.0, -5.0), (11.0, 5.0), (10.0, 5.0)];
        h.add_outline((0.0, 0.0), &wall, true, 100.0);
        let far = [(-30.0, 20.0), (-29.0, 20.0), (-29.0, 60.0), (-30.0, 60.0)];
        h.add_outline((0.0, 0.0), &far, true, 100.0);
        h.set_reach([(0.5, 0.9, 50.0), (2.5, 0.4, 80.0), (-2.9, 0.2, 30.0)].into_iter());
        let n = ANGULAR_BINS as i64;
        for b0 in -n - 3..2 * n {
            for len in 0..n + 3 {
                let ext = Some((b0, b0 + len));
                assert_eq!(h.reach_over(ext), h.reach_over_scan(ext), "{ext:?}");
            }
        }
        assert_eq!(h.reach_over(None), h.reach_over_scan(None));
    }
}
