//! Occlusion geometry on scenes worked out by hand. The observer ("ego") sits at the origin
//! heading east (+x) unless said otherwise; cars are 4.54 m × 1.76 m (half 2.27 × 0.88), the bus
//! 12 m × 2.55 m (half 6 × 1.275). The ray to a corner (cx, cy) is the line y = x·cy/cx.

use civs_firmware::messages::{ObjectClass, Pose};
use civs_sim::sensors::{CameraConfig, SensingWorld, Truth, Visibility};
use civs_sim::world::{Agent, AgentKind, Map, Obstacle};

fn agent(id: u32, kind: AgentKind, x: f32, y: f32, heading: f32) -> Agent {
    let (length, width) = match kind {
        AgentKind::Bus => (12.0, 2.55),
        _ => (4.54, 1.76),
    };
    Agent {
        id,
        kind,
        pose: Pose { x, y, heading },
        speed: 0.0,
        acceleration: 0.0,
        length,
        width,
    }
}

fn ego() -> Agent {
    agent(0, AgentKind::ConnectedCar, 0.0, 0.0, 0.0)
}

fn rect(x0: f32, y0: f32, x1: f32, y1: f32, class: Option<ObjectClass>) -> Obstacle {
    Obstacle {
        outline: vec![(x0, y0), (x1, y0), (x1, y1), (x0, y1)],
        class,
    }
}

fn map(obstacles: Vec<Obstacle>) -> Map {
    Map {
        name: "hand".into(),
        obstacles,
        ..Map::default()
    }
}

/// Visibility of agent `id` from `ego` in a world of `agents` and `obstacles`; also checks the
/// indexed answer against the all-pairs reference.
fn seen(obstacles: Vec<Obstacle>, agents: &[Agent], ego: &Agent) -> Vec<Visibility> {
    let mut world = SensingWorld::new(&map(obstacles));
    world.update(agents);
    let cfg = CameraConfig::default();
    let fast = world.visibility(ego, &cfg);
    assert_eq!(fast, world.visibility_brute_force(ego, &cfg));
    fast
}

fn share_of(seen: &[Visibility], truth: Truth) -> f32 {
    seen.iter()
        .find(|v| v.truth == truth)
        .map_or(0.0, |v| v.visible_share)
}

#[test]
fn a_car_directly_behind_a_bus_is_hidden_and_the_bus_is_seen() {
    // Bus x 14..26; car x 32.73..37.27, |y| <= 0.88: every corner ray crosses the bus's front
    // edge x = 14 at |y| <= 0.88·14/32.73 = 0.38 < 1.275.
    let agents = [
        ego(),
        agent(1, AgentKind::Bus, 20.0, 0.0, 0.0),
        agent(2, AgentKind::Car, 35.0, 0.0, 0.0),
    ];
    let v = seen(vec![], &agents, &agents[0]);
    assert_eq!(share_of(&v, Truth::Agent(1)), 1.0);
    assert_eq!(share_of(&v, Truth::Agent(2)), 0.0);
    assert_eq!(v.len(), 1);
}

#[test]
fn offsetting_the_car_sideways_uncovers_one_corner_then_two() {
    // A corner (cx, cy) is hidden iff its ray meets the bus front edge: cy·14/cx <= 1.275.
    // Near-left corner (32.73, y0 + 0.88): hidden iff y0 <= 1.275·32.73/14 − 0.88 = 2.101.
    // Far-left corner (37.27, y0 + 0.88): hidden iff y0 <= 1.275·37.27/14 − 0.88 = 2.514.
    // Right corners (y0 − 0.88): hidden iff y0 <= 2.101 + 1.76 = 3.861 (near) / 4.274 (far).
    let cases = [(2.0, 0.0), (2.3, 0.25), (2.7, 0.5), (4.0, 0.75), (4.4, 1.0)];
    for (y0, share) in cases {
        let agents = [
            ego(),
            agent(1, AgentKind::Bus, 20.0, 0.0, 0.0),
            agent(2, AgentKind::Car, 35.0, y0, 0.0),
        ];
        let v = seen(vec![], &agents, &agents[0]);
        assert_eq!(share_of(&v, Truth::Agent(2)), share, "car offset {y0} m");
    }
}

#[test]
fn a_building_corner_hides_a_car_around_the_block() {
    // Block x 5..45, y 5..45. The car at (50, 30) on the cross street: corner rays have slopes
    // 0.545..0.657 and cross the block's south edge y = 5 at x = 7.6..9.2, inside 5..45.
    let block = rect(5.0, 5.0, 45.0, 45.0, None);
    let around = agent(1, AgentKind::Car, 50.0, 30.0, std::f32::consts::FRAC_PI_2);
    // The car at (50, 2) on our street: over x <= 45 its rays stay below y = 2.88·45/47.73 = 2.72 < 5.
    let ahead = agent(2, AgentKind::Car, 50.0, 2.0, 0.0);
    let agents = [ego(), around, ahead];
    let v = seen(vec![block.clone()], &agents, &agents[0]);
    assert_eq!(share_of(&v, Truth::Agent(1)), 0.0);
    assert_eq!(share_of(&v, Truth::Agent(2)), 1.0);
    // Without the building both are fully visible; the building itself is never reported.
    let v = seen(vec![], &agents, &agents[0]);
    assert_eq!(share_of(&v, Truth::Agent(1)), 1.0);
    let v = seen(vec![block], &agents[..1], &agents[0]);
    assert!(v.is_empty());
}

#[test]
fn objects_behind_or_beside_the_field_of_view() {
    // Behind (bearing 180°): nothing. Abeam at (0, 20), heading east: the two corners with
    // x = +2.27 have bearings below 90° (seen), the two with x = −2.27 above 90° (not seen).
    let agents = [
        ego(),
        agent(1, AgentKind::Car, -20.0, 0.0, 0.0),
        agent(2, AgentKind::Car, 0.0, 20.0, 0.0),
    ];
    let v = seen(vec![], &agents, &agents[0]);
    assert_eq!(share_of(&v, Truth::Agent(1)), 0.0);
    assert_eq!(share_of(&v, Truth::Agent(2)), 0.5);
    // Turn the ego to face west: now the first car is dead ahead, 20 m to its centre.
    let west = agent(0, AgentKind::ConnectedCar, 0.0, 0.0, std::f32::consts::PI);
    let agents = [west, agents[1], agents[2]];
    let v = seen(vec![], &agents, &west);
    assert_eq!(share_of(&v, Truth::Agent(1)), 1.0);
    assert!((v[0].distance_m - 20.0).abs() < 1e-4);
}

#[test]
fn range_cuts_corners_beyond_100_m() {
    // Car at x = 100.5: near corners at x = 98.23 (98.23 m away, seen), far ones at 102.77.
    let agents = [
        ego(),
        agent(1, AgentKind::Car, 100.5, 0.0, 0.0),
        agent(2, AgentKind::Car, 105.0, 30.0, 0.0),
    ];
    let v = seen(vec![], &agents, &agents[0]);
    assert_eq!(share_of(&v, Truth::Agent(1)), 0.5);
    assert_eq!(share_of(&v, Truth::Agent(2)), 0.0);
}

#[test]
fn street_furniture_is_detected_and_occludes_but_buildings_are_only_occluders() {
    // A 1 m × 1 m kiosk (furniture) at x 9.5..10.5, |y| <= 0.5: a car at (30, 0) behind it has
    // corners at |y| = 0.88, whose rays cross x = 9.5 at |y| <= 0.88·9.5/27.73 = 0.30 <= 0.5:
    // hidden. The house at x 20..30, y 10..20 is off every ray and never reported.
    let kiosk = rect(9.5, -0.5, 10.5, 0.5, Some(ObjectClass::StaticObstacle));
    let house = rect(20.0, 10.0, 30.0, 20.0, None);
    let agents = [ego(), agent(1, AgentKind::Car, 30.0, 0.0, 0.0)];
    let v = seen(vec![house, kiosk], &agents, &agents[0]);
    assert_eq!(v.len(), 1);
    assert_eq!(v[0].truth, Truth::Obstacle(1));
    assert_eq!(v[0].visible_share, 1.0);
    assert!((v[0].distance_m - 10.0).abs() < 1e-4);
}

#[test]
fn the_observer_itself_is_neither_target_nor_occluder() {
    // The ego's own outline contains the sensor; a car 10 m ahead must still be fully visible.
    let agents = [ego(), agent(1, AgentKind::Car, 10.0, 0.0, 0.0)];
    let v = seen(vec![], &agents, &agents[0]);
    assert_eq!(v.len(), 1);
    assert_eq!(share_of(&v, Truth::Agent(1)), 1.0);
}
