//! The world a run happens in: its map and its traffic source, built from the configuration.
//!
//! - `builtin`: the built-in map (`map`) and microscopic traffic model;
//! - `sumo`: the SUMO network `net` (with the occluders of `additional`) and SUMO itself over
//!   TraCI, driving the routes of `routes`, or — without `routes` — random trips for `vehicles`
//!   connected cars (plus buses, trucks, bicycles and pedestrians in the shares of
//!   `[traffic_model]`) covering `duration` ([`trip_spec`]: a class the network cannot hold is
//!   left out with a warning); `sumo_args` go to `sumo` verbatim; SUMO's stderr goes to
//!   `sumo.log` in the run's folder;
//! - `fcd`: the network `net` and a replay of the FCD trace `fcd` (vehicle types from `routes`
//!   when given).

use std::path::Path;

use crate::config::{RunConfig, TrafficKind};
use crate::sumo::net::{read_net_info, NetInfo, TripClass};
use crate::sumo::{self, FcdOptions, FcdTraffic, SumoOptions, TraciTraffic, TripSpec};
use crate::traffic::{BuiltinTraffic, TrafficConfig};
use crate::world::{Map, TrafficSource};

use super::SimError;

/// The file in a run's folder that SUMO's stderr (its warnings and errors) goes to.
pub const SUMO_LOG: &str = "sumo.log";

/// How a run of `config` starts SUMO on `net`: its routes, seed, `sumo_args` and ticks (the trips
/// to generate without routes, and the log, are the caller's).
pub fn sumo_options(config: &RunConfig, net: &Path) -> SumoOptions {
    let mut opts = SumoOptions::new(net);
    opts.routes = config.routes.iter().cloned().collect();
    opts.seed = config.seed;
    opts.extra_args = config.sumo_args.clone();
    opts.max_steps = Some(u64::from(config.ticks()));
    opts
}

/// A map and the traffic driving on it.
pub struct World {
    /// Roads and static occluders.
    pub map: Map,
    /// Road users, stepped each tick.
    pub traffic: Box<dyn TrafficSource>,
    /// What the user should know before the run (a class of road users left out, a key that
    /// has no effect).
    pub warnings: Vec<String>,
}

fn world_error(what: &str, e: impl std::error::Error + Send + Sync + 'static) -> SimError {
    SimError::WorldPart {
        what: what.to_string(),
        source: Box::new(e),
    }
}

/// Build the world of `config` (validated), keeping no files.
pub fn build_world(config: &RunConfig) -> Result<World, SimError> {
    build_world_at(config, None)
}

/// Build the world of `config` (validated) for a run whose folder is `out` (which must exist):
/// SUMO's stderr goes to `out/sumo.log`.
pub fn build_world_at(config: &RunConfig, out: Option<&Path>) -> Result<World, SimError> {
    match config.traffic {
        TrafficKind::Builtin => {
            let map = crate::map::builtin(&config.map).map_err(|e| world_error("map", e))?;
            let traffic_config = TrafficConfig {
                connected: config.vehicles,
                ..config.traffic_model.clone()
            };
            let traffic = BuiltinTraffic::new(&map, &traffic_config, config.seed)
                .map_err(|e| world_error("traffic_model", e))?;
            Ok(World {
                map,
                traffic: Box::new(traffic),
                warnings: Vec::new(),
            })
        }
        TrafficKind::Sumo => {
            let net = required(&config.net, "net")?;
            let info = read_net_info(net, config.additional.as_deref())
                .map_err(|e| world_error("cannot read the SUMO network", e))?;
            let mut warnings = Vec::new();
            let mut opts = sumo_options(config, net);
            if opts.routes.is_empty() {
                opts.trips = trip_spec(config, &info, &mut warnings)?;
            }
            opts.log = out.map(|dir| dir.join(SUMO_LOG));
            let traffic = TraciTraffic::launch_on(&opts, Some(&info))
                .map_err(|e| world_error("cannot start SUMO", e))?;
            Ok(World {
                map: info.map,
                traffic: Box::new(traffic),
                warnings,
            })
        }
        TrafficKind::Fcd => {
            let net = required(&config.net, "net")?;
            let trace = required(&config.fcd, "fcd")?;
            let map = sumo::read_net(net, config.additional.as_deref())
                .map_err(|e| world_error("cannot read the SUMO network", e))?;
            let routes: Vec<_> = config.routes.iter().collect();
            let opts = FcdOptions::with_route_files(&routes)
                .map_err(|e| world_error("cannot read the vehicle types of --routes", e))?;
            let traffic = FcdTraffic::open(trace, &opts)
                .map_err(|e| world_error("cannot open the FCD trace", e))?;
            Ok(World {
                map,
                traffic: Box::new(traffic),
                warnings: Vec::new(),
            })
        }
    }
}

/// The `[traffic_model]` share key of each class of generated trips but the connected cars.
fn share_key(class: TripClass) -> (&'static str, &'static str) {
    match class {
        TripClass::Passenger => ("vehicles", "connected cars"),
        TripClass::Bus => ("traffic_model.bus_share", "buses"),
        TripClass::Truck => ("traffic_model.truck_share", "trucks"),
        TripClass::Bicycle => ("traffic_model.bicycle_share", "bicycles"),
        TripClass::Pedestrian => ("traffic_model.pedestrian_share", "pedestrians"),
    }
}

/// The random trips of a SUMO run without routes: `vehicles` connected cars and the others in
/// the shares of `[traffic_model]`, covering `duration`. A class the network cannot hold (fewer
/// than two of its edges admit it: many converted town maps have no edge open to pedestrians)
/// is left out, with one warning in `warnings` naming the class, the network and the share key;
/// a network without room for the connected cars is an error naming it.
pub fn trip_spec(
    config: &RunConfig,
    net: &NetInfo,
    warnings: &mut Vec<String>,
) -> Result<TripSpec, SimError> {
    let mix = &config.traffic_model;
    let share = |s: f32| (config.vehicles as f64 * f64::from(s)).round() as usize;
    let mut spec = TripSpec {
        connected: config.vehicles,
        buses: share(mix.bus_share),
        trucks: share(mix.truck_share),
        bicycles: share(mix.bicycle_share),
        pedestrians: share(mix.pedestrian_share),
        duration_s: config.duration,
        ..TripSpec::default()
    };
    let path = net.path.display();
    for (class, n) in spec.unfit(net) {
        let (key, name) = share_key(class);
        let vclass = class.sumo_name();
        if class == TripClass::Passenger {
            return Err(SimError::World(format!(
                "{path}: fewer than two edges admit vClass `{vclass}`, so the {n} {name} of \
                 `{key}` have nowhere to drive"
            )));
        }
        let value = match class {
            TripClass::Bus => mix.bus_share,
            TripClass::Truck => mix.truck_share,
            TripClass::Bicycle => mix.bicycle_share,
            _ => mix.pedestrian_share,
        };
        warnings.push(format!(
            "{path} has no room for {name} (fewer than two of its edges admit vClass \
             `{vclass}`): the {n} {name} of `{key}` = {value} are left out; the run goes on \
             without them (set {key} = 0 to silence this)"
        ));
        spec.set_count(class, 0);
    }
    if mix.car_share > 0.0 {
        warnings.push(format!(
            "`traffic_model.car_share` = {} has no effect with traffic = sumo: every passenger \
             car SUMO drives is a connected car",
            mix.car_share
        ));
    }
    Ok(spec)
}

fn required<'c>(
    path: &'c Option<std::path::PathBuf>,
    key: &str,
) -> Result<&'c std::path::Path, SimError> {
    path.as_deref()
        .ok_or_else(|| SimError::World(format!("--traffic needs --{key}")))
}
