//! Sensing on the built-in `town02`: the indexed answer equals the all-pairs reference for real
//! street scenes, and the buildings really occlude.

use civs_firmware::messages::Pose;
use civs_sim::sensors::{CameraConfig, SensingWorld};
use civs_sim::world::{Agent, AgentKind, Map};

/// One car every `spacing` metres along every lane, heading along it.
fn cars_on_lanes(map: &Map, spacing: f32) -> Vec<Agent> {
    let mut out = Vec::new();
    for lane in &map.lanes {
        let mut next = spacing * 0.5;
        let mut walked = 0.0;
        for w in lane.shape.windows(2) {
            let (dx, dy) = (w[1].0 - w[0].0, w[1].1 - w[0].1);
            let len = (dx * dx + dy * dy).sqrt();
            while next < walked + len {
                let t = (next - walked) / len;
                let kind = if out.len() % 5 == 4 {
                    AgentKind::Bus
                } else {
                    AgentKind::ConnectedCar
                };
                let (length, width) = if kind == AgentKind::Bus {
                    (12.0, 2.55)
                } else {
                    (4.54, 1.76)
                };
                let pose = Pose {
                    x: w[0].0 + t * dx,
                    y: w[0].1 + t * dy,
                    heading: dy.atan2(dx),
                };
                out.push(Agent {
                    id: out.len() as u32,
                    kind,
                    pose,
                    speed: 5.0,
                    acceleration: 0.0,
                    length,
                    width,
                });
                next += spacing;
            }
            walked += len;
        }
    }
    out
}

#[test]
fn town02_indexed_visibility_equals_all_pairs_and_buildings_hide_most_of_the_town() {
    let map = civs_sim::map::builtin("town02").unwrap();
    let agents = cars_on_lanes(&map, 12.0);
    assert!(agents.len() > 100, "{} agents", agents.len());
    let cfg = CameraConfig::default();
    let mut world = SensingWorld::new(&map);
    world.update(&agents);
    let mut open = SensingWorld::new(&Map {
        obstacles: Vec::new(),
        ..map.clone()
    });
    open.update(&agents);
    let (mut with_buildings, mut without) = (0, 0);
    for ego in agents
        .iter()
        .filter(|a| a.kind == AgentKind::ConnectedCar)
        .step_by(3)
    {
        let fast = world.visibility(ego, &cfg);
        assert_eq!(
            fast,
            world.visibility_brute_force(ego, &cfg),
            "ego {}",
            ego.id
        );
        with_buildings += fast
            .iter()
            .filter(|v| matches!(v.truth, civs_sim::sensors::Truth::Agent(_)))
            .count();
        let bare = open.visibility(ego, &cfg);
        assert_eq!(
            bare,
            open.visibility_brute_force(ego, &cfg),
            "ego {} without obstacles",
            ego.id
        );
        without += bare.len();
    }
    // Blocks full of buildings: far fewer road users visible than on an empty plane.
    assert!(
        with_buildings * 2 < without,
        "{with_buildings} visible with buildings, {without} without"
    );
}
