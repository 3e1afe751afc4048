//! Buildings and street furniture of a grid map: the static occluders.
//!
//! Cross-section of a road side, measured from the road's centre line:
//!
//! | from | to | what |
//! | --- | --- | --- |
//! | 0 | 3.5 m | the lane |
//! | 3.5 m | 6.5 m | sidewalk ([`SIDEWALK_WIDTH_M`]); furniture stands centred [`FURNITURE_OFFSET_M`] from the kerb, pedestrians walk behind it |
//! | 6.5 m | | buildings |
//!
//! Sizes (footprints, metres): tree trunk and low crown an octagon of radius [`TREE_RADIUS_M`];
//! pole [`POLE_SIDE_M`] square; traffic sign plate [`SIGN_SIZE_M`] (across the road × along it);
//! bus-stop shelter [`BUS_STOP_SIZE_M`] (along × across). Buildings are the blocks inset by the
//! sidewalk, cut into pieces of about [`BUILDING_TARGET_M`] with [`BUILDING_GAP_M`] alleys.
//!
//! Placement: along both sides of every road that face a block, a slot every
//! [`FURNITURE_SPACING_M`] outside the junction boxes holds a tree (45 %), a pole (20 %) or
//! nothing, drawn from the map's fixed furniture seed; every approach to a stop sign or traffic
//! light gets a sign plate 2 m before the box on its right; every third segment gets a bus stop
//! at its middle on the right of its `a → b` lane. Only sides facing a block are furnished: the
//! land outside the outer ring is left open.

use civs_firmware::messages::ObjectClass;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::world::{JunctionControl, Obstacle, Point};

use super::grid::{GridSpec, Segment};

/// Sidewalk width between kerb and building line, metres.
pub const SIDEWALK_WIDTH_M: f32 = 3.0;
/// Distance of furniture centres from the kerb, metres.
pub const FURNITURE_OFFSET_M: f32 = 0.6;
/// Tree footprint radius (octagon), metres.
pub const TREE_RADIUS_M: f32 = 0.4;
/// Pole footprint side, metres.
pub const POLE_SIDE_M: f32 = 0.3;
/// Sign plate: across the road × along it, metres.
pub const SIGN_SIZE_M: (f32, f32) = (0.8, 0.1);
/// Bus-stop shelter: along the road × across it, metres.
pub const BUS_STOP_SIZE_M: (f32, f32) = (4.0, 1.0);
/// Distance between furniture slots along a road side, metres.
pub const FURNITURE_SPACING_M: f32 = 9.0;
/// Target building length, metres.
pub const BUILDING_TARGET_M: f32 = 25.0;
/// Alley between neighbouring buildings, metres.
pub const BUILDING_GAP_M: f32 = 4.0;

/// A rectangle centred at `c`, with `along` on the unit direction `d` and `across` normal to it,
/// counter-clockwise.
fn rect(c: Point, d: Point, along: f32, across: f32) -> Vec<Point> {
    let (ha, hc) = (along * 0.5, across * 0.5);
    let n = (-d.1, d.0);
    let p = |a: f32, b: f32| (c.0 + d.0 * a + n.0 * b, c.1 + d.1 * a + n.1 * b);
    vec![p(ha, -hc), p(ha, hc), p(-ha, hc), p(-ha, -hc)]
}

fn octagon(c: Point, r: f32) -> Vec<Point> {
    (0..8)
        .map(|k| {
            let a = (k as f32 + 0.5) * core::f32::consts::FRAC_PI_4;
            (c.0 + r * a.cos(), c.1 + r * a.sin())
        })
        .collect()
}

fn furniture(outline: Vec<Point>) -> Obstacle {
    Obstacle {
        outline,
        class: Some(ObjectClass::StaticObstacle),
    }
}

/// Buildings filling the blocks, then furniture along the roads, in a fixed order.
pub fn place(spec: &GridSpec, segments: &[Segment]) -> Vec<Obstacle> {
    let mut out = buildings(spec);
    let mut rng = ChaCha8Rng::seed_from_u64(spec.furniture_seed);
    let road_half = spec.lane_width_m;
    let kerb_offset = road_half + FURNITURE_OFFSET_M;
    let (max_x, max_y) = spec.node_center((spec.columns - 1, spec.rows - 1));
    let inside = |p: Point| p.0 > 0.0 && p.1 > 0.0 && p.0 < max_x && p.1 < max_y;
    let h = spec.junction_half_size_m;
    for (index, seg) in segments.iter().enumerate() {
        let a = spec.node_center(seg.a);
        let b = spec.node_center(seg.b);
        let len = ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt();
        let d = ((b.0 - a.0) / len, (b.1 - a.1) / len);
        let right = (d.1, -d.0);
        let at = |s: f32, side: f32| {
            (
                a.0 + d.0 * s + right.0 * side,
                a.1 + d.1 * s + right.1 * side,
            )
        };
        let bus_stop_at = (index % 3 == 0).then_some(len * 0.5);
        // side = +1: right of a → b; -1: left of it (right of b → a).
        for side in [1.0f32, -1.0] {
            if !inside(at(len * 0.5, side * kerb_offset)) {
                continue;
            }
            let mut s = h + 4.0;
            while s <= len - h - 4.0 {
                let near_stop =
                    bus_stop_at.is_some_and(|m| (s - m).abs() < BUS_STOP_SIZE_M.0 * 0.5 + 1.0);
                let draw = rng.gen::<f32>();
                if !near_stop || side < 0.0 {
                    let c = at(s, side * kerb_offset);
                    if draw < 0.45 {
                        out.push(furniture(octagon(c, TREE_RADIUS_M)));
                    } else if draw < 0.65 {
                        out.push(furniture(rect(c, d, POLE_SIDE_M, POLE_SIDE_M)));
                    }
                }
                s += FURNITURE_SPACING_M;
            }
            // Sign plate on the right of the lane approaching the far junction: the a → b lane
            // approaches b (side +1), the b → a lane approaches a (side -1).
            let (approached, s_sign) = if side > 0.0 {
                (seg.b, len - h - 2.0)
            } else {
                (seg.a, h + 2.0)
            };
            if matches!(
                spec.control(approached),
                JunctionControl::StopSign | JunctionControl::TrafficLight
            ) {
                out.push(furniture(rect(
                    at(s_sign, side * kerb_offset),
                    d,
                    SIGN_SIZE_M.1,
                    SIGN_SIZE_M.0,
                )));
            }
            if let (Some(m), true) = (bus_stop_at, side > 0.0) {
                let c = at(m, side * (road_half + 0.1 + BUS_STOP_SIZE_M.1 * 0.5));
                out.push(furniture(rect(c, d, BUS_STOP_SIZE_M.0, BUS_STOP_SIZE_M.1)));
            }
        }
    }
    out
}

/// A building footprint `x0..x1 × y0..y1`, counter-clockwise from its south-west corner, with
/// the corners flagged `[sw, se, ne, nw]` cut by `c` along both edges.
fn footprint(x0: f32, y0: f32, x1: f32, y1: f32, cut: [bool; 4], c: f32) -> Vec<Point> {
    let mut p = Vec::with_capacity(8);
    let mut corner = |on: bool, a: Point, b: Point, sharp: Point| {
        if on {
            p.push(a);
            p.push(b);
        } else {
            p.push(sharp);
        }
    };
    corner(cut[0], (x0, y0 + c), (x0 + c, y0), (x0, y0));
    corner(cut[1], (x1 - c, y0), (x1, y0 + c), (x1, y0));
    corner(cut[2], (x1, y1 - c), (x1 - c, y1), (x1, y1));
    corner(cut[3], (x0 + c, y1), (x0, y1 - c), (x0, y1));
    p
}

/// Buildings: each block inset by road half-width plus sidewalk, cut into pieces. The corner
/// pieces are chamfered where the sidewalk rounds the junction: the right-turn path has radius
/// `h − lane/2` about a point `h` in from both road centre lines, the kerb `lane/2` inside that
/// and the building line a sidewalk further, so the chamfer runs `h − inset` along both edges.
fn buildings(spec: &GridSpec) -> Vec<Obstacle> {
    let inset = spec.lane_width_m + SIDEWALK_WIDTH_M;
    let chamfer = (spec.junction_half_size_m - inset).max(0.0);
    let mut out = Vec::new();
    for ((x0, y0), (x1, y1)) in spec.blocks() {
        let (bx0, by0, bx1, by1) = (x0 + inset, y0 + inset, x1 - inset, y1 - inset);
        if bx1 <= bx0 || by1 <= by0 {
            continue;
        }
        let pieces = |len: f32| ((len / BUILDING_TARGET_M).round() as usize).max(1);
        let (nx, ny) = (pieces(bx1 - bx0), pieces(by1 - by0));
        let w = (bx1 - bx0 - BUILDING_GAP_M * (nx - 1) as f32) / nx as f32;
        let hgt = (by1 - by0 - BUILDING_GAP_M * (ny - 1) as f32) / ny as f32;
        let c = chamfer.min(w * 0.45).min(hgt * 0.45);
        for j in 0..ny {
            for i in 0..nx {
                // Inner pieces of big blocks would be hidden anyway; keep only the ones on the
                // block's edge (courtyards behind them are empty).
                if i > 0 && j > 0 && i + 1 < nx && j + 1 < ny {
                    continue;
                }
                let px0 = bx0 + i as f32 * (w + BUILDING_GAP_M);
                let py0 = by0 + j as f32 * (hgt + BUILDING_GAP_M);
                let (west, east, south, north) = (i == 0, i + 1 == nx, j == 0, j + 1 == ny);
                let cut = [west && south, east && south, east && north, west && north];
                out.push(Obstacle {
                    outline: footprint(px0, py0, px0 + w, py0 + hgt, cut, c),
                    class: None,
                });
            }
        }
    }
    out
}
