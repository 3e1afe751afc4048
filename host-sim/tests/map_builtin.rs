//! The built-in maps against the numbers they are meant to have (CARLA Town01: about
//! 394 m × 329 m, 20 junctions, T-junctions; Town02: about 197 m × 197 m, 16 junctions on a
//! 4 × 4 grid at 65 m), and the completeness of the lane graph.

use civs_firmware::messages::ObjectClass;
use civs_sim::map::graph::{LaneGraph, Turn};
use civs_sim::map::{builtin, MapError};
use civs_sim::world::{JunctionControl, Map};

fn size(map: &Map) -> (f32, f32) {
    let ((x0, y0), (x1, y1)) = map.bounds;
    (x1 - x0, y1 - y0)
}

fn count(map: &Map, c: JunctionControl) -> usize {
    map.junctions.iter().filter(|j| j.control == c).count()
}

#[test]
fn town01_has_carla_town01_scale() {
    let map = builtin("town01").unwrap();
    let (w, h) = size(&map);
    // 4 spacings of 96.75 m + a 7 m road = 394 m; 3 of 107.33 m + 7 m = 329 m.
    assert!(
        (w - 394.0).abs() < 0.01 && (h - 329.0).abs() < 0.01,
        "{w} × {h}"
    );
    assert_eq!(map.junctions.len(), 20);
    // 5 × 4 grid, 3 inner vertical segments missing: 31 − 3 = 28 segments, 56 lanes.
    assert_eq!(map.lanes.len(), 56);
    // Inner 6 get lights, 10 outer-ring T's stop signs, 4 corners are bends.
    assert_eq!(count(&map, JunctionControl::TrafficLight), 6);
    assert_eq!(count(&map, JunctionControl::StopSign), 10);
    assert_eq!(count(&map, JunctionControl::Priority), 4);
}

#[test]
fn town02_has_carla_town02_scale() {
    let map = builtin("town02").unwrap();
    let (w, h) = size(&map);
    // 3 × 65 m + 7 m of road = 202 m, within 3 % of Town02's 197 m.
    assert!(
        (w - 202.0).abs() < 0.01 && (h - 202.0).abs() < 0.01,
        "{w} × {h}"
    );
    assert!((w - 197.0).abs() / 197.0 < 0.03);
    assert_eq!(map.junctions.len(), 16);
    // 4 × 4 grid: 2 × 4 × 3 = 24 segments, 48 lanes.
    assert_eq!(map.lanes.len(), 48);
    assert_eq!(count(&map, JunctionControl::TrafficLight), 4);
    assert_eq!(count(&map, JunctionControl::StopSign), 8);
    assert_eq!(count(&map, JunctionControl::Priority), 4);
}

#[test]
fn unknown_name_lists_the_allowed_ones() {
    let err = builtin("town03").unwrap_err();
    assert_eq!(
        err,
        MapError::UnknownMap {
            name: "town03".into()
        }
    );
    assert_eq!(
        err.to_string(),
        "unknown built-in map `town03`; allowed: town01, town02"
    );
}

#[test]
fn lanes_are_3_5_m_right_hand_and_in_bounds() {
    for name in ["town01", "town02"] {
        let map = builtin(name).unwrap();
        let ((x0, y0), (x1, y1)) = map.bounds;
        for lane in &map.lanes {
            assert_eq!(lane.width, 3.5);
            assert_eq!(lane.shape.len(), 2);
            let (a, b) = (lane.shape[0], lane.shape[1]);
            // Straight along x or y, 1.75 m right of the road centre line (a multiple of the
            // spacing): heading east → y = row·dy − 1.75; north → x = col·dx + 1.75 (right of travel).
            let (dx, dy) = (b.0 - a.0, b.1 - a.1);
            assert!(
                dx.abs() < 1e-3 || dy.abs() < 1e-3,
                "{} is not axis-aligned",
                lane.id
            );
            for p in [a, b] {
                assert!(
                    p.0 >= x0 && p.0 <= x1 && p.1 >= y0 && p.1 <= y1,
                    "{} leaves the bounds",
                    lane.id
                );
            }
            if dy.abs() < 1e-3 {
                // Road centre y = a.1 + 1.75·sign(dx).
                let centre = a.1 + 1.75 * dx.signum();
                let spacing = if name == "town01" {
                    (329.0 - 7.0) / 3.0
                } else {
                    65.0
                };
                let r = centre / spacing;
                assert!(
                    (r - r.round()).abs() < 1e-3,
                    "{}: road centre y {centre}",
                    lane.id
                );
            } else {
                let centre = a.0 - 1.75 * dy.signum();
                let spacing = if name == "town01" {
                    (394.0 - 7.0) / 4.0
                } else {
                    65.0
                };
                let r = centre / spacing;
                assert!(
                    (r - r.round()).abs() < 1e-3,
                    "{}: road centre x {centre}",
                    lane.id
                );
            }
        }
    }
}

#[test]
fn every_lane_has_a_successor_and_no_u_turns() {
    for name in ["town01", "town02"] {
        let map = builtin(name).unwrap();
        let graph = LaneGraph::build(&map).unwrap();
        for (l, next) in graph.successors.iter().enumerate() {
            assert!(
                !next.is_empty(),
                "{name}: lane {} has no successor",
                map.lanes[l].id
            );
            // The grids have no dead ends, so no U-turns anywhere.
            assert!(
                next.iter().all(|c| c.turn != Turn::UTurn),
                "{name}: U-turn after {}",
                map.lanes[l].id
            );
            for c in next {
                assert_eq!(graph.end_junction[l], c.junction);
                assert_eq!(graph.start_junction[c.to], c.junction);
            }
        }
    }
}

#[test]
fn turn_counts_match_the_junction_shapes() {
    // Town02: 4 crossroads × 4 approaches × 3 ways + 8 T's × 3 approaches × 2 ways + 4 bends × 2
    // approaches × 1 way = 48 + 48 + 8 = 104 movements.
    let map = builtin("town02").unwrap();
    let graph = LaneGraph::build(&map).unwrap();
    let total: usize = graph.successors.iter().map(Vec::len).sum();
    assert_eq!(total, 104);
    let straight = graph
        .successors
        .iter()
        .flatten()
        .filter(|c| c.turn == Turn::Straight)
        .count();
    // Straight: 4 × 4 at crossroads + 8 × 2 at T's (the through road) = 32.
    assert_eq!(straight, 32);
    // Town01: 16 T's × 6 + 4 bends × 2 = 104 as well.
    let map = builtin("town01").unwrap();
    let graph = LaneGraph::build(&map).unwrap();
    assert_eq!(graph.successors.iter().map(Vec::len).sum::<usize>(), 104);
}

#[test]
fn buildings_and_street_furniture_are_present_and_clear_of_the_roads() {
    for name in ["town01", "town02"] {
        let map = builtin(name).unwrap();
        let buildings: Vec<_> = map.obstacles.iter().filter(|o| o.class.is_none()).collect();
        let furniture: Vec<_> = map
            .obstacles
            .iter()
            .filter(|o| o.class == Some(ObjectClass::StaticObstacle))
            .collect();
        assert!(
            buildings.len() >= 9,
            "{name}: {} buildings",
            buildings.len()
        );
        assert!(
            furniture.len() >= 50,
            "{name}: {} pieces of furniture",
            furniture.len()
        );
        for o in &map.obstacles {
            assert!(o.outline.len() >= 3);
            // Counter-clockwise: positive signed area.
            let n = o.outline.len();
            let area: f32 = (0..n)
                .map(|k| {
                    o.outline[k].0 * o.outline[(k + 1) % n].1
                        - o.outline[(k + 1) % n].0 * o.outline[k].1
                })
                .sum::<f32>()
                * 0.5;
            assert!(area > 0.0, "{name}: clockwise obstacle {:?}", o.outline);
            // Nothing stands on a lane: every point is more than half a lane from every lane
            // centre line, which on these axis-aligned lanes is a box test.
            for &(x, y) in &o.outline {
                for lane in &map.lanes {
                    let (a, b) = (lane.shape[0], lane.shape[1]);
                    let (lx0, lx1) = (a.0.min(b.0) - 1.75, a.0.max(b.0) + 1.75);
                    let (ly0, ly1) = (a.1.min(b.1) - 1.75, a.1.max(b.1) + 1.75);
                    assert!(
                        !(x > lx0 && x < lx1 && y > ly0 && y < ly1),
                        "{name}: obstacle point ({x}, {y}) on lane {}",
                        lane.id
                    );
                }
            }
        }
        // Furniture sizes: all small (a bus stop of 4 m × 1 m is the largest).
        for f in furniture {
            let xs = f.outline.iter().map(|p| p.0);
            let span = xs.clone().fold(f32::MIN, f32::max) - xs.fold(f32::MAX, f32::min);
            assert!(span <= 4.01, "{name}: furniture {span} m wide");
        }
    }
}

#[test]
fn maps_are_deterministic() {
    assert_eq!(builtin("town01").unwrap(), builtin("town01").unwrap());
    assert_eq!(builtin("town02").unwrap(), builtin("town02").unwrap());
    assert_ne!(
        builtin("town01").unwrap().obstacles,
        builtin("town02").unwrap().obstacles
    );
}

#[test]
fn dead_ends_get_u_turns_and_stray_lanes_are_errors() {
    // One segment between two nodes: both ends are dead ends, so each lane's only way on is
    // the U-turn into the other.
    let mut spec = civs_sim::map::grid::GridSpec::town02();
    spec.columns = 2;
    spec.rows = 1;
    spec.with_obstacles = false;
    let map = spec.build();
    assert_eq!(map.lanes.len(), 2);
    let graph = LaneGraph::build(&map).unwrap();
    assert_eq!(graph.successors[0].len(), 1);
    assert_eq!(graph.successors[0][0].to, 1);
    assert_eq!(graph.successors[0][0].turn, Turn::UTurn);
    assert_eq!(graph.successors[1][0].to, 0);
    // A lane ending 40 m from the nearest junction centre has nowhere to go.
    let mut stray = map.clone();
    stray.lanes[0].shape[1] = (105.0, -1.75);
    match LaneGraph::build(&stray) {
        Err(MapError::LaneEndsNowhere {
            lane, distance_m, ..
        }) => {
            assert_eq!(lane, "j0_0>j1_0");
            assert!((distance_m - (40.0f32.powi(2) + 1.75f32.powi(2)).sqrt()).abs() < 1e-3);
        }
        other => panic!("expected LaneEndsNowhere, got {other:?}"),
    }
}
