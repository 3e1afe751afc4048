//! The world a run happens in: its map and its traffic source, built from the configuration.
//!
//! - `builtin`: the built-in map (`map`) and microscopic traffic model;
//! - `sumo`: the SUMO network `net` (with the occluders of `additional`) and SUMO itself over
//!   TraCI, driving the routes of `routes`, or — without `routes` — random trips for `vehicles`
//!   connected cars (plus buses, trucks, bicycles and pedestrians in the shares of
//!   `[traffic_model]`) covering `duration`; `sumo_args` go to `sumo` verbatim;
//! - `fcd`: the network `net` and a replay of the FCD trace `fcd` (vehicle types from `routes`
//!   when given).

use crate::config::{RunConfig, TrafficKind};
use crate::sumo::{self, FcdOptions, FcdTraffic, SumoOptions, TraciTraffic};
use crate::traffic::{BuiltinTraffic, TrafficConfig};
use crate::world::{Map, TrafficSource};

use super::SimError;

/// A map and the traffic driving on it.
pub struct World {
    /// Roads and static occluders.
    pub map: Map,
    /// Road users, stepped each tick.
    pub traffic: Box<dyn TrafficSource>,
}

fn world_error(what: &str, e: impl std::fmt::Display) -> SimError {
    SimError::World(format!("{what}: {e}"))
}

/// Build the world of `config` (validated).
pub fn build_world(config: &RunConfig) -> Result<World, SimError> {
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
            })
        }
        TrafficKind::Sumo => {
            let net = required(&config.net, "net")?;
            let map = sumo::read_net(net, config.additional.as_deref())
                .map_err(|e| world_error("cannot read the SUMO network", e))?;
            let mut opts = SumoOptions::new(net);
            opts.routes = config.routes.iter().cloned().collect();
            opts.seed = config.seed;
            // Random trips (without routes) follow the built-in model's mix of road users.
            let share = |s: f32| (config.vehicles as f64 * f64::from(s)).round() as usize;
            let mix = &config.traffic_model;
            opts.trips.connected = config.vehicles;
            opts.trips.buses = share(mix.bus_share);
            opts.trips.trucks = share(mix.truck_share);
            opts.trips.bicycles = share(mix.bicycle_share);
            opts.trips.pedestrians = share(mix.pedestrian_share);
            opts.trips.duration_s = config.duration;
            opts.extra_args = config.sumo_args.clone();
            let traffic =
                TraciTraffic::launch(&opts).map_err(|e| world_error("cannot start SUMO", e))?;
            Ok(World {
                map,
                traffic: Box::new(traffic),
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
            })
        }
    }
}

fn required<'c>(
    path: &'c Option<std::path::PathBuf>,
    key: &str,
) -> Result<&'c std::path::Path, SimError> {
    path.as_deref()
        .ok_or_else(|| SimError::World(format!("--traffic needs --{key}")))
}
