//! Paths vehicles drive along (lane centre lines, turn curves through junctions) and oriented
//! rectangles for the swept-outline conflict analysis.

use crate::world::Point;

/// A path parametrised by arc length: sample points with their tangent headings.
#[derive(Clone, Debug, PartialEq)]
pub struct Path {
    points: Vec<Point>,
    headings: Vec<f32>,
    cumulative: Vec<f32>,
    /// Interpolate the heading between samples (curves) instead of holding each segment's
    /// heading (polylines, whose corners are real corners).
    smooth: bool,
}

/// Samples of a turn curve; 24 keeps the chord error of a 10 m-radius quarter circle under 3 mm.
const CURVE_SAMPLES: usize = 24;

fn dist(a: Point, b: Point) -> f32 {
    ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt()
}

fn lerp_angle(a: f32, b: f32, t: f32) -> f32 {
    a + crate::map::graph::wrap_angle(b - a) * t
}

impl Path {
    /// A polyline (a lane's centre line); at least two distinct points.
    pub fn polyline(shape: &[Point]) -> Path {
        let mut points = Vec::with_capacity(shape.len());
        for &p in shape {
            if points.last() != Some(&p) {
                points.push(p);
            }
        }
        let mut headings: Vec<f32> = points
            .windows(2)
            .map(|w| crate::map::graph::heading(w[0], w[1]))
            .collect();
        if let Some(&last) = headings.last() {
            headings.push(last);
        }
        Path::from_samples(points, headings, false)
    }

    /// A cubic Bezier from `p0` leaving along heading `h0` to `p3` arriving along heading `h3`,
    /// its control points set so that a right-angle turn between equal legs approximates a
    /// circular arc (control length 0.552 × leg); straight and U-turn cases handled apart.
    pub fn turn(p0: Point, h0: f32, p3: Point, h3: f32) -> Path {
        let d0 = (h0.cos(), h0.sin());
        let d3 = (h3.cos(), h3.sin());
        let chord = dist(p0, p3);
        let cross = d0.0 * d3.1 - d0.1 * d3.0;
        let dot = d0.0 * d3.0 + d0.1 * d3.1;
        let (k0, k3) = if cross.abs() < 1e-3 {
            if dot > 0.0 {
                (chord / 3.0, chord / 3.0)
            } else {
                (chord, chord)
            }
        } else {
            // Legs: p0 + t·d0 = p3 − u·d3.
            let (rx, ry) = (p3.0 - p0.0, p3.1 - p0.1);
            let t = (rx * d3.1 - ry * d3.0) / cross;
            let u = (rx * d0.1 - ry * d0.0) / cross;
            let theta = dot.clamp(-1.0, 1.0).acos();
            let factor = 4.0 / 3.0 * (theta / 4.0).tan() / (theta / 2.0).tan();
            if t > 0.0 && u > 0.0 {
                (factor * t, factor * u)
            } else {
                (chord / 3.0, chord / 3.0)
            }
        };
        let p1 = (p0.0 + d0.0 * k0, p0.1 + d0.1 * k0);
        let p2 = (p3.0 - d3.0 * k3, p3.1 - d3.1 * k3);
        let mut points = Vec::with_capacity(CURVE_SAMPLES + 1);
        let mut headings = Vec::with_capacity(CURVE_SAMPLES + 1);
        for k in 0..=CURVE_SAMPLES {
            let t = k as f32 / CURVE_SAMPLES as f32;
            let m = 1.0 - t;
            let b = |a: f32, b: f32, c: f32, d: f32| {
                m * m * m * a + 3.0 * m * m * t * b + 3.0 * m * t * t * c + t * t * t * d
            };
            let db = |a: f32, b: f32, c: f32, d: f32| {
                3.0 * m * m * (b - a) + 6.0 * m * t * (c - b) + 3.0 * t * t * (d - c)
            };
            points.push((b(p0.0, p1.0, p2.0, p3.0), b(p0.1, p1.1, p2.1, p3.1)));
            let (dx, dy) = (db(p0.0, p1.0, p2.0, p3.0), db(p0.1, p1.1, p2.1, p3.1));
            headings.push(if dx.abs() + dy.abs() < 1e-6 {
                h0
            } else {
                dy.atan2(dx)
            });
        }
        Path::from_samples(points, headings, true)
    }

    fn from_samples(points: Vec<Point>, headings: Vec<f32>, smooth: bool) -> Path {
        let mut cumulative = Vec::with_capacity(points.len());
        let mut total = 0.0;
        for (k, &p) in points.iter().enumerate() {
            if k > 0 {
                total += dist(points[k - 1], p);
            }
            cumulative.push(total);
        }
        Path {
            points,
            headings,
            cumulative,
            smooth,
        }
    }

    /// Length, metres.
    pub fn length(&self) -> f32 {
        self.cumulative.last().copied().unwrap_or(0.0)
    }

    /// First point.
    pub fn start(&self) -> Point {
        self.points[0]
    }

    /// Last point.
    pub fn end(&self) -> Point {
        self.points[self.points.len() - 1]
    }

    /// Heading at the start.
    pub fn start_heading(&self) -> f32 {
        self.headings[0]
    }

    /// Heading at the end.
    pub fn end_heading(&self) -> f32 {
        self.headings[self.headings.len() - 1]
    }

    /// Point and heading at arc length `s`; before the start and past the end the path is
    /// extended straight along its end headings.
    pub fn pose_at(&self, s: f32) -> (Point, f32) {
        let n = self.points.len();
        if s <= 0.0 || n < 2 {
            let (p, h) = (self.points[0], self.headings[0]);
            return ((p.0 + h.cos() * s, p.1 + h.sin() * s), h);
        }
        let len = self.length();
        if s >= len {
            let (p, h) = (self.points[n - 1], self.headings[n - 1]);
            let e = s - len;
            return ((p.0 + h.cos() * e, p.1 + h.sin() * e), h);
        }
        // Index of the segment containing s: the last sample with cumulative <= s.
        let k = self
            .cumulative
            .partition_point(|&c| c <= s)
            .saturating_sub(1)
            .min(n - 2);
        let seg = self.cumulative[k + 1] - self.cumulative[k];
        let t = if seg > 0.0 {
            (s - self.cumulative[k]) / seg
        } else {
            0.0
        };
        let (a, b) = (self.points[k], self.points[k + 1]);
        let p = (a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t);
        let h = if self.smooth {
            lerp_angle(self.headings[k], self.headings[k + 1], t)
        } else {
            self.headings[k]
        };
        (p, h)
    }
}

/// An oriented rectangle: centre, heading of its length axis, half extents.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Obb {
    /// Centre.
    pub center: Point,
    /// Heading of the length axis, radians.
    pub heading: f32,
    /// Half the length, metres.
    pub half_length: f32,
    /// Half the width, metres.
    pub half_width: f32,
}

impl Obb {
    /// The four corners, counter-clockwise.
    pub fn corners(&self) -> [Point; 4] {
        let (s, c) = self.heading.sin_cos();
        let (l, w) = (self.half_length, self.half_width);
        let p = |a: f32, b: f32| (self.center.0 + c * a - s * b, self.center.1 + s * a + c * b);
        [p(l, w), p(-l, w), p(-l, -w), p(l, -w)]
    }

    /// Whether two rectangles overlap (separating-axis test over the four edge normals;
    /// touching counts as overlapping).
    pub fn overlaps(&self, other: &Obb) -> bool {
        let r = self.half_length.hypot(self.half_width) + other.half_length.hypot(other.half_width);
        if dist(self.center, other.center) > r {
            return false;
        }
        let (a, b) = (self.corners(), other.corners());
        for h in [
            self.heading,
            self.heading + core::f32::consts::FRAC_PI_2,
            other.heading,
            other.heading + core::f32::consts::FRAC_PI_2,
        ] {
            let axis = (h.cos(), h.sin());
            let project = |pts: &[Point; 4]| {
                pts.iter()
                    .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), p| {
                        let d = p.0 * axis.0 + p.1 * axis.1;
                        (lo.min(d), hi.max(d))
                    })
            };
            let (alo, ahi) = project(&a);
            let (blo, bhi) = project(&b);
            if ahi < blo || bhi < alo {
                return false;
            }
        }
        true
    }
}

impl Path {
    /// Centre and heading of a body of `length` whose front is at arc length `front`
    /// ([`axle_body`]).
    pub fn body(&self, front: f32, length: f32) -> (Point, f32) {
        axle_body(|f| self.pose_at(f), front, length)
    }
}

/// Wheelbase as a share of the outline length (cars 2.7 m of 4.54 m, buses about 7 m of 12 m).
pub const WHEELBASE_SHARE: f32 = 0.6;

/// Centre and heading of a body of `length` whose front is at arc length `front` on a path
/// given by `pose_at`: both axles on the path, equal overhangs, the body along the chord
/// between the axles. On a curve the middle cuts a little inside and the ends swing a little
/// out, as a real vehicle's do; on a straight it is centred on the path.
pub fn axle_body(pose_at: impl Fn(f32) -> (Point, f32), front: f32, length: f32) -> (Point, f32) {
    let wheelbase = length * WHEELBASE_SHARE;
    let overhang = (length - wheelbase) * 0.5;
    let (f, h) = pose_at(front - overhang);
    let (r, _) = pose_at(front - overhang - wheelbase);
    let center = ((f.0 + r.0) * 0.5, (f.1 + r.1) * 0.5);
    let (dx, dy) = (f.0 - r.0, f.1 - r.1);
    let heading = if dx.abs() + dy.abs() < 1e-5 {
        h
    } else {
        dy.atan2(dx)
    };
    (center, heading)
}

/// An entry lane, a turn path and an exit lane driven as one: arc length 0 is the turn's start,
/// negative values lie on the entry lane, values past the turn's length on the exit lane.
#[derive(Clone, Copy, Debug)]
pub struct Chain<'a> {
    /// The lane before the junction.
    pub entry: &'a Path,
    /// The turn path.
    pub turn: &'a Path,
    /// The lane after the junction.
    pub exit: &'a Path,
}

impl Chain<'_> {
    /// Point and heading at chain arc length `f`.
    pub fn pose_at(&self, f: f32) -> (Point, f32) {
        let len = self.turn.length();
        if f < 0.0 {
            self.entry.pose_at(self.entry.length() + f)
        } else if f > len {
            self.exit.pose_at(f - len)
        } else {
            self.turn.pose_at(f)
        }
    }

    /// Centre and heading of a body of `length` whose front is at chain arc length `front`
    /// ([`axle_body`]).
    pub fn body(&self, front: f32, length: f32) -> (Point, f32) {
        axle_body(|f| self.pose_at(f), front, length)
    }
}
