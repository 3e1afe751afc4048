//! The field of view as 5 angular slices × 3 range rings, and which cell an ego-frame point is in.
//!
//! Ranges are compared squared (no square root: micromath's is an approximation, and squaring
//! is exact IEEE arithmetic, identical on host and Cortex-M). Bearings come from
//! `micromath::F32Ext::atan2` (maximum error 0.003 rad, about 0.17°).

use core::f32::consts::PI;

use crate::config::{ObuConfig, RINGS, SLICES};

/// The bearing of an ego-frame point, radians in [−π, π], counter-clockwise from ahead.
///
/// The origin (and points whose squared range underflows to 0) has bearing 0 by definition.
/// `None` when a coordinate is not finite.
pub(crate) fn bearing(ahead: f32, left: f32) -> Option<f32> {
    if !ahead.is_finite() || !left.is_finite() {
        return None;
    }
    if ahead * ahead + left * left == 0.0 {
        return Some(0.0);
    }
    let b = micromath::F32Ext::atan2(left, ahead);
    if b.is_finite() {
        Some(b.clamp(-PI, PI))
    } else {
        None
    }
}

/// The geometry of the circular projection, derived once from the configuration.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Sector {
    /// Half-angle of the field of view, clamped to [0, π]; NaN becomes 0 (an empty view).
    half: f32,
    /// Angular width of one slice.
    slice_width: f32,
    /// Radial width of one ring; a non-positive or NaN width gives an empty view.
    ring_width: f32,
}

impl Sector {
    /// The sector of `config`.
    pub(crate) fn new(config: &ObuConfig) -> Self {
        let half = if config.fov_half_angle_rad.is_nan() {
            0.0
        } else {
            config.fov_half_angle_rad.clamp(0.0, PI)
        };
        let ring_width = if config.ring_width_m.is_finite() && config.ring_width_m > 0.0 {
            config.ring_width_m
        } else {
            0.0
        };
        Sector {
            half,
            slice_width: 2.0 * half / SLICES as f32,
            ring_width,
        }
    }

    /// The cell (`ring * SLICES + slice`) holding the ego-frame point, or `None` outside the view.
    pub(crate) fn cell_of(&self, ahead: f32, left: f32) -> Option<usize> {
        // The range first: most received objects lie beyond the rings, and skip the atan2.
        let ring = self.ring_of(ahead * ahead + left * left)?;
        let b = bearing(ahead, left)?;
        let slice = self.slice_of(b)?;
        Some(ring * SLICES + slice)
    }

    /// The ring whose band `[k·w, (k+1)·w)` holds a point at squared range `r2`.
    fn ring_of(&self, r2: f32) -> Option<usize> {
        (0..RINGS).find(|&k| {
            let outer = (k + 1) as f32 * self.ring_width;
            r2 < outer * outer
        })
    }

    /// Whether a point at squared range `r2` lies in some ring: `ring_of(r2).is_some()`, as one
    /// comparison with the outer ring's (the bands grow outwards).
    pub(crate) fn within_rings(&self, r2: f32) -> bool {
        let outer = RINGS as f32 * self.ring_width;
        r2 < outer * outer
    }

    /// The slice holding bearing `b`: slice `j` is `[−half + j·s, −half + (j+1)·s)`, and the
    /// left edge `+half` itself belongs to the last slice.
    fn slice_of(&self, b: f32) -> Option<usize> {
        if self.slice_width <= 0.0 || b < -self.half || b > self.half {
            return None;
        }
        // Saturating float-to-int cast: b + half >= 0 here, and the `min` keeps +half in range.
        let j = ((b + self.half) / self.slice_width) as usize;
        Some(j.min(SLICES - 1))
    }

    /// The bearing interval `[lo, hi]` of `slice`.
    pub(crate) fn slice_bounds(&self, slice: usize) -> (f32, f32) {
        let lo = -self.half + slice as f32 * self.slice_width;
        (lo, lo + self.slice_width)
    }

    /// The squared mid-radius of `ring`, `((ring + ½) · w)²`.
    pub(crate) fn mid_radius_sq(&self, ring: usize) -> f32 {
        let mid = (ring as f32 + 0.5) * self.ring_width;
        mid * mid
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sector() -> Sector {
        Sector::new(&ObuConfig::PAPER)
    }

    #[test]
    fn straight_ahead_at_30_m_is_ring_1_middle_slice() {
        // Ring 1 = 25..50 m, middle slice = slice 2; cell = 1 * 5 + 2.
        assert_eq!(sector().cell_of(30.0, 0.0), Some(7));
    }

    #[test]
    fn right_and_left_edges() {
        // Exactly to the right (−90°) opens slice 0, exactly to the left (+90°) is in slice 4.
        assert_eq!(sector().cell_of(0.0, -10.0), Some(0));
        assert_eq!(sector().cell_of(0.0, 10.0), Some(4));
        // Slightly behind is outside.
        assert_eq!(sector().cell_of(-0.5, 10.0), None);
    }

    #[test]
    fn ring_boundaries_are_half_open() {
        assert_eq!(sector().cell_of(25.0, 0.0), Some(7));
        assert_eq!(sector().cell_of(24.99, 0.0), Some(2));
        assert_eq!(sector().cell_of(74.99, 0.0), Some(12));
        assert_eq!(sector().cell_of(75.0, 0.0), None);
    }

    #[test]
    fn within_rings_is_having_a_ring() {
        // 25 m rings: 75 m (5,625 m²) is the first range outside.
        let s = sector();
        for r2 in [
            0.0,
            1.0,
            624.0,
            625.0,
            2_500.0,
            5_624.99,
            5_625.0,
            1.0e9,
            f32::NAN,
        ] {
            assert_eq!(s.within_rings(r2), s.ring_of(r2).is_some(), "r² = {r2}");
        }
        assert!(s.within_rings(5_624.99) && !s.within_rings(5_625.0));
        assert!(!s.within_rings(f32::INFINITY) && !s.within_rings(f32::NAN));
    }

    #[test]
    fn origin_and_non_finite_points() {
        assert_eq!(sector().cell_of(0.0, 0.0), Some(2));
        assert_eq!(sector().cell_of(f32::NAN, 0.0), None);
        assert_eq!(sector().cell_of(f32::INFINITY, 0.0), None);
        assert_eq!(sector().cell_of(1.0e30, 1.0e30), None);
    }

    #[test]
    fn degenerate_configuration_gives_an_empty_view() {
        let mut c = ObuConfig::PAPER;
        c.ring_width_m = f32::NAN;
        assert_eq!(Sector::new(&c).cell_of(10.0, 0.0), None);
        let mut c = ObuConfig::PAPER;
        c.fov_half_angle_rad = f32::NAN;
        assert_eq!(Sector::new(&c).cell_of(10.0, 0.0), None);
    }
}
