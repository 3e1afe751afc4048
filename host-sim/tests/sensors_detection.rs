//! Detection probability, noise and reports of the camera model, checked against hand values.

use civs_firmware::messages::{ObjectClass, Pose};
use civs_sim::sensors::{sensing_rng, CameraConfig, SensingWorld, Truth};
use civs_sim::world::{Agent, AgentKind, Map, Obstacle};
use rayon::prelude::*;
use std::f32::consts::{FRAC_PI_2, PI};

fn car(id: u32, kind: AgentKind, x: f32, y: f32, heading: f32, speed: f32) -> Agent {
    Agent {
        id,
        kind,
        pose: Pose { x, y, heading },
        speed,
        acceleration: 0.0,
        length: 4.54,
        width: 1.76,
    }
}

fn world(obstacles: Vec<Obstacle>, agents: &[Agent]) -> SensingWorld {
    let mut w = SensingWorld::new(&Map {
        name: "hand".into(),
        obstacles,
        ..Map::default()
    });
    w.update(agents);
    w
}

/// Detections of `truth` by `ego` over `n` independent ticks: (count, reports).
fn detections(
    w: &SensingWorld,
    ego: &Agent,
    truth: Truth,
    n: u32,
) -> Vec<civs_sim::sensors::Detection> {
    let cfg = CameraConfig::default();
    (0..n)
        .flat_map(|tick| w.sense(ego, &cfg, &mut sensing_rng(9, tick, ego.id)))
        .filter(|d| d.truth == truth)
        .collect()
}

#[test]
fn a_fully_visible_car_at_20_m_is_detected_with_the_formula_probability() {
    // p = 0.99 · (1 − 20/100)^0.2 · 1^0.5 = 0.99 · 0.95635 = 0.94678.
    let agents = [
        car(0, AgentKind::ConnectedCar, 0.0, 0.0, 0.0, 0.0),
        car(1, AgentKind::Car, 20.0, 0.0, 0.0, 5.0),
    ];
    let w = world(vec![], &agents);
    let n = 4000;
    let found = detections(&w, &agents[0], Truth::Agent(1), n);
    assert!((found[0].probability - 0.946_78).abs() < 1e-4);
    assert_eq!(found[0].object.confidence, 95);
    // Binomial(4000, 0.94678): mean 3787.1, σ = 14.2; 5 σ = 71.
    assert!(
        (found.len() as f32 - 3787.1).abs() < 71.0,
        "{} detections",
        found.len()
    );
}

#[test]
fn at_75_m_and_behind_a_partial_occluder_the_probability_drops_as_the_formula_says() {
    // 75 m: 0.99 · 0.25^0.2 = 0.75028. Binomial(4000, 0.75028): mean 3001.1, σ = 27.4.
    let agents = [
        car(0, AgentKind::ConnectedCar, 0.0, 0.0, 0.0, 0.0),
        car(1, AgentKind::Car, 75.0, 0.0, 0.0, 0.0),
    ];
    let w = world(vec![], &agents);
    let found = detections(&w, &agents[0], Truth::Agent(1), 4000);
    assert!((found[0].probability - 0.750_28).abs() < 1e-4);
    assert!(
        (found.len() as f32 - 3001.1).abs() < 137.0,
        "{} detections",
        found.len()
    );
    // Behind a bus with only the near-left corner uncovered (see sensors_occlusion.rs: car at
    // (35, 2.3)): share 0.25, distance sqrt(35² + 2.3²) = 35.075 m,
    // p = 0.99 · (1 − 0.35075)^0.2 · 0.25^0.5 = 0.99 · 0.91725 · 0.5 = 0.45404.
    let bus = Agent {
        length: 12.0,
        width: 2.55,
        ..car(2, AgentKind::Bus, 20.0, 0.0, 0.0, 0.0)
    };
    let agents = [agents[0], car(1, AgentKind::Car, 35.0, 2.3, 0.0, 0.0), bus];
    let w = world(vec![], &agents);
    let found = detections(&w, &agents[0], Truth::Agent(1), 1);
    let p = w
        .visibility(&agents[0], &CameraConfig::default())
        .iter()
        .find(|v| v.truth == Truth::Agent(1))
        .map(|v| {
            CameraConfig::default()
                .detection
                .probability(v.distance_m, v.visible_share)
        })
        .unwrap();
    assert!((p - 0.454_04).abs() < 1e-4, "p = {p}");
    assert!(found
        .iter()
        .all(|d| (d.probability - 0.454_04).abs() < 1e-4 && d.visible_share == 0.25));
}

#[test]
fn reports_are_in_the_observer_frame_with_distance_scaled_noise() {
    // Ego at (10, 10) facing north; car at (10, 30) facing west at 8 m/s: 20 m ahead, 0 left,
    // relative heading π − π/2 = π/2. Position σ at 20 m: 0.1 + 0.01·20 = 0.3 m.
    let ego = car(0, AgentKind::ConnectedCar, 10.0, 10.0, FRAC_PI_2, 0.0);
    let agents = [ego, car(41, AgentKind::Car, 10.0, 30.0, PI, 8.0)];
    let w = world(vec![], &agents);
    let found = detections(&w, &ego, Truth::Agent(41), 3000);
    let n = found.len() as f32;
    let mean =
        |f: &dyn Fn(&civs_sim::sensors::Detection) -> f32| found.iter().map(f).sum::<f32>() / n;
    let (ahead, left) = (mean(&|d| d.object.ahead), mean(&|d| d.object.left));
    let sd_ahead = (mean(&|d| (d.object.ahead - ahead).powi(2))).sqrt();
    // Mean within 5 standard errors (0.3/sqrt(2800) = 0.006) plus micromath's sin/cos error.
    assert!((ahead - 20.0).abs() < 0.04, "ahead {ahead}");
    assert!(left.abs() < 0.04, "left {left}");
    assert!((sd_ahead - 0.3).abs() < 0.03, "σ ahead {sd_ahead}");
    assert!((mean(&|d| d.object.heading) - FRAC_PI_2).abs() < 0.01);
    assert!((mean(&|d| d.object.speed) - 8.0).abs() < 0.02);
    let first = found[0].object;
    assert_eq!(
        (first.class, first.length, first.width, first.id),
        (ObjectClass::Car, 4.54, 1.76, 41)
    );
}

#[test]
fn track_ids_are_stable_per_object_across_observers_and_ticks() {
    let pole = Obstacle {
        outline: vec![(20.0, -0.2), (20.4, -0.2), (20.4, 0.2), (20.0, 0.2)],
        class: Some(ObjectClass::StaticObstacle),
    };
    let a = car(0, AgentKind::ConnectedCar, 0.0, 3.0, 0.0, 0.0);
    let b = car(1, AgentKind::ConnectedCar, 0.0, -3.0, 0.0, 0.0);
    let agents = [a, b, car(70_000, AgentKind::Car, 40.0, 0.0, 0.0, 0.0)];
    let w = world(vec![pole], &agents);
    let cfg = CameraConfig::default();
    for tick in 0..5 {
        for ego in [&a, &b] {
            for d in w.sense(ego, &cfg, &mut sensing_rng(1, tick, ego.id)) {
                let expected = match d.truth {
                    Truth::Agent(70_000) => (70_000u32 & 0x7fff) as u16, // 4464
                    Truth::Obstacle(0) => 0x8000,
                    // Side by side, each sees the other's front corners (bearing < 90°).
                    Truth::Agent(id @ (0 | 1)) => id as u16,
                    other => panic!("unexpected {other:?}"),
                };
                assert_eq!(d.object.id, expected);
            }
        }
    }
    let pole_seen = w
        .sense(&a, &cfg, &mut sensing_rng(1, 0, 0))
        .iter()
        .any(|d| d.object.class == ObjectClass::StaticObstacle);
    assert!(pole_seen);
}

#[test]
fn parallel_sensing_equals_sequential_and_depends_on_the_seed() {
    let agents: Vec<Agent> = (0..60)
        .map(|i| {
            car(
                i,
                AgentKind::ConnectedCar,
                (i % 10) as f32 * 15.0,
                (i / 10) as f32 * 12.0,
                i as f32 * 0.7,
                3.0,
            )
        })
        .collect();
    let w = world(vec![], &agents);
    let cfg = CameraConfig::default();
    let run = |seed: u64| -> Vec<_> {
        agents
            .iter()
            .map(|e| w.sense(e, &cfg, &mut sensing_rng(seed, 3, e.id)))
            .collect()
    };
    let parallel: Vec<_> = agents
        .par_iter()
        .rev()
        .map(|e| w.sense(e, &cfg, &mut sensing_rng(1, 3, e.id)))
        .collect();
    let mut parallel = parallel;
    parallel.reverse();
    let sequential = run(1);
    assert_eq!(sequential, parallel);
    assert!(sequential.iter().map(Vec::len).sum::<usize>() > 100);
    assert_ne!(sequential, run(2));
}
