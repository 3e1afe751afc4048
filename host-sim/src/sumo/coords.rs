//! SUMO's coordinates and angles → the world frame. The one place where they are converted.
//!
//! **Positions.** SUMO network coordinates are metres, x east and y north, in the network's
//! projection *with the `<location netOffset>` already applied*: netconvert computes
//! `net = projected + netOffset` once when it builds the network, and every later SUMO output
//! (lane shapes, junctions, polygons written by polyconvert for that network, TraCI positions,
//! FCD `x`/`y`) is in those network coordinates. We take them as our world frame unchanged, so a
//! position here is the same number a user sees in `sumo-gui`. (Subtracting netOffset again would
//! give projected coordinates, typically UTM values near 5·10⁵ m, where `f32` only resolves
//! about 3 cm.) The offset is kept in [`net::NetInfo`](super::net::NetInfo) for users who need
//! geo-coordinates.
//!
//! **Angles.** SUMO's vehicle angle is degrees clockwise from north; our heading is radians
//! counter-clockwise from east: `heading = (90° − angle)` in radians, wrapped to (−π, π].
//!
//! **Reference point.** SUMO's vehicle position is the centre of the front bumper; our
//! [`Agent`](crate::world::Agent) pose is the centre of the outline, so we back off half the
//! length along the heading.

use civs_firmware::messages::Pose;

/// Heading in radians counter-clockwise from east, wrapped to (−π, π], of a SUMO angle in degrees
/// clockwise from north.
pub fn heading_from_sumo_angle(angle_deg: f64) -> f64 {
    let heading = (90.0 - angle_deg).to_radians();
    // rem_euclid gives [0, 2π); shift to (−π, π].
    let wrapped = (heading + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU);
    let h = wrapped - std::f64::consts::PI;
    if h <= -std::f64::consts::PI {
        h + std::f64::consts::TAU
    } else {
        h
    }
}

/// The world-frame pose of the outline centre of a road user SUMO reports at front-bumper
/// position `(x, y)` (network coordinates, metres) with `angle_deg` (degrees clockwise from
/// north) and outline `length_m`.
///
/// Used by both the TraCI client and the FCD reader.
pub fn sumo_to_world(x: f64, y: f64, angle_deg: f64, length_m: f64) -> Pose {
    let heading = heading_from_sumo_angle(angle_deg);
    let half = 0.5 * length_m;
    Pose {
        x: (x - half * heading.cos()) as f32,
        y: (y - half * heading.sin()) as f32,
        heading: heading as f32,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, PI};

    #[test]
    fn compass_angles_map_to_mathematical_headings() {
        // North (0°) is +y = π/2; east (90°) is 0; south (180°) is −π/2; west (270°) is π.
        assert!((heading_from_sumo_angle(0.0) - FRAC_PI_2).abs() < 1e-12);
        assert!(heading_from_sumo_angle(90.0).abs() < 1e-12);
        assert!((heading_from_sumo_angle(180.0) + FRAC_PI_2).abs() < 1e-12);
        assert!((heading_from_sumo_angle(270.0) - PI).abs() < 1e-12);
        // 45° (north-east) is π/4; 315° (north-west) is 3π/4.
        assert!((heading_from_sumo_angle(45.0) - PI / 4.0).abs() < 1e-12);
        assert!((heading_from_sumo_angle(315.0) - 3.0 * PI / 4.0).abs() < 1e-12);
    }

    #[test]
    fn position_backs_off_half_the_length_from_the_front_bumper() {
        // A 5 m car driving east with its front bumper at (10, 2): centre at (7.5, 2).
        let east = sumo_to_world(10.0, 2.0, 90.0, 5.0);
        assert!((east.x - 7.5).abs() < 1e-6 && (east.y - 2.0).abs() < 1e-6);
        // Driving north with the front at (0, 10): centre at (0, 7.5).
        let north = sumo_to_world(0.0, 10.0, 0.0, 5.0);
        assert!(north.x.abs() < 1e-6 && (north.y - 7.5).abs() < 1e-6);
        // Driving south-west (225°), 4 m long: centre 2 m back along (−√½, −√½), i.e. +√2 each.
        let sw = sumo_to_world(0.0, 0.0, 225.0, 4.0);
        let r = 2.0_f32.sqrt();
        assert!((sw.x - r).abs() < 1e-6 && (sw.y - r).abs() < 1e-6);
    }
}
