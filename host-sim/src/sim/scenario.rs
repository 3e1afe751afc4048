//! The world a run happens in: its map and its traffic source, built from the configuration.

use crate::config::{RunConfig, TrafficKind};
use crate::world::{Map, TrafficSource};

use super::SimError;

/// A map and the traffic driving on it.
pub struct World {
    /// Roads and static occluders.
    pub map: Map,
    /// Road users, stepped each tick.
    pub traffic: Box<dyn TrafficSource>,
}

/// Build the world of `config` (validated): the built-in map and traffic model, SUMO over TraCI,
/// or an FCD replay on a SUMO network.
pub fn build_world(config: &RunConfig) -> Result<World, SimError> {
    match config.traffic {
        TrafficKind::Builtin => Err(SimError::NotAvailable {
            kind: "builtin",
            why: "the built-in maps and traffic model are not in this build yet".into(),
        }),
        TrafficKind::Sumo | TrafficKind::Fcd => Err(SimError::NotAvailable {
            kind: config.traffic.name(),
            why: "the SUMO reader and TraCI client are not in this build yet".into(),
        }),
    }
}
