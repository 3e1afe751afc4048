//! The built-in microscopic traffic model: IDM car following on lanes, turn paths through
//! junctions, right of way, random routes, and pedestrians on the sidewalks.
//!
//! A run is a function of `(map, config, seed)`. Per tick ([`BuiltinTraffic::step`]):
//! 1. **Right of way** ([`right_of_way`]): the first vehicle of each lane within
//!    [`TrafficConfig::junction_approach_m`] of its stop line asks its junction for its next
//!    movement. It may go when
//!    - its control allows: green, or amber when it can no longer stop comfortably; at a stop
//!      sign, once it has stood at the line; at a priority junction (the corner bends) always;
//!    - there is room for it on the exit lane ("don't block the box", [`driving`]): room enough
//!      that once in the box it can always get its rear past the exit's release point;
//!    - no vehicle holding the junction is on a conflicting movement ([`junction`]), and no
//!      conflicting vehicle that asked earlier is still waiting (first come, first served; at
//!      stop signs "asked" is "stopped at the line", so this is arrival order);
//!    - no one else has waited [`TrafficConfig::reroute_after_s`] for that exit lane (it is
//!      kept for the long waiter, so buses are not starved by cars filling every gap).
//!
//!    A vehicle let through drives on without braking for its line; once it is within its
//!    comfortable braking distance it commits and holds the junction until its rear is past the
//!    release point. Whatever enters a box can therefore always leave it, so vehicles never lock
//!    up inside junctions. A vehicle that stands [`TrafficConfig::reroute_after_s`] before a
//!    full exit picks another way on, which dissolves most would-be gridlocks on the grid.
//! 2. **Car following** ([`idm`]): every road vehicle accelerates by IDM behind its leader: the
//!    vehicle ahead on its lane or, for the first one, across the junction on its next movement
//!    and exit lane; one that may not go also brakes for its stop line. Every position update is
//!    capped at the leader's previous rear (leaders only move forward) and at a stop line it may
//!    not cross, so outlines on a path never overlap.
//! 3. **Routes**: on entering a lane a vehicle draws its next movement uniformly among the ways
//!    on (U-turns only at dead ends, by the lane graph).
//! 4. **Pedestrians** ([`pedestrians`]) walk round the blocks on the sidewalks.
//!
//! Poses: a vehicle's outline has both axles on its path ([`geometry::axle_body`]), so it
//! turns smoothly along the junction's turn curve; pedestrians follow their track polylines.
//!
//! Agent ids: connected cars `0..connected` (their V2X station ids), then unconnected cars,
//! buses, trucks, bicycles, pedestrians, stable for the whole run.

pub mod driving;
pub mod geometry;
pub mod idm;
pub mod junction;
pub mod pedestrians;
pub mod placement;
pub mod right_of_way;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::map::graph::LaneGraph;
use crate::map::MapError;
use crate::world::{Agent, AgentKind, Map, TrafficError, TrafficSource};

use driving::Vehicle;
use geometry::Path;
use idm::IdmParams;
use junction::{Aspect, Axis, Junctions, SignalTiming};
use pedestrians::Walker;

/// Outline of a connected (or unconnected) car, length × width, metres (the paper's vehicles).
pub const CAR_SIZE_M: (f32, f32) = (4.54, 1.76);
/// Outline of a bus, metres.
pub const BUS_SIZE_M: (f32, f32) = (12.0, 2.5);
/// Outline of a truck, metres.
pub const TRUCK_SIZE_M: (f32, f32) = (8.0, 2.5);
/// Outline of a bicycle with its rider, metres.
pub const BICYCLE_SIZE_M: (f32, f32) = (1.8, 0.6);
/// Outline of a pedestrian, metres.
pub const PEDESTRIAN_SIZE_M: (f32, f32) = (0.5, 0.5);

/// Parameters of the built-in traffic. Counts of the unconnected road users are given relative
/// to `connected` and rounded (`bus_share = 0.05` with 200 connected cars: 10 buses).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrafficConfig {
    /// Connected cars (the paper's densities: 50, 100, 150, 200). In a run configuration it is
    /// always the run's `vehicles`, so it is not written into `config.toml`.
    #[serde(skip_serializing)]
    pub connected: usize,
    /// Unconnected cars per connected car (the paper has none).
    pub car_share: f32,
    /// Buses per connected car.
    pub bus_share: f32,
    /// Trucks per connected car.
    pub truck_share: f32,
    /// Bicycles per connected car.
    pub bicycle_share: f32,
    /// Pedestrians per connected car.
    pub pedestrian_share: f32,
    /// Car following.
    pub idm: IdmParams,
    /// Desired speed of bicycles, m/s (18 km/h).
    pub bicycle_speed_mps: f32,
    /// Walking speed of pedestrians, m/s.
    pub pedestrian_speed_mps: f32,
    /// Traffic-light timing.
    pub signal: SignalTiming,
    /// Distance before its stop line at which the first vehicle of a lane asks for its
    /// junction, and brakes for the line until it may go, metres.
    pub junction_approach_m: f32,
    /// Waiting this long for room on the chosen exit lane makes a vehicle pick another, seconds.
    pub reroute_after_s: f32,
}

impl Default for TrafficConfig {
    fn default() -> Self {
        TrafficConfig {
            connected: 100,
            car_share: 0.0,
            bus_share: 0.02,
            truck_share: 0.03,
            bicycle_share: 0.05,
            pedestrian_share: 0.25,
            idm: IdmParams::default(),
            bicycle_speed_mps: 5.0,
            pedestrian_speed_mps: 1.3,
            signal: SignalTiming::default(),
            junction_approach_m: 30.0,
            reroute_after_s: 5.0,
        }
    }
}

impl TrafficConfig {
    /// How many of each kind, in id order: connected cars, cars, buses, trucks, bicycles,
    /// pedestrians.
    pub fn counts(&self) -> [(AgentKind, usize); 6] {
        let n = self.connected as f32;
        let of = |share: f32| (share * n).round().max(0.0) as usize;
        [
            (AgentKind::ConnectedCar, self.connected),
            (AgentKind::Car, of(self.car_share)),
            (AgentKind::Bus, of(self.bus_share)),
            (AgentKind::Truck, of(self.truck_share)),
            (AgentKind::Bicycle, of(self.bicycle_share)),
            (AgentKind::Pedestrian, of(self.pedestrian_share)),
        ]
    }

    fn validate(&self) -> Result<(), BuiltinTrafficError> {
        // (key, value, must be > 0 rather than >= 0)
        let (idm, sig) = (&self.idm, &self.signal);
        let checks: [(&'static str, f32, bool); 18] = [
            ("car_share", self.car_share, false),
            ("bus_share", self.bus_share, false),
            ("truck_share", self.truck_share, false),
            ("bicycle_share", self.bicycle_share, false),
            ("pedestrian_share", self.pedestrian_share, false),
            ("bicycle_speed_mps", self.bicycle_speed_mps, true),
            ("pedestrian_speed_mps", self.pedestrian_speed_mps, false),
            ("idm.time_headway_s", idm.time_headway_s, false),
            ("idm.max_accel_mps2", idm.max_accel_mps2, true),
            (
                "idm.comfortable_decel_mps2",
                idm.comfortable_decel_mps2,
                true,
            ),
            ("idm.min_gap_m", idm.min_gap_m, true),
            ("idm.delta", idm.delta, true),
            ("idm.max_decel_mps2", idm.max_decel_mps2, true),
            ("signal.green_s", sig.green_s, true),
            ("signal.amber_s", sig.amber_s, false),
            ("signal.all_red_s", sig.all_red_s, false),
            ("junction_approach_m", self.junction_approach_m, true),
            ("reroute_after_s", self.reroute_after_s, false),
        ];
        for (key, value, positive) in checks {
            let ok = value.is_finite() && if positive { value > 0.0 } else { value >= 0.0 };
            if !ok {
                let allowed = if positive {
                    "a finite number > 0"
                } else {
                    "a finite number ≥ 0"
                };
                return Err(BuiltinTrafficError::InvalidConfig {
                    key,
                    value,
                    allowed,
                });
            }
        }
        if !sig.offset_step_s.is_finite() {
            return Err(BuiltinTrafficError::InvalidConfig {
                key: "signal.offset_step_s",
                value: sig.offset_step_s,
                allowed: "a finite number",
            });
        }
        Ok(())
    }

    /// Desired speed of a kind on a lane with `limit`, m/s.
    fn desired_speed(&self, kind: AgentKind, limit: f32) -> f32 {
        match kind {
            AgentKind::Bicycle => limit.min(self.bicycle_speed_mps),
            _ => limit,
        }
    }
}

/// Why the built-in traffic could not be set up.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BuiltinTrafficError {
    /// The map's lanes do not form a usable graph.
    #[error("map unusable for built-in traffic: {0}")]
    Map(#[from] MapError),
    /// A junction is too small for the largest vehicle to turn without sweeping over a
    /// vehicle waiting on (or just released onto) a lane, however far its stop line is set back
    /// (or its release point moved in).
    #[error("junction `{junction}` too tight for the largest vehicle: turning vehicles sweep over lane `{lane}` even with its stop line {max_setback_m} m back / release point {max_release_m} m in")]
    JunctionTooTight {
        /// Junction id.
        junction: String,
        /// The lane.
        lane: String,
        /// Largest stop-line setback tried, metres.
        max_setback_m: f32,
        /// Largest release point tried, metres.
        max_release_m: f32,
    },
    /// The road vehicles do not fit on the lanes with safe gaps.
    #[error("{requested} road vehicles requested but only {placed} fit with {gap_m} m gaps; the lanes of this map hold about {car_capacity} cars alone")]
    TooManyVehicles {
        /// Road vehicles asked for (cars, buses, trucks, bicycles).
        requested: usize,
        /// How many were placed before the lanes were full.
        placed: usize,
        /// Cars of 4.54 m that the lanes hold at the initial gap.
        car_capacity: usize,
        /// The initial gap, metres.
        gap_m: f32,
    },
    /// The pedestrians do not fit on the sidewalks.
    #[error("{requested} pedestrians requested but the sidewalks hold {capacity} at {spacing_m} m spacing")]
    TooManyPedestrians {
        /// Pedestrians asked for.
        requested: usize,
        /// How many fit.
        capacity: usize,
        /// Spacing, metres.
        spacing_m: f32,
    },
    /// A configuration value is out of range (negative, or zero where it must be positive,
    /// or not finite).
    #[error("traffic_model.{key} = {value} is out of range: allowed {allowed}")]
    InvalidConfig {
        /// The key, within `[traffic_model]`.
        key: &'static str,
        /// Its value.
        value: f32,
        /// The allowed values.
        allowed: &'static str,
    },
}

impl From<BuiltinTrafficError> for TrafficError {
    fn from(e: BuiltinTrafficError) -> Self {
        TrafficError::Failed(e.to_string())
    }
}

/// The built-in traffic on a map, implementing [`TrafficSource`].
pub struct BuiltinTraffic {
    cfg: TrafficConfig,
    map_name: String,
    lanes: Vec<Path>,
    lane_limits: Vec<f32>,
    lane_axis: Vec<Axis>,
    graph: LaneGraph,
    junctions: Junctions,
    vehicles: Vec<Vehicle>,
    walkers: Vec<Walker>,
    tracks: Vec<Path>,
    agents: Vec<Agent>,
    rng: ChaCha8Rng,
    time_s: f64,
    scratch: driving::Scratch,
}

impl BuiltinTraffic {
    /// Set up traffic on `map`: vehicles spread over the lanes at rest with safe gaps,
    /// pedestrians spread over the sidewalks; see [`BuiltinTraffic::try_new`] for the errors.
    pub fn new(map: &Map, cfg: &TrafficConfig, seed: u64) -> Result<BuiltinTraffic, TrafficError> {
        Ok(Self::try_new(map, cfg, seed)?)
    }

    /// As [`BuiltinTraffic::new`], with the precise error.
    pub fn try_new(
        map: &Map,
        cfg: &TrafficConfig,
        seed: u64,
    ) -> Result<BuiltinTraffic, BuiltinTrafficError> {
        cfg.validate()?;
        let graph = LaneGraph::build(map)?;
        let lanes: Vec<Path> = map.lanes.iter().map(|l| Path::polyline(&l.shape)).collect();
        let counts = cfg.counts();
        let size = |kind: AgentKind| match kind {
            AgentKind::ConnectedCar | AgentKind::Car => CAR_SIZE_M,
            AgentKind::Bus => BUS_SIZE_M,
            AgentKind::Truck => TRUCK_SIZE_M,
            AgentKind::Bicycle => BICYCLE_SIZE_M,
            AgentKind::Pedestrian => PEDESTRIAN_SIZE_M,
        };
        let road_kinds: Vec<AgentKind> = counts
            .iter()
            .filter(|(k, _)| *k != AgentKind::Pedestrian)
            .flat_map(|&(k, n)| std::iter::repeat_n(k, n))
            .collect();
        // Size classes present, the car first.
        let mut classes = vec![CAR_SIZE_M];
        for &k in &road_kinds {
            if !classes.contains(&size(k)) {
                classes.push(size(k));
            }
        }
        let class_of: Vec<usize> = road_kinds
            .iter()
            .map(|&k| classes.iter().position(|&c| c == size(k)).unwrap_or(0))
            .collect();
        let junctions = Junctions::build(map, &graph, &lanes, &classes, cfg.signal)?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let spots = placement::place(&lanes, &junctions, &class_of, &mut rng)?;
        let mut vehicles = Vec::with_capacity(road_kinds.len());
        for (k, ((&kind, &class), (lane, s))) in
            road_kinds.iter().zip(&class_of).zip(spots).enumerate()
        {
            let next = driving::draw_next(&junctions, lane, &mut rng);
            vehicles.push(Vehicle::new(k, kind, size(kind), class, lane, s, next));
        }
        let tracks = pedestrians::tracks(map, &graph);
        let n_ped = counts[5].1;
        let phase = rand::Rng::gen::<f32>(&mut rng);
        let walkers = pedestrians::place(&tracks, n_ped, phase).map_err(|capacity| {
            BuiltinTrafficError::TooManyPedestrians {
                requested: n_ped,
                capacity,
                spacing_m: pedestrians::MIN_SPACING_M,
            }
        })?;
        let lane_axis = lanes
            .iter()
            .map(|p| Axis::of_heading(p.end_heading()))
            .collect();
        let lane_limits = map.lanes.iter().map(|l| l.speed_limit).collect();
        let mut traffic = BuiltinTraffic {
            cfg: cfg.clone(),
            map_name: map.name.clone(),
            scratch: driving::Scratch::new(map.lanes.len(), map.junctions.len(), vehicles.len()),
            lanes,
            lane_limits,
            lane_axis,
            graph,
            junctions,
            vehicles,
            walkers,
            tracks,
            agents: Vec::new(),
            rng,
            time_s: 0.0,
        };
        traffic.agents = traffic.current_agents();
        Ok(traffic)
    }

    /// Simulated time since the start, seconds.
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// The agents at the current time (what the last [`TrafficSource::step`] returned; the
    /// initial placement before the first step).
    pub fn agents(&self) -> &[Agent] {
        &self.agents
    }

    /// What the traffic light of junction `junction` (index in `Map::junctions`) shows the
    /// approaches on `axis` now; `Green` where there is no light.
    pub fn aspect(&self, junction: usize, axis: Axis) -> Aspect {
        self.junctions.aspect(junction, axis, self.time_s)
    }

    /// The road vehicles' internal state (segment, position, reservation), in id order.
    pub fn vehicles(&self) -> &[Vehicle] {
        &self.vehicles
    }

    /// The lane graph the model drives on.
    pub fn lane_graph(&self) -> &LaneGraph {
        &self.graph
    }

    /// The junction movements and their conflicts.
    pub fn junctions(&self) -> &Junctions {
        &self.junctions
    }
}

impl TrafficSource for BuiltinTraffic {
    fn step(&mut self, dt_s: f32) -> Result<&[Agent], TrafficError> {
        if !(dt_s > 0.0 && dt_s.is_finite()) {
            return Err(TrafficError::Failed(format!(
                "builtin traffic: tick length {dt_s} s must be positive"
            )));
        }
        self.advance(dt_s);
        self.agents = self.current_agents();
        Ok(&self.agents)
    }

    fn describe(&self) -> String {
        format!("builtin-idm on {}", self.map_name)
    }
}
