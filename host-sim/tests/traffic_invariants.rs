//! Traffic invariants at the paper's highest density: no two outlines overlap and vehicles keep
//! moving (junction control is tested in `traffic_junctions.rs`).
//!
//! Thresholds, with what the model does in brackets (town02: seed 1 over the paper's 160 s
//! scenario; town01: seed 2 over 60 s):
//! - no road vehicle may stand still for 60 s or more [26 to 38 s]: a traffic-light cycle is
//!   34 s, so a vehicle waiting that long is stuck, not queued; a gridlock stands for ever;
//! - mean speed of the road vehicles over the last 10 s: town02 > 0.4 m/s [0.82], town01 >
//!   0.8 m/s [1.6]. 200 connected cars + 20 others take about 1 600 m of town02's 2 090 m of
//!   queueing lane length (cars 4.54 m + 2.5 m standstill gap), three quarters of jam density,
//!   so the flow is slow; a gridlocked network's mean speed falls to 0 within a minute.

use std::f32::consts::FRAC_PI_2;

use civs_sim::map::builtin;
use civs_sim::traffic::{BuiltinTraffic, TrafficConfig};
use civs_sim::world::{Agent, AgentKind, TrafficSource};

/// Corners of an agent's outline.
fn corners(a: &Agent) -> [(f32, f32); 4] {
    let (s, c) = a.pose.heading.sin_cos();
    let (l, w) = (a.length * 0.5, a.width * 0.5);
    let p = |u: f32, v: f32| (a.pose.x + c * u - s * v, a.pose.y + s * u + c * v);
    [p(l, w), p(-l, w), p(-l, -w), p(l, -w)]
}

/// Separating-axis test of two oriented rectangles; a shared edge does not count.
fn overlap(a: &Agent, b: &Agent) -> bool {
    let reach = a.length.hypot(a.width) * 0.5 + b.length.hypot(b.width) * 0.5;
    if (a.pose.x - b.pose.x).hypot(a.pose.y - b.pose.y) > reach {
        return false;
    }
    let (ca, cb) = (corners(a), corners(b));
    for h in [
        a.pose.heading,
        a.pose.heading + FRAC_PI_2,
        b.pose.heading,
        b.pose.heading + FRAC_PI_2,
    ] {
        let axis = (h.cos(), h.sin());
        let span = |pts: &[(f32, f32); 4]| {
            pts.iter().fold((f32::MAX, f32::MIN), |(lo, hi), p| {
                let d = p.0 * axis.0 + p.1 * axis.1;
                (lo.min(d), hi.max(d))
            })
        };
        let ((alo, ahi), (blo, bhi)) = (span(&ca), span(&cb));
        if ahi <= blo + 1e-3 || bhi <= alo + 1e-3 {
            return false;
        }
    }
    true
}

#[test]
fn overlap_test_itself_works() {
    let car = |x: f32, y: f32, heading: f32| Agent {
        id: 0,
        kind: AgentKind::Car,
        pose: civs_firmware::messages::Pose { x, y, heading },
        speed: 0.0,
        acceleration: 0.0,
        length: 4.0,
        width: 2.0,
    };
    // Bumper to bumper 0.1 m apart: no overlap; 0.1 m into each other: overlap.
    assert!(!overlap(&car(0.0, 0.0, 0.0), &car(4.1, 0.0, 0.0)));
    assert!(overlap(&car(0.0, 0.0, 0.0), &car(3.9, 0.0, 0.0)));
    // Side by side 2.1 m apart: none; crossing at right angles at 2.5 m: overlap (2 + 1 > 2.5).
    assert!(!overlap(&car(0.0, 0.0, 0.0), &car(0.0, 2.1, 0.0)));
    assert!(overlap(&car(0.0, 0.0, 0.0), &car(2.5, 0.0, FRAC_PI_2)));
    // Rotated 45° at 3.2 m: its nearest corner is at 3.2 − (2 + 1)·0.707 = 1.08 m < 2: overlap;
    // at 4.3 m it is at 2.18 m > 2: none.
    assert!(overlap(&car(0.0, 0.0, 0.0), &car(3.2, 0.0, 0.785)));
    assert!(!overlap(&car(0.0, 0.0, 0.0), &car(4.3, 0.0, 0.785)));
}

struct Outcome {
    road_vehicles: usize,
    mean_speed_last_10s: f32,
    longest_stand_s: f32,
}

fn run(map_name: &str, connected: usize, seconds: f32, seed: u64) -> Outcome {
    let map = builtin(map_name).unwrap();
    let cfg = TrafficConfig {
        connected,
        ..TrafficConfig::default()
    };
    let mut traffic = BuiltinTraffic::new(&map, &cfg, seed).unwrap();
    let dt = 0.1;
    let ticks = (seconds / dt).round() as usize;
    let mut standing: Vec<f32> = Vec::new();
    let mut longest = 0.0f32;
    let (mut speed_sum, mut speed_n) = (0.0f64, 0usize);
    let mut road_vehicles = 0;
    for tick in 0..ticks {
        let agents = traffic.step(dt).unwrap().to_vec();
        standing.resize(agents.len(), 0.0);
        for (k, a) in agents.iter().enumerate() {
            for b in &agents[k + 1..] {
                assert!(
                    !overlap(a, b),
                    "{map_name}: agents {} ({:?}) and {} ({:?}) overlap at t = {:.1} s: {:?} / {:?}",
                    a.id,
                    a.kind,
                    b.id,
                    b.kind,
                    (tick + 1) as f32 * dt,
                    a.pose,
                    b.pose
                );
            }
        }
        let road: Vec<&Agent> = agents
            .iter()
            .filter(|a| a.kind != AgentKind::Pedestrian)
            .collect();
        road_vehicles = road.len();
        for a in &road {
            let st = &mut standing[a.id as usize];
            *st = if a.speed < 0.1 { *st + dt } else { 0.0 };
            longest = longest.max(*st);
        }
        if tick >= ticks - 100 {
            speed_sum += road.iter().map(|a| a.speed as f64).sum::<f64>();
            speed_n += road.len();
        }
    }
    Outcome {
        road_vehicles,
        mean_speed_last_10s: (speed_sum / speed_n as f64) as f32,
        longest_stand_s: longest,
    }
}

/// Traffic keeps moving: the mean speed over the last 10 s is above `min_mean_mps`, and no
/// vehicle stood still for 60 s or more.
fn assert_moving(o: &Outcome, min_mean_mps: f32) {
    eprintln!(
        "mean speed {:.2} m/s, longest stand {:.1} s",
        o.mean_speed_last_10s, o.longest_stand_s
    );
    assert!(
        o.mean_speed_last_10s > min_mean_mps,
        "mean speed {:.2} m/s",
        o.mean_speed_last_10s
    );
    assert!(
        o.longest_stand_s < 60.0,
        "a vehicle stood {:.1} s",
        o.longest_stand_s
    );
}

#[test]
fn town02_200_connected_no_overlap_and_moving() {
    let o = run("town02", 200, 160.0, 1);
    // 200 connected + 4 buses + 6 trucks + 10 bicycles (default shares 0.02, 0.03, 0.05).
    assert_eq!(o.road_vehicles, 220);
    assert_moving(&o, 0.4);
}

#[test]
fn town01_200_connected_no_overlap_and_moving() {
    let o = run("town01", 200, 60.0, 2);
    assert_eq!(o.road_vehicles, 220);
    assert_moving(&o, 0.8);
}

#[test]
fn town01_50_connected_flows_faster_than_at_200() {
    // Lighter traffic on town01's 4 400 m of lanes; the model does about 3.5 m/s. Road
    // vehicles: 50 + round(1.0) buses + round(1.5) = 2 trucks + round(2.5) = 3 bicycles = 56.
    let o = run("town01", 50, 60.0, 3);
    assert_eq!(o.road_vehicles, 56);
    assert_moving(&o, 2.0);
}
