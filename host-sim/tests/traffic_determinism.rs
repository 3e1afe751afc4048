//! The built-in traffic is a function of (map, configuration, seed); ids are stable and
//! connected cars are 0..N; the configuration reads from TOML with defaults and names bad keys.

use civs_sim::map::builtin;
use civs_sim::traffic::{BuiltinTraffic, BuiltinTrafficError, TrafficConfig};
use civs_sim::world::{Agent, AgentKind, TrafficSource};

fn run(seed: u64, ticks: usize) -> Vec<Vec<Agent>> {
    let map = builtin("town02").unwrap();
    let cfg = TrafficConfig {
        connected: 100,
        ..TrafficConfig::default()
    };
    let mut t = BuiltinTraffic::new(&map, &cfg, seed).unwrap();
    (0..ticks).map(|_| t.step(0.1).unwrap().to_vec()).collect()
}

#[test]
fn same_seed_same_agents_different_seed_different() {
    let a = run(7, 300);
    let b = run(7, 300);
    assert_eq!(a, b, "same seed must give bit-identical agents");
    let c = run(8, 300);
    assert_ne!(
        a[0], c[0],
        "another seed must place the vehicles differently"
    );
    assert_ne!(a[299], c[299]);
}

#[test]
fn ids_are_stable_and_connected_cars_come_first() {
    let ticks = run(3, 50);
    // 100 connected + round(2) buses + 3 trucks + 5 bicycles + 25 pedestrians = 135 agents.
    for agents in &ticks {
        assert_eq!(agents.len(), 135);
        for (k, a) in agents.iter().enumerate() {
            assert_eq!(a.id as usize, k);
            let expected = match k {
                0..=99 => AgentKind::ConnectedCar,
                100..=101 => AgentKind::Bus,
                102..=104 => AgentKind::Truck,
                105..=109 => AgentKind::Bicycle,
                _ => AgentKind::Pedestrian,
            };
            assert_eq!(a.kind, expected, "agent {k}");
        }
        assert!(agents[..100]
            .iter()
            .all(|a| a.length == 4.54 && a.width == 1.76));
        assert!(agents[100..102]
            .iter()
            .all(|a| a.length == 12.0 && a.width == 2.5));
        assert!(agents[110..]
            .iter()
            .all(|a| a.speed == 1.3 && a.length == 0.5));
    }
}

#[test]
fn poses_move_smoothly() {
    // No outline jumps: between ticks of 0.1 s no road vehicle moves more than 8.3 m/s × 0.1 s
    // (plus rounding) or turns more than 0.35 rad (a 4 m/s turn on an 8 m radius turns 0.05
    // rad per tick; the axle chord model adds little).
    let ticks = run(5, 600);
    for w in ticks.windows(2) {
        for (a, b) in w[0].iter().zip(&w[1]) {
            let d = (a.pose.x - b.pose.x).hypot(a.pose.y - b.pose.y);
            assert!(d <= 0.84 + 1e-3, "agent {} jumped {d} m", a.id);
            if a.kind != AgentKind::Pedestrian {
                let turn = (b.pose.heading - a.pose.heading + std::f32::consts::PI)
                    .rem_euclid(std::f32::consts::TAU)
                    - std::f32::consts::PI;
                assert!(
                    turn.abs() < 0.35,
                    "agent {} turned {turn} rad in a tick",
                    a.id
                );
            }
        }
    }
}

#[test]
fn too_many_vehicles_is_a_clear_error() {
    let map = builtin("town02").unwrap();
    let cfg = TrafficConfig {
        connected: 400,
        ..TrafficConfig::default()
    };
    match BuiltinTraffic::try_new(&map, &cfg, 1) {
        Err(BuiltinTrafficError::TooManyVehicles {
            requested,
            placed,
            car_capacity,
            ..
        }) => {
            // 400 + 8 buses + 12 trucks + 20 bicycles.
            assert_eq!(requested, 440);
            assert!(placed < requested);
            // 48 lanes × 43.5 m of queueing length / 7.04 m per car ≈ 6 cars per lane = 288.
            assert_eq!(car_capacity, 288);
        }
        Err(e) => panic!("unexpected error {e}"),
        Ok(_) => panic!("440 road vehicles cannot fit on town02"),
    }
    let err = BuiltinTraffic::new(&map, &cfg, 1).err().unwrap();
    assert!(
        err.to_string().contains("440 road vehicles requested"),
        "{err}"
    );
}

#[test]
fn config_reads_from_toml_with_defaults_and_rejects_unknown_keys() {
    let cfg: TrafficConfig =
        toml::from_str("connected = 150\nbus_share = 0.1\n[idm]\nmin_gap_m = 2.5\n").unwrap();
    assert_eq!(cfg.connected, 150);
    assert_eq!(cfg.bus_share, 0.1);
    assert_eq!(cfg.idm.min_gap_m, 2.5);
    assert_eq!(cfg.idm.time_headway_s, 1.5);
    assert_eq!(cfg.truck_share, TrafficConfig::default().truck_share);
    let err = toml::from_str::<TrafficConfig>("conected = 3\n")
        .unwrap_err()
        .to_string();
    assert!(err.contains("conected"), "{err}");
    let bad = TrafficConfig {
        bus_share: -1.0,
        ..TrafficConfig::default()
    };
    let map = builtin("town02").unwrap();
    let e = BuiltinTraffic::try_new(&map, &bad, 1).err().unwrap();
    assert_eq!(
        e,
        BuiltinTrafficError::InvalidConfig {
            key: "bus_share",
            value: -1.0,
            allowed: "a finite number ≥ 0",
        }
    );
    assert_eq!(
        e.to_string(),
        "traffic_model.bus_share = -1 is out of range: allowed a finite number ≥ 0"
    );
}
