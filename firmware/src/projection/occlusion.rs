//! Angular shadows of locally detected objects, and how much of a cell they cover.
//!
//! The rule (stated once more in [`crate::projection`]): an object's shadow is the bearing
//! interval between its outline's extreme corner bearings, at ranges beyond its nearest corner.
//! The interval is measured from the bearing of the object's centre, so an outline behind the
//! ego that straddles ±180° gives a narrow interval around 180°, not its complement. An outline
//! that contains the ego (or touches it, or whose centre is at the ego) shadows every bearing
//! from range 0.

use core::f32::consts::PI;

use heapless::Vec;

use crate::config::MAX_OBJECTS;
use crate::messages::PerceivedObject;

use super::sector::bearing;

/// One object's shadow.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Shadow {
    /// Lowest bearing, radians; may lie below −π when the shadow wraps.
    lo: f32,
    /// Highest bearing, radians; may lie above π when the shadow wraps. `hi − lo < 2π`.
    hi: f32,
    /// Squared range of the nearest corner (0 for an outline containing the ego).
    near_sq: f32,
    /// The outline contains the ego: every bearing is shadowed.
    full_circle: bool,
}

impl Shadow {
    /// The shadow of `object`, or `None` when a corner or the centre is not finite.
    pub(crate) fn of(object: &PerceivedObject) -> Option<Shadow> {
        let corners = object.corners();
        let centre = bearing(object.ahead, object.left)?;
        let mut near_sq = f32::INFINITY;
        let mut bearings = [0.0f32; 4];
        for (b, &(a, l)) in bearings.iter_mut().zip(corners.iter()) {
            *b = bearing(a, l)?;
            let r2 = a * a + l * l;
            if !r2.is_finite() {
                return None;
            }
            near_sq = near_sq.min(r2);
        }
        let centre_at_ego = object.ahead * object.ahead + object.left * object.left == 0.0;
        if centre_at_ego || near_sq == 0.0 || contains_origin(&corners) {
            return Some(Shadow {
                lo: -PI,
                hi: PI,
                near_sq: 0.0,
                full_circle: true,
            });
        }
        let (mut lo, mut hi) = (0.0f32, 0.0f32);
        for b in bearings {
            let d = wrap(b - centre);
            lo = lo.min(d);
            hi = hi.max(d);
        }
        Some(Shadow {
            lo: centre + lo,
            hi: centre + hi,
            near_sq,
            full_circle: false,
        })
    }

    /// The parts of this shadow inside the bearing interval `[a, b]` (`b − a ≤ π`), for a cell
    /// whose squared mid-radius is `mid_sq`: only shadows whose nearest corner is nearer than the
    /// mid-radius count. Pushes at most two pieces (a shadow wrapping past ±π can meet the cell
    /// once on each side).
    fn pieces_in(&self, a: f32, b: f32, mid_sq: f32, out: &mut Vec<(f32, f32), PIECES>) {
        if self.near_sq >= mid_sq {
            return;
        }
        if self.full_circle {
            let _ = out.push((a, b));
            return;
        }
        for shift in [-2.0 * PI, 0.0, 2.0 * PI] {
            let (lo, hi) = ((self.lo + shift).max(a), (self.hi + shift).min(b));
            if hi > lo {
                // Capacity is 2 per shadow, and `Shadows` holds at most MAX_OBJECTS shadows.
                let _ = out.push((lo, hi));
            }
        }
    }
}

/// Capacity of the piece list of one cell.
const PIECES: usize = 2 * MAX_OBJECTS + 1;

/// The shadows of (at most [`MAX_OBJECTS`]) detections.
pub(crate) type Shadows = Vec<Shadow, MAX_OBJECTS>;

/// The shadows of the first [`MAX_OBJECTS`] detections with finite outlines.
pub(crate) fn shadows_of(detections: &[PerceivedObject]) -> Shadows {
    let mut shadows = Shadows::new();
    for s in detections.iter().filter_map(Shadow::of) {
        if shadows.push(s).is_err() {
            break;
        }
    }
    shadows
}

/// The angular width of `[a, b]` covered by the union of the shadows counting for a cell at
/// squared mid-radius `mid_sq`.
pub(crate) fn covered_width(shadows: &Shadows, a: f32, b: f32, mid_sq: f32) -> f32 {
    let mut pieces: Vec<(f32, f32), PIECES> = Vec::new();
    for s in shadows {
        s.pieces_in(a, b, mid_sq, &mut pieces);
    }
    pieces.sort_unstable_by(|p, q| p.0.total_cmp(&q.0));
    let (mut covered, mut frontier) = (0.0f32, a);
    for &(lo, hi) in pieces.iter() {
        let start = lo.max(frontier);
        if hi > start {
            covered += hi - start;
            frontier = hi;
        }
    }
    covered
}

/// `angle` wrapped into [−π, π] (for differences of two bearings in [−π, π]).
fn wrap(angle: f32) -> f32 {
    if angle > PI {
        angle - 2.0 * PI
    } else if angle < -PI {
        angle + 2.0 * PI
    } else {
        angle
    }
}

/// Whether the origin lies inside or on a quadrilateral with positive area (corners in order,
/// either orientation). A zero-area outline never contains it.
fn contains_origin(corners: &[(f32, f32); 4]) -> bool {
    let mut positive = false;
    let mut negative = false;
    for (i, &(x0, y0)) in corners.iter().enumerate() {
        let (x1, y1) = corners.get((i + 1) % 4).copied().unwrap_or((x0, y0));
        let cross = x0 * y1 - y0 * x1;
        positive |= cross > 0.0;
        negative |= cross < 0.0;
    }
    let area2: f32 = corners
        .iter()
        .enumerate()
        .map(|(i, &(x0, y0))| {
            let (x1, y1) = corners.get((i + 1) % 4).copied().unwrap_or((x0, y0));
            x0 * y1 - y0 * x1
        })
        .sum();
    area2 != 0.0 && !(positive && negative)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::messages::ObjectClass;

    fn car(ahead: f32, left: f32) -> PerceivedObject {
        PerceivedObject {
            id: 1,
            class: ObjectClass::Car,
            ahead,
            left,
            heading: 0.0,
            speed: 0.0,
            length: 4.0,
            width: 2.0,
            confidence: 90,
        }
    }

    #[test]
    fn car_ahead_shadow_spans_its_near_corners() {
        // Corners (8, ±1) and (12, ±1): extreme bearings ±atan(1/8) = ±0.1244 rad; nearest
        // corner range² = 64 + 1 = 65.
        let s = Shadow::of(&car(10.0, 0.0)).unwrap();
        assert!(
            (s.lo + 0.1244).abs() < 0.004 && (s.hi - 0.1244).abs() < 0.004,
            "{s:?}"
        );
        assert_eq!(s.near_sq, 65.0);
        assert!(!s.full_circle);
    }

    #[test]
    fn car_behind_wraps_around_pi_narrowly() {
        // Centre at 180°; corners at 180° ± atan(1/8): hi − lo ≈ 0.249, not 2π − 0.249.
        let s = Shadow::of(&car(-10.0, 0.0)).unwrap();
        assert!((s.hi - s.lo - 0.2488).abs() < 0.008, "{s:?}");
        let mut shadows = Shadows::new();
        shadows.push(s).unwrap();
        // Nothing of the half-plane ahead is covered.
        assert_eq!(covered_width(&shadows, -PI / 2.0, PI / 2.0, 1.0e9), 0.0);
        // But the strip behind, seen across −π, is covered on both sides.
        let w = covered_width(&shadows, -PI, -PI + 0.5, 1.0e9)
            + covered_width(&shadows, PI - 0.5, PI, 1.0e9);
        assert!((w - 0.2488).abs() < 0.008, "{w}");
    }

    #[test]
    fn car_around_the_ego_shadows_everything() {
        let s = Shadow::of(&car(0.5, 0.0)).unwrap();
        assert!(s.full_circle);
        assert_eq!(s.near_sq, 0.0);
    }

    #[test]
    fn union_does_not_double_count_overlaps() {
        let mut shadows = Shadows::new();
        shadows
            .push(Shadow {
                lo: 0.0,
                hi: 0.4,
                near_sq: 1.0,
                full_circle: false,
            })
            .unwrap();
        shadows
            .push(Shadow {
                lo: 0.2,
                hi: 0.5,
                near_sq: 1.0,
                full_circle: false,
            })
            .unwrap();
        shadows
            .push(Shadow {
                lo: 0.7,
                hi: 0.8,
                near_sq: 1.0,
                full_circle: false,
            })
            .unwrap();
        // Beyond range: ignored.
        shadows
            .push(Shadow {
                lo: 0.0,
                hi: 1.0,
                near_sq: 100.0,
                full_circle: false,
            })
            .unwrap();
        let w = covered_width(&shadows, 0.1, 0.75, 50.0);
        // [0.1, 0.5] ∪ [0.7, 0.75] = 0.4 + 0.05.
        assert!((w - 0.45).abs() < 1e-6, "{w}");
    }

    #[test]
    fn non_finite_objects_cast_no_shadow() {
        assert_eq!(Shadow::of(&car(f32::NAN, 0.0)), None);
        let mut c = car(10.0, 0.0);
        c.length = f32::INFINITY;
        assert_eq!(Shadow::of(&c), None);
    }
}
