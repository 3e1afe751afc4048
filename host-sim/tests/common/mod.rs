//! Hand-built stand-ins for the simulate tests: an open straight road without occluders and a
//! deterministic traffic source on it.
#![allow(dead_code)]

use civs_firmware::messages::Pose;
use civs_sim::world::{Agent, AgentKind, Map, TrafficError, TrafficSource};

/// A 600 m × 20 m open area with no roads modelled and no occluders.
pub fn open_map() -> Map {
    Map {
        name: "open-road".into(),
        bounds: ((0.0, -10.0), (600.0, 10.0)),
        ..Map::default()
    }
}

/// A standing road user of `kind` at (`x`, 0), heading east, car-sized (4.54 m × 1.76 m).
pub fn agent(id: u32, kind: AgentKind, x: f32) -> Agent {
    Agent {
        id,
        kind,
        pose: Pose {
            x,
            y: 0.0,
            heading: 0.0,
        },
        speed: 0.0,
        acceleration: 0.0,
        length: 4.54,
        width: 1.76,
    }
}

/// `connected` cars in two lanes (y = ±2 m), 15 m apart, driving east at 10 m/s, plus a
/// pedestrian standing beside the road every 40 m. The car with id `leaver` leaves after
/// `leave_after` ticks.
pub struct RoadTraffic {
    agents: Vec<Agent>,
    tick: u32,
    leaver: u32,
    leave_after: u32,
}

impl RoadTraffic {
    /// The traffic at tick 0.
    pub fn new(connected: u32, leaver: u32, leave_after: u32) -> Self {
        let mut agents = Vec::new();
        for i in 0..connected {
            agents.push(Agent {
                id: i + 1,
                kind: AgentKind::ConnectedCar,
                pose: Pose {
                    x: 15.0 * i as f32,
                    y: if i % 2 == 0 { -2.0 } else { 2.0 },
                    heading: 0.0,
                },
                speed: 10.0,
                acceleration: 0.0,
                length: 4.54,
                width: 1.76,
            });
        }
        for j in 0..10 {
            agents.push(Agent {
                id: 1000 + j,
                kind: AgentKind::Pedestrian,
                pose: Pose {
                    x: 40.0 * j as f32,
                    y: 7.0,
                    heading: 0.0,
                },
                speed: 0.0,
                acceleration: 0.0,
                length: 0.5,
                width: 0.5,
            });
        }
        RoadTraffic {
            agents,
            tick: 0,
            leaver,
            leave_after,
        }
    }
}

impl TrafficSource for RoadTraffic {
    fn step(&mut self, dt_s: f32) -> Result<&[Agent], TrafficError> {
        self.tick += 1;
        for a in &mut self.agents {
            a.pose.x += a.speed * dt_s;
        }
        if self.tick > self.leave_after {
            let leaver = self.leaver;
            self.agents.retain(|a| a.id != leaver);
        }
        Ok(&self.agents)
    }

    fn describe(&self) -> String {
        "test-road".into()
    }
}
