//! The contract between the world's parts: what a map is and what a traffic source delivers.
//!
//! Sensors, channel, protocols and metrics see only these types, so a second source of vehicle
//! states (SUMO over TraCI, an FCD trace) plugs in by implementing [`TrafficSource`] and, where it
//! brings its own roads, by building a [`Map`].
//!
//! World frame: x east, y north, metres; headings radians counter-clockwise from east (the
//! firmware's frame, `civs_firmware::messages`).

use civs_firmware::messages::{ObjectClass, Pose};

/// A point in the world frame, metres.
pub type Point = (f32, f32);

/// A road lane (or a whole carriageway direction) as a centre-line polyline.
#[derive(Clone, Debug, PartialEq)]
pub struct Lane {
    /// Identifier, unique within the map (SUMO lane id for SUMO networks).
    pub id: String,
    /// Centre line, at least two points, in driving direction.
    pub shape: Vec<Point>,
    /// Lane width, metres.
    pub width: f32,
    /// Speed limit, m/s.
    pub speed_limit: f32,
}

/// How a junction is controlled.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JunctionControl {
    /// All approaches stop, then go by arrival order / right of way.
    StopSign,
    /// Signalised.
    TrafficLight,
    /// Priority road passes; others yield.
    Priority,
}

/// A junction.
#[derive(Clone, Debug, PartialEq)]
pub struct Junction {
    /// Identifier, unique within the map.
    pub id: String,
    /// Centre, world frame.
    pub center: Point,
    /// Control type.
    pub control: JunctionControl,
}

/// A static occluder: a building footprint or street furniture, as a closed polygon.
#[derive(Clone, Debug, PartialEq)]
pub struct Obstacle {
    /// Outline, counter-clockwise, not repeating the first point.
    pub outline: Vec<Point>,
    /// What it is; buildings are `None` (they are never reported as detected objects),
    /// street furniture (trees, poles, signs, bus stops) is `Some(StaticObstacle)`.
    pub class: Option<ObjectClass>,
}

/// A road network with its static occluders.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Map {
    /// Name (`town01`, `town02`, or the file stem of a SUMO network).
    pub name: String,
    /// Bounding box `(min, max)` of the network.
    pub bounds: (Point, Point),
    /// Lanes.
    pub lanes: Vec<Lane>,
    /// Junctions.
    pub junctions: Vec<Junction>,
    /// Buildings and street furniture.
    pub obstacles: Vec<Obstacle>,
}

/// What kind of road user an agent is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum AgentKind {
    /// A connected car: carries an OBU, three roof cameras, sends BSMs and CPMs.
    ConnectedCar,
    /// A car without V2X.
    Car,
    /// Not connected.
    Bus,
    /// Not connected.
    Truck,
    /// Not connected.
    Bicycle,
    /// Not connected.
    Pedestrian,
}

impl AgentKind {
    /// The firmware's object class of this kind of road user.
    pub fn class(self) -> ObjectClass {
        match self {
            AgentKind::ConnectedCar | AgentKind::Car => ObjectClass::Car,
            AgentKind::Bus => ObjectClass::Bus,
            AgentKind::Truck => ObjectClass::Truck,
            AgentKind::Bicycle => ObjectClass::Bicycle,
            AgentKind::Pedestrian => ObjectClass::Pedestrian,
        }
    }
}

/// One road user's state at one tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Agent {
    /// Stable identifier for the whole run (also the V2X station id of connected cars).
    pub id: u32,
    /// Kind.
    pub kind: AgentKind,
    /// Pose of the outline's centre.
    pub pose: Pose,
    /// Speed, m/s.
    pub speed: f32,
    /// Longitudinal acceleration, m/s².
    pub acceleration: f32,
    /// Outline length along the heading, metres.
    pub length: f32,
    /// Outline width, metres.
    pub width: f32,
}

/// Why a traffic source could not deliver the next tick.
#[derive(Debug, thiserror::Error)]
pub enum TrafficError {
    /// The source has no more states (end of an FCD trace, SUMO ended the simulation).
    #[error("traffic source ended at t = {at_s:.1} s: {reason}")]
    Ended {
        /// Simulated time of the end.
        at_s: f64,
        /// Why.
        reason: String,
    },
    /// The source failed (process exited, malformed reply, unreadable file).
    #[error("{0}")]
    Failed(String),
}

/// A source of road-user states, stepped in lock-step at the simulation tick.
pub trait TrafficSource {
    /// Advance by one tick of `dt_s` seconds and return every road user's state at the new time.
    /// Agents may appear and disappear between ticks; ids are never reused within a run.
    fn step(&mut self, dt_s: f32) -> Result<&[Agent], TrafficError>;

    /// A short description for logs and `metrics.json` (e.g. `builtin-idm`, `sumo-traci 1.28.0`).
    fn describe(&self) -> String;

    /// End the source after the run's last tick (SUMO closes, flushing its own outputs) and
    /// return what is worth telling the user (SUMO: how many warnings it wrote, and where).
    /// Dropping a source without calling this must clean up as well.
    fn finish(&mut self) -> Vec<String> {
        Vec::new()
    }
}
