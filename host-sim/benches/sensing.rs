//! Speed of the roof cameras and the channel on the built-in `town02` with 200 connected
//! vehicles (plus 60 road users that are not connected), one simulation tick per iteration.
//!
//! Run: `cargo bench -p civs-sim --bench sensing`. For 50× real time the whole tick (traffic,
//! sensing, channel, protocols) must take under 2 ms.

use civs_firmware::messages::Pose;
use civs_sim::channel::{Channel, ChannelConfig, MessageKind, Station, TickOutcome, Transmission};
use civs_sim::sensors::{sensing_rng, CameraConfig, SensingWorld};
use civs_sim::world::{Agent, AgentKind, Map};
use criterion::{criterion_group, criterion_main, Criterion};
use rayon::prelude::*;

const CONNECTED: usize = 200;
const OTHERS: usize = 60;

/// `n` road users spread evenly over the map's lanes (every `total length / n` metres).
fn agents_on_lanes(map: &Map, n: usize) -> Vec<Agent> {
    let total: f32 = map
        .lanes
        .iter()
        .flat_map(|l| l.shape.windows(2))
        .map(|w| ((w[1].0 - w[0].0).powi(2) + (w[1].1 - w[0].1).powi(2)).sqrt())
        .sum();
    let spacing = total / n as f32;
    let mut out = Vec::with_capacity(n);
    let mut next = spacing * 0.5;
    let mut walked = 0.0;
    for lane in &map.lanes {
        for w in lane.shape.windows(2) {
            let (dx, dy) = (w[1].0 - w[0].0, w[1].1 - w[0].1);
            let len = (dx * dx + dy * dy).sqrt();
            while next < walked + len && out.len() < n {
                let t = (next - walked) / len;
                let i = out.len();
                // 3 of every 13 positions (60 of 260) are road users that are not connected.
                let others = [
                    AgentKind::Car,
                    AgentKind::Bus,
                    AgentKind::Truck,
                    AgentKind::Bicycle,
                    AgentKind::Pedestrian,
                ];
                let kind = if i % 13 < 3 {
                    others[(i / 13 + i % 13) % others.len()]
                } else {
                    AgentKind::ConnectedCar
                };
                let (length, width) = match kind {
                    AgentKind::Bus => (12.0, 2.55),
                    AgentKind::Truck => (8.0, 2.5),
                    AgentKind::Bicycle => (1.8, 0.6),
                    AgentKind::Pedestrian => (0.5, 0.5),
                    _ => (4.54, 1.76),
                };
                let pose = Pose {
                    x: w[0].0 + t * dx,
                    y: w[0].1 + t * dy,
                    heading: dy.atan2(dx),
                };
                out.push(Agent {
                    id: i as u32,
                    kind,
                    pose,
                    speed: 8.0,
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

fn bench(c: &mut Criterion) {
    let map = civs_sim::map::builtin("town02").expect("town02 is built in");
    let agents = agents_on_lanes(&map, CONNECTED + OTHERS);
    let cfg = CameraConfig::default();
    let mut world = SensingWorld::new(&map);
    world.update(&agents);
    let observers: Vec<&Agent> = agents
        .iter()
        .filter(|a| a.kind == AgentKind::ConnectedCar)
        .collect();
    let seen: usize = observers
        .iter()
        .map(|e| world.visibility(e, &cfg).len())
        .sum();
    eprintln!(
        "town02: {} obstacles, {} agents, {:.1} objects visible per observer",
        map.obstacles.len(),
        agents.len(),
        seen as f32 / observers.len() as f32
    );

    let mut group = c.benchmark_group("town02_200_connected_one_tick");
    group.bench_function("update_agent_index", |b| b.iter(|| world.update(&agents)));
    group.bench_function("sense_all_observers_sequential", |b| {
        b.iter(|| {
            observers
                .iter()
                .map(|e| world.sense(e, &cfg, &mut sensing_rng(1, 0, e.id)).len())
                .sum::<usize>()
        })
    });
    group.bench_function("sense_all_observers_rayon", |b| {
        b.iter(|| {
            observers
                .par_iter()
                .map(|e| world.sense(e, &cfg, &mut sensing_rng(1, 0, e.id)).len())
                .sum::<usize>()
        })
    });

    let stations: Vec<Station> = observers
        .iter()
        .map(|a| Station {
            id: a.id,
            position: (a.pose.x, a.pose.y),
        })
        .collect();
    let transmissions: Vec<Transmission> = stations
        .iter()
        .flat_map(|s| {
            [
                Transmission {
                    sender: s.id,
                    position: s.position,
                    kind: MessageKind::Bsm,
                    bits: 2400,
                },
                Transmission {
                    sender: s.id,
                    position: s.position,
                    kind: MessageKind::Cpm,
                    bits: 8 * (121 + 35 * 10),
                },
            ]
        })
        .collect();
    let channel = Channel::new(ChannelConfig::default(), 1).expect("default channel is valid");
    let mut outcome = TickOutcome::default();
    group.bench_function("channel_400_transmissions_reused_outcome", |b| {
        b.iter(|| {
            channel.tick_into(0, &transmissions, &stations, &mut outcome);
            outcome.deliveries.len()
        })
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
