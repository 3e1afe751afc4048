//! The spatial-index visibility equals the all-pairs reference on random scenes.

use civs_firmware::messages::{ObjectClass, Pose};
use civs_sim::sensors::{Camera, CameraConfig, SensingWorld};
use civs_sim::world::{Agent, AgentKind, Map, Obstacle};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const KINDS: [AgentKind; 5] = [
    AgentKind::ConnectedCar,
    AgentKind::Car,
    AgentKind::Bus,
    AgentKind::Bicycle,
    AgentKind::Pedestrian,
];

fn random_scene(rng: &mut ChaCha8Rng) -> (Map, Vec<Agent>) {
    let side = 200.0;
    let mut obstacles = Vec::new();
    // Buildings: rotated rectangles 5..40 m; furniture: small squares and hexagons.
    for _ in 0..rng.gen_range(0..12) {
        let (cx, cy) = (rng.gen_range(0.0..side), rng.gen_range(0.0..side));
        let (hl, hw, a) = (
            rng.gen_range(2.5..20.0),
            rng.gen_range(2.5..20.0),
            rng.gen_range(0.0..std::f32::consts::PI),
        );
        let (s, c) = a.sin_cos();
        let outline = [(hl, hw), (-hl, hw), (-hl, -hw), (hl, -hw)]
            .iter()
            .map(|&(u, v)| (cx + c * u - s * v, cy + s * u + c * v))
            .collect::<Vec<_>>();
        // Every other building clockwise: the orientation must not matter.
        let mut outline = outline;
        if obstacles.len() % 2 == 1 {
            outline.reverse();
        }
        obstacles.push(Obstacle {
            outline,
            class: None,
        });
    }
    for _ in 0..rng.gen_range(0..40) {
        let (cx, cy, r) = (
            rng.gen_range(0.0..side),
            rng.gen_range(0.0..side),
            rng.gen_range(0.1..1.5f32),
        );
        let n = if rng.gen_bool(0.5) { 4 } else { 6 };
        let outline = (0..n)
            .map(|k| {
                let t = k as f32 * std::f32::consts::TAU / n as f32;
                (cx + r * t.cos(), cy + r * t.sin())
            })
            .collect();
        obstacles.push(Obstacle {
            outline,
            class: Some(ObjectClass::StaticObstacle),
        });
    }
    let agents = (0..rng.gen_range(1..120))
        .map(|id| {
            let kind = KINDS[rng.gen_range(0..KINDS.len())];
            let (length, width) = match kind {
                AgentKind::Bus => (12.0, 2.55),
                AgentKind::Bicycle => (1.8, 0.6),
                AgentKind::Pedestrian => (0.5, 0.5),
                _ => (4.54, 1.76),
            };
            let pose = Pose {
                x: rng.gen_range(0.0..side),
                y: rng.gen_range(0.0..side),
                heading: rng.gen_range(-3.2..3.2),
            };
            Agent {
                id: 1000 + id,
                kind,
                pose,
                speed: rng.gen_range(0.0..15.0),
                acceleration: 0.0,
                length,
                width,
            }
        })
        .collect();
    (
        Map {
            name: "random".into(),
            obstacles,
            ..Map::default()
        },
        agents,
    )
}

#[test]
fn indexed_visibility_equals_all_pairs_on_300_random_scenes() {
    let mut rng = ChaCha8Rng::seed_from_u64(2020);
    let mut compared = 0;
    for scene in 0..300 {
        let (map, agents) = random_scene(&mut rng);
        let mut world = SensingWorld::new(&map);
        world.update(&agents);
        let mut cfg = CameraConfig::default();
        if scene % 3 == 1 {
            // An odd rig: one narrow long camera looking back-left, one wide short one ahead.
            cfg.cameras = vec![
                Camera {
                    yaw_deg: 150.0,
                    fov_deg: 20.0,
                    range_m: 140.0,
                },
                Camera {
                    yaw_deg: 0.0,
                    fov_deg: 200.0,
                    range_m: 40.0,
                },
            ];
        }
        for ego in agents
            .iter()
            .filter(|a| a.kind == AgentKind::ConnectedCar)
            .take(5)
        {
            let fast = world.visibility(ego, &cfg);
            let slow = world.visibility_brute_force(ego, &cfg);
            assert_eq!(fast, slow, "scene {scene}, ego {}", ego.id);
            compared += slow.len();
        }
    }
    // The scenes are not trivial: many objects were seen in total.
    assert!(compared > 2_000, "only {compared} visible objects compared");
}

#[test]
fn indexed_visibility_equals_all_pairs_with_a_road_user_far_astray() {
    // One agent a thousand kilometres away: the agents no longer fit on the obstacles' grid
    // cells, and the index falls back to a grid of its own.
    let mut rng = ChaCha8Rng::seed_from_u64(77);
    let mut compared = 0;
    for scene in 0..40 {
        let (map, mut agents) = random_scene(&mut rng);
        let mut stray = agents[0];
        stray.id = 999;
        stray.pose.x = 1.0e6;
        agents.push(stray);
        let mut world = SensingWorld::new(&map);
        world.update(&agents);
        let cfg = CameraConfig::default();
        for ego in agents
            .iter()
            .filter(|a| a.kind == AgentKind::ConnectedCar)
            .take(5)
        {
            let fast = world.visibility(ego, &cfg);
            assert_eq!(
                fast,
                world.visibility_brute_force(ego, &cfg),
                "scene {scene}"
            );
            compared += fast.len();
        }
    }
    assert!(compared > 100, "only {compared} visible objects compared");
}

#[test]
fn a_standing_observer_reuses_its_static_view_and_still_equals_all_pairs() {
    // Observers at rest (speed 0) in scenes where every other road user moves 1 m each tick:
    // from the second tick on, their building horizon and static occluders come from the
    // store, and what they see must still be what the all-pairs test sees.
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let (mut compared, mut observers, mut reuses) = (0, 0u64, 0);
    for scene in 0..40 {
        let (map, mut agents) = random_scene(&mut rng);
        let standing: Vec<u32> = agents
            .iter()
            .filter(|a| a.kind == AgentKind::ConnectedCar)
            .take(4)
            .map(|a| a.id)
            .collect();
        for a in agents.iter_mut().filter(|a| standing.contains(&a.id)) {
            a.speed = 0.0;
        }
        let mut world = SensingWorld::new(&map);
        let cfg = CameraConfig::default();
        for tick in 0..4 {
            world.update(&agents);
            for ego in agents.iter().filter(|a| standing.contains(&a.id)) {
                let fast = world.visibility(ego, &cfg);
                assert_eq!(
                    fast,
                    world.visibility_brute_force(ego, &cfg),
                    "scene {scene}, tick {tick}, ego {}",
                    ego.id
                );
                compared += fast.len();
                observers += 1;
            }
            for a in agents.iter_mut().filter(|a| !standing.contains(&a.id)) {
                let (s, c) = a.pose.heading.sin_cos();
                a.pose.x += c;
                a.pose.y += s;
            }
        }
        // Another rig at the same pose is not the stored view: computed afresh, and right.
        let before = world.reused_static_views();
        let mut narrow = cfg.clone();
        narrow.cameras.truncate(1);
        for ego in agents.iter().filter(|a| standing.contains(&a.id)) {
            let fast = world.visibility(ego, &narrow);
            assert_eq!(fast, world.visibility_brute_force(ego, &narrow));
        }
        assert_eq!(world.reused_static_views(), before, "scene {scene}");
        reuses += before;
    }
    // Every view after an observer's first was a reuse (4 ticks: 1 computed, 3 reused).
    assert_eq!(reuses, observers * 3 / 4);
    assert!(compared > 500, "only {compared} visible objects compared");
}
