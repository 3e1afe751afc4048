//! The CPMs an OBU is handed at tick t are exactly CPMs sent at t − 1 by other stations, also when
//! the stations of the two ticks differ: a vehicle leaves, and a newcomer arrives first in the
//! traffic's list, so every station's index changes between the ticks.
//!
//! Every CPM here carries its sender and tick in its `speed` field (`1000 · id + tick`), so a
//! CPM resolved against the wrong tick's stations shows up as a mismatch.

use std::sync::{Arc, Mutex};

use civs_firmware::messages::{Cpm, ObjectList};
use civs_sim::config::RunConfig;
use civs_sim::protocols::{ObuView, Protocol};
use civs_sim::sim::{ProtocolFactory, Simulation};
use civs_sim::world::{Agent, AgentKind, Map, TrafficError, TrafficSource};

mod common;

fn car(id: u32, x: f32) -> Agent {
    common::agent(id, AgentKind::ConnectedCar, x)
}

/// Ticks 0–2: cars 1, 2, 3. From tick 3: car 3 has left and car 4 comes first in the list.
struct Reordering {
    tick: u32,
    agents: Vec<Agent>,
}

impl TrafficSource for Reordering {
    fn step(&mut self, _dt_s: f32) -> Result<&[Agent], TrafficError> {
        self.agents = if self.tick < 3 {
            vec![car(1, 0.0), car(2, 20.0), car(3, 40.0)]
        } else {
            vec![car(4, 60.0), car(1, 0.0), car(2, 20.0)]
        };
        self.tick += 1;
        Ok(&self.agents)
    }

    fn describe(&self) -> String {
        "reordering test traffic".into()
    }
}

/// What one vehicle was handed at one tick: (its id, the tick, each received CPM's station,
/// tick and marker).
type Log = Arc<Mutex<Vec<(u32, u32, Vec<(u32, u32, f32)>)>>>;

/// Sends a CPM every tick marked `1000 · id + tick`, and logs what it received.
struct Marker(Log);

impl Protocol for Marker {
    fn decide(&mut self, view: &ObuView<'_>) -> Option<Cpm> {
        let got = (view.received_cpms.iter())
            .map(|c| (c.station, c.tick, c.speed))
            .collect();
        let me = view.own.station;
        self.0.lock().unwrap().push((me, view.tick, got));
        Some(Cpm {
            station: me,
            tick: view.tick,
            pose: view.own.pose,
            speed: (1000 * me + view.tick) as f32,
            sensor_info: false,
            objects: ObjectList::new(),
        })
    }
}

#[test]
fn received_cpms_are_last_ticks_from_other_stations_across_leavers_and_newcomers() {
    let log: Log = Arc::default();
    let make = {
        let log = Arc::clone(&log);
        Arc::new(move || Box::new(Marker(Arc::clone(&log))) as Box<dyn Protocol>)
    };
    let config = RunConfig {
        duration: 0.6,
        ..RunConfig::default()
    };
    let map = Map {
        name: "open".into(),
        bounds: ((0.0, -10.0), (100.0, 10.0)),
        ..Map::default()
    };
    let traffic = Box::new(Reordering {
        tick: 0,
        agents: Vec::new(),
    });
    let mut sim = Simulation::new(&map, traffic, &config, ProtocolFactory::Custom(make)).unwrap();
    while sim.step().unwrap().is_some() && sim.ticks_done() < 6 {}
    let log = log.lock().unwrap();
    let present = |t: u32| if t < 3 { vec![1, 2, 3] } else { vec![4, 1, 2] };
    let mut received = 0;
    for (me, t, got) in log.iter() {
        for &(station, tick, marker) in got {
            // Sent the tick before, by another vehicle present then, with its own content.
            assert_eq!(
                tick + 1,
                *t,
                "vehicle {me} at tick {t}: a CPM of tick {tick}"
            );
            assert!(station != *me && present(tick).contains(&station));
            assert_eq!(marker, (1000 * station + tick) as f32);
            received += 1;
        }
    }
    // Not vacuous: at tick 3 car 1 gets the CPM car 3 sent at tick 2 before leaving, and at
    // tick 4 the newcomer 4 gets the CPMs cars 1 and 2 sent at tick 3.
    let got = |me: u32, t: u32| {
        (log.iter())
            .find(|(m, tt, _)| (*m, *tt) == (me, t))
            .map(|(_, _, g)| g.iter().map(|c| c.0).collect::<Vec<_>>())
            .unwrap_or_default()
    };
    assert!(got(1, 3).contains(&3), "{:?}", got(1, 3));
    assert!(
        got(4, 4).contains(&1) && got(4, 4).contains(&2),
        "{:?}",
        got(4, 4)
    );
    assert!(received >= 20, "{received} CPMs received over the run");
}
