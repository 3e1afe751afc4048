//! Plane geometry of line of sight: segment–outline intersection and cheap angles.

use std::hint::select_unpredictable;

use crate::world::Point;

/// Angular bins of the full circle in the per-observer occluder index (`occlusion.rs`, 1.4°
/// each); the building horizon (`horizon.rs`) keeps one distance per two of them.
pub const ANGULAR_BINS: usize = 256;

/// `a × b`, the z component of the cross product.
#[inline]
fn cross(a: Point, b: Point) -> f32 {
    a.0 * b.1 - a.1 * b.0
}

#[inline]
fn sub(a: Point, b: Point) -> Point {
    (a.0 - b.0, a.1 - b.1)
}

/// Whether the closed segments `p–q` and `a–b` share a point (touching counts: a line of sight
/// that grazes an outline's corner is blocked).
#[inline]
pub fn segments_intersect(p: Point, q: Point, a: Point, b: Point) -> bool {
    let d = sub(q, p);
    let e = sub(b, a);
    let o1 = cross(d, sub(a, p));
    let o2 = cross(d, sub(b, p));
    if (o1 > 0.0 && o2 > 0.0) || (o1 < 0.0 && o2 < 0.0) {
        return false;
    }
    let o3 = cross(e, sub(p, a));
    let o4 = cross(e, sub(q, a));
    if (o3 > 0.0 && o4 > 0.0) || (o3 < 0.0 && o4 < 0.0) {
        return false;
    }
    if o1 == 0.0 && o2 == 0.0 {
        // Collinear: they meet only if their extents along the line overlap.
        let along = |v: Point| v.0 * d.0 + v.1 * d.1;
        let (s0, s1) = (along(p), along(q));
        let (t0, t1) = (along(a), along(b));
        return s0.min(s1) <= t0.max(t1) && t0.min(t1) <= s0.max(s1);
    }
    true
}

/// Whether the segment `p–q` meets the boundary of the closed polygon `outline`.
///
/// The sensor is never inside another outline in a valid scene, and a corner of the target inside
/// an occluder is hidden only if the segment crosses that occluder's boundary, which it then does
/// (it starts outside); so the boundary test is the line-of-sight test.
///
/// Equal to [`segments_intersect`] on every edge: each vertex's side of the line `p–q` is
/// computed once (the same float operations) and shared by its two edges, and an outline with
/// every vertex strictly on one side is rejected without any edge test.
#[inline]
pub fn segment_hits_outline(p: Point, q: Point, outline: &[Point]) -> bool {
    let n = outline.len();
    if n == 0 {
        return false;
    }
    let d = sub(q, p);
    let side = |v: Point| cross(d, sub(v, p));
    let mut prev = outline[n - 1];
    let mut o_prev = side(prev);
    for &next in outline {
        let o_next = side(next);
        // Edge prev–next: (o1, o2) = (o_prev, o_next) as in `segments_intersect(p, q, prev, next)`.
        if !((o_prev > 0.0 && o_next > 0.0) || (o_prev < 0.0 && o_next < 0.0)) {
            let e = sub(next, prev);
            let o3 = cross(e, sub(p, prev));
            let o4 = cross(e, sub(q, prev));
            if !((o3 > 0.0 && o4 > 0.0) || (o3 < 0.0 && o4 < 0.0)) {
                if o_prev == 0.0 && o_next == 0.0 {
                    let along = |v: Point| v.0 * d.0 + v.1 * d.1;
                    let (s0, s1) = (along(p), along(q));
                    let (t0, t1) = (along(prev), along(next));
                    if s0.min(s1) <= t0.max(t1) && t0.min(t1) <= s0.max(s1) {
                        return true;
                    }
                } else {
                    return true;
                }
            }
        }
        prev = next;
        o_prev = o_next;
    }
    false
}

/// `atan2(y, x)` to within 2e-5 rad (a minimax polynomial), about five times cheaper than the
/// library call; used for every angle of the sensor model so all of them agree.
#[inline]
pub fn fast_atan2(y: f32, x: f32) -> f32 {
    use core::f32::consts::{FRAC_PI_2, PI};
    let (ax, ay) = (x.abs(), y.abs());
    if ax == 0.0 && ay == 0.0 {
        return 0.0;
    }
    // Selects, not branches: the octant of a ray is a coin flip to the branch predictor.
    let le = ay <= ax;
    let (num, den) = (
        select_unpredictable(le, ay, ax),
        select_unpredictable(le, ax, ay),
    );
    let t = num / den;
    let t2 = t * t;
    // atan(t) on [0, 1], error below 1.1e-5 rad (Abramowitz & Stegun 4.4.49-style fit).
    let a = t
        * (0.999_866
            + t2 * (-0.330_299_5 + t2 * (0.180_141 + t2 * (-0.085_133 + t2 * 0.020_835_1))));
    let a = select_unpredictable(ay > ax, FRAC_PI_2 - a, a);
    let a = select_unpredictable(x < 0.0, PI - a, a);
    select_unpredictable(y < 0.0, -a, a)
}

/// `⌊x⌋` as an integer (saturating; 0 for NaN). With SSE4.1 (x86-64-v3, the workspace's host
/// target) `floor` is one `roundss` instruction; without it, a library call.
#[inline]
pub fn floor_i64(x: f32) -> i64 {
    x.floor() as i64
}

/// `⌈x⌉` as an integer, inline.
#[inline]
pub fn ceil_i64(x: f32) -> i64 {
    -floor_i64(-x)
}

/// `angle` wrapped into `(-π, π]`.
#[inline]
pub fn wrap_angle(angle: f32) -> f32 {
    use core::f32::consts::{PI, TAU};
    if angle > -PI && angle <= PI {
        return angle;
    }
    // One turn covers the differences of two wrapped angles; the remainder handles the rest.
    let mut a = if angle.abs() <= 3.0 * PI {
        angle
    } else {
        angle % TAU
    };
    if a > PI {
        a -= TAU;
    } else if a <= -PI {
        a += TAU;
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crossing_touching_and_missing_segments() {
        // An X crossing at (1, 1).
        assert!(segments_intersect(
            (0.0, 0.0),
            (2.0, 2.0),
            (0.0, 2.0),
            (2.0, 0.0)
        ));
        // Touching at an endpoint counts.
        assert!(segments_intersect(
            (0.0, 0.0),
            (1.0, 1.0),
            (1.0, 1.0),
            (2.0, 0.0)
        ));
        // Parallel, apart.
        assert!(!segments_intersect(
            (0.0, 0.0),
            (2.0, 0.0),
            (0.0, 1.0),
            (2.0, 1.0)
        ));
        // Collinear, disjoint, then overlapping.
        assert!(!segments_intersect(
            (0.0, 0.0),
            (1.0, 0.0),
            (2.0, 0.0),
            (3.0, 0.0)
        ));
        assert!(segments_intersect(
            (0.0, 0.0),
            (2.5, 0.0),
            (2.0, 0.0),
            (3.0, 0.0)
        ));
        // Would cross if extended, but the segment stops short.
        assert!(!segments_intersect(
            (0.0, 0.0),
            (0.9, 0.0),
            (1.0, -1.0),
            (1.0, 1.0)
        ));
    }

    #[test]
    fn segment_through_a_unit_square_is_blocked_and_one_beside_it_is_not() {
        let square = [(1.0, -0.5), (2.0, -0.5), (2.0, 0.5), (1.0, 0.5)];
        assert!(segment_hits_outline((0.0, 0.0), (3.0, 0.0), &square));
        assert!(!segment_hits_outline((0.0, 0.0), (3.0, 2.0), &square));
    }

    #[test]
    fn outline_test_equals_the_per_edge_test() {
        // Pseudo-random segments against a hexagon and a square, touching and collinear cases
        // included by snapping to a coarse lattice.
        let hexagon: Vec<Point> = (0..6)
            .map(|k| {
                let t = k as f32 * core::f32::consts::TAU / 6.0;
                (2.0 * t.cos(), 2.0 * t.sin())
            })
            .collect();
        let square = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)];
        let mut state = 12345u32;
        let mut next = || {
            state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            ((state >> 8) % 13) as f32 * 0.5 - 3.0
        };
        for _ in 0..20_000 {
            let (p, q) = ((next(), next()), (next(), next()));
            for outline in [&hexagon[..], &square[..]] {
                let n = outline.len();
                let per_edge =
                    (0..n).any(|i| segments_intersect(p, q, outline[(i + n - 1) % n], outline[i]));
                assert_eq!(segment_hits_outline(p, q, outline), per_edge, "{p:?} {q:?}");
            }
        }
    }

    #[test]
    fn fast_atan2_agrees_with_the_library_everywhere() {
        for i in 0..3600 {
            let a = i as f32 * core::f32::consts::TAU / 3600.0 - core::f32::consts::PI;
            for r in [0.01_f32, 1.0, 300.0] {
                let (y, x) = (r * a.sin(), r * a.cos());
                let err = wrap_angle(fast_atan2(y, x) - y.atan2(x)).abs();
                assert!(err < 2e-5, "angle {a}: error {err}");
            }
        }
    }

    #[test]
    fn integer_floor_and_ceil_match_the_library() {
        for x in [-2.5f32, -2.0, -0.1, 0.0, 0.1, 1.0, 1.9, 511.999, -511.5] {
            assert_eq!(floor_i64(x), x.floor() as i64, "{x}");
            assert_eq!(ceil_i64(x), x.ceil() as i64, "{x}");
        }
    }

    #[test]
    fn wrap_angle_maps_into_the_half_open_interval() {
        use core::f32::consts::PI;
        assert_eq!(wrap_angle(0.0), 0.0);
        assert!((wrap_angle(1.5 * PI) + 0.5 * PI).abs() < 1e-6);
        assert!((wrap_angle(-1.5 * PI) - 0.5 * PI).abs() < 1e-6);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-6);
        assert!((wrap_angle(7.0 * PI + 0.5) - (-PI + 0.5)).abs() < 1e-5);
        assert!((wrap_angle(-2.5 * PI) - (-0.5 * PI)).abs() < 1e-6);
    }
}
