//! SUMO road users → [`Agent`]s: classes, sizes, stable ids. Shared by TraCI and FCD replay.
//!
//! **Classes** ([`kind_of_vclass`]): `passenger` (and the other car-like classes `private`,
//! `taxi`, `hov`, `evehicle`, `emergency`, `authority`, `army`, `vip`, `custom1/2`) →
//! [`AgentKind::ConnectedCar`] — every car carries an OBU, as in the paper; `bus`, `coach`,
//! `tram` and rail → [`AgentKind::Bus`]; `truck`, `trailer`, `delivery` → [`AgentKind::Truck`];
//! `bicycle`, `moped`, `motorcycle`, `scooter` → [`AgentKind::Bicycle`] (two-wheelers);
//! `pedestrian` and every `<person>` → [`AgentKind::Pedestrian`]; anything else →
//! [`AgentKind::Car`] (a non-connected car-sized object).
//!
//! **Sizes**: over TraCI SUMO reports each vehicle's length and width. An FCD trace carries only
//! the type id, so [`VTypeTable`] resolves it: `<vType>`s loaded from the scenario's route files,
//! then SUMO's default types and our generated types ([`trips`](super::trips)), then the type
//! name (containing `bus`, `truck`, `bike`/`bicycle`, `ped`) with SUMO's default size of that
//! vClass ([`default_size`]); an unknown name is a passenger car.
//!
//! **Ids**: stable `u32`s in order of first appearance, from 0; road users first seen in the same
//! tick are numbered vehicles before persons, each in SUMO id order, so a live run and its trace
//! get the same numbers. Connected cars therefore do not necessarily get the low ids; the V2X
//! station id is the agent id.

use std::collections::HashMap;
use std::path::Path;

use quick_xml::events::Event;

use super::coords::sumo_to_world;
use super::xml::{Attrs, XmlFile};
use super::SumoError;
use crate::world::{Agent, AgentKind};

/// Our class of a SUMO vClass.
pub fn kind_of_vclass(vclass: &str) -> AgentKind {
    match vclass {
        "passenger" | "private" | "taxi" | "hov" | "evehicle" | "emergency" | "authority"
        | "army" | "vip" | "custom1" | "custom2" => AgentKind::ConnectedCar,
        "bus" | "coach" | "tram" | "rail_urban" | "rail" | "rail_electric" | "rail_fast"
        | "subway" | "cable_car" => AgentKind::Bus,
        "truck" | "trailer" | "delivery" => AgentKind::Truck,
        "bicycle" | "moped" | "motorcycle" | "scooter" => AgentKind::Bicycle,
        "pedestrian" => AgentKind::Pedestrian,
        _ => AgentKind::Car,
    }
}

/// SUMO's default `(length, width)` in metres of a vClass (SUMO "Vehicle Type Parameter
/// Defaults"); passenger-car size for classes not listed.
pub fn default_size(vclass: &str) -> (f64, f64) {
    match vclass {
        "bus" => (12.0, 2.5),
        "coach" => (14.0, 2.6),
        "tram" => (22.0, 2.4),
        "truck" => (7.1, 2.4),
        "trailer" => (16.5, 2.55),
        "delivery" | "emergency" => (6.5, 2.16),
        "bicycle" => (1.6, 0.65),
        "moped" => (2.1, 0.8),
        "motorcycle" => (2.2, 0.9),
        "pedestrian" => (0.215, 0.478),
        _ => (5.0, 1.8),
    }
}

/// A vehicle type: vClass and outline size.
#[derive(Clone, Debug, PartialEq)]
pub struct VehicleType {
    /// SUMO vClass.
    pub vclass: String,
    /// Length, metres.
    pub length: f64,
    /// Width, metres.
    pub width: f64,
}

impl VehicleType {
    fn of_class(vclass: &str) -> Self {
        let (length, width) = default_size(vclass);
        VehicleType {
            vclass: vclass.to_string(),
            length,
            width,
        }
    }
}

/// Vehicle types by id, for FCD traces.
#[derive(Clone, Debug)]
pub struct VTypeTable {
    types: HashMap<String, VehicleType>,
}

impl Default for VTypeTable {
    fn default() -> Self {
        Self::builtin()
    }
}

impl VTypeTable {
    /// SUMO's default type ids and the types our generated trips define.
    pub fn builtin() -> Self {
        let mut types = HashMap::new();
        for (id, vclass) in [
            ("DEFAULT_VEHTYPE", "passenger"),
            ("DEFAULT_TAXITYPE", "taxi"),
            ("DEFAULT_PEDTYPE", "pedestrian"),
            ("DEFAULT_BIKETYPE", "bicycle"),
            ("DEFAULT_RAILTYPE", "rail"),
        ] {
            types.insert(id.to_string(), VehicleType::of_class(vclass));
        }
        for t in super::trips::GENERATED_TYPES {
            types.insert(
                t.id.to_string(),
                VehicleType {
                    vclass: t.vclass.to_string(),
                    length: t.length_m,
                    width: t.width_m,
                },
            );
        }
        VTypeTable { types }
    }

    /// Add the `<vType>`s of a route or additional file (later definitions win).
    pub fn load(&mut self, path: &Path) -> Result<(), SumoError> {
        let mut file = XmlFile::open(path)?;
        let mut buf = Vec::new();
        loop {
            let event = file.next_event(&mut buf)?;
            match event {
                Event::Start(ref e) | Event::Empty(ref e) if e.name().as_ref() == b"vType" => {
                    let attrs = Attrs::of(e, &file)?;
                    let id = attrs.req("id", &file)?.to_string();
                    let vclass = attrs.get("vClass").unwrap_or("passenger");
                    let mut t = VehicleType::of_class(vclass);
                    if let Some(l) = attrs.num_opt("length", &file)? {
                        t.length = l;
                    }
                    if let Some(w) = attrs.num_opt("width", &file)? {
                        t.width = w;
                    }
                    self.types.insert(id, t);
                }
                Event::Eof => return Ok(()),
                _ => {}
            }
            buf.clear();
        }
    }

    /// The type `id` (persons: `person = true`), known or guessed from its name.
    pub fn resolve(&self, id: &str, person: bool) -> VehicleType {
        if let Some(t) = self.types.get(id) {
            return t.clone();
        }
        let name = id.to_ascii_lowercase();
        let vclass = if person || name.contains("ped") || name.contains("person") {
            "pedestrian"
        } else if name.contains("bus") {
            "bus"
        } else if name.contains("truck") || name.contains("lorry") || name.contains("trailer") {
            "truck"
        } else if name.contains("bike") || name.contains("bicycle") || name.contains("cycl") {
            "bicycle"
        } else {
            "passenger"
        };
        VehicleType::of_class(vclass)
    }
}

/// One road user as SUMO reports it at one step.
#[derive(Clone, Debug, PartialEq)]
pub struct RawState {
    /// A `<person>` (persons and vehicles have separate id spaces in SUMO).
    pub person: bool,
    /// SUMO id.
    pub name: String,
    /// Front-bumper position, network coordinates, metres.
    pub x: f64,
    /// Front-bumper position, network coordinates, metres.
    pub y: f64,
    /// Degrees clockwise from north.
    pub angle_deg: f64,
    /// m/s.
    pub speed: f64,
    /// m/s², when SUMO reports it.
    pub acceleration: Option<f64>,
    /// Our class.
    pub kind: AgentKind,
    /// Metres.
    pub length: f64,
    /// Metres.
    pub width: f64,
}

/// Turns each step's raw states into agents with stable ids.
#[derive(Debug, Default)]
pub struct AgentTracker {
    ids: HashMap<(bool, String), u32>,
    next_id: u32,
    previous_speed: HashMap<u32, f32>,
    agents: Vec<Agent>,
}

impl AgentTracker {
    /// The agents of one step, sorted by id. `dt_s` is the step, for accelerations SUMO did not
    /// report (speed difference; 0 in an agent's first step).
    pub fn update(&mut self, mut states: Vec<RawState>, dt_s: f64) -> &[Agent] {
        states.sort_by(|a, b| (a.person, &a.name).cmp(&(b.person, &b.name)));
        let mut speeds = HashMap::with_capacity(states.len());
        self.agents.clear();
        for s in states {
            let next = &mut self.next_id;
            let id = *self.ids.entry((s.person, s.name)).or_insert_with(|| {
                *next += 1;
                *next - 1
            });
            let speed = s.speed as f32;
            let acceleration = match (s.acceleration, self.previous_speed.get(&id)) {
                (Some(a), _) => a as f32,
                (None, Some(&v0)) => ((speed - v0) as f64 / dt_s) as f32,
                (None, None) => 0.0,
            };
            speeds.insert(id, speed);
            self.agents.push(Agent {
                id,
                kind: s.kind,
                pose: sumo_to_world(s.x, s.y, s.angle_deg, s.length),
                speed,
                acceleration,
                length: s.length as f32,
                width: s.width as f32,
            });
        }
        self.previous_speed = speeds;
        self.agents.sort_by_key(|a| a.id);
        &self.agents
    }

    /// The agents of the last step.
    pub fn agents(&self) -> &[Agent] {
        &self.agents
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A road user driving east with its 4 m outline's front bumper at `(x, 0)`.
    fn raw(name: &str, person: bool, speed: f64, x: f64) -> RawState {
        RawState {
            person,
            name: name.into(),
            x,
            y: 0.0,
            angle_deg: 90.0,
            speed,
            acceleration: None,
            kind: AgentKind::ConnectedCar,
            length: 4.0,
            width: 1.8,
        }
    }

    #[test]
    fn ids_follow_first_appearance_then_sumo_id_order() {
        let mut t = AgentTracker::default();
        let first = t.update(
            vec![
                raw("veh9", false, 1.0, 9.0),
                raw("p0", true, 1.0, 50.0),
                raw("veh10", false, 1.0, 10.0),
            ],
            0.1,
        );
        // Same tick: vehicles before persons, each in string order ("veh10" < "veh9"); the
        // centre is 2 m behind the front bumper.
        let got: Vec<(u32, f32)> = first.iter().map(|a| (a.id, a.pose.x)).collect();
        assert_eq!(got, vec![(0, 8.0), (1, 7.0), (2, 48.0)]);
        let second = t.update(
            vec![raw("new", false, 2.0, 30.0), raw("veh9", false, 1.5, 9.15)],
            0.1,
        );
        // "veh9" keeps id 1; speed 1.0 → 1.5 m/s in 0.1 s is 5 m/s². "new" gets id 3, no
        // previous speed, acceleration 0.
        assert_eq!((second[0].id, second[1].id), (1, 3));
        assert!((second[0].acceleration - 5.0).abs() < 1e-4);
        assert_eq!(second[1].acceleration, 0.0);
    }

    #[test]
    fn fcd_types_resolve_by_table_then_name() {
        let table = VTypeTable::builtin();
        assert_eq!(table.resolve("DEFAULT_VEHTYPE", false).length, 5.0);
        assert_eq!(table.resolve("DEFAULT_PEDTYPE", true).width, 0.478);
        assert_eq!(table.resolve("city_bus_A", false).vclass, "bus");
        assert_eq!(table.resolve("whatever", true).vclass, "pedestrian");
        assert_eq!(
            kind_of_vclass(&table.resolve("my_bike", false).vclass),
            AgentKind::Bicycle
        );
    }
}
