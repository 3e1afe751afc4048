//! Real traffic from SUMO: road networks, TraCI co-simulation and FCD replay.
//!
//! - [`read_net`] turns any SUMO `.net.xml` (and optionally an additional file with `<poly>` /
//!   `<poi>` shapes) into a [`Map`](crate::world::Map).
//! - [`TraciTraffic::launch`] starts `sumo` as a child process and steps it in lock-step over our
//!   own small TraCI client ([`traci`]), reading every road user through subscriptions.
//! - [`FcdTraffic::open`] replays a SUMO `--fcd-output` trace, streamed one timestep at a time.
//! - [`find_sumo`] locates the installation (`SUMO_HOME`, `sumo` on `PATH`, or the `eclipse-sumo`
//!   Python wheel).
//!
//! Both traffic sources hand SUMO's raw states to one [`agents::AgentTracker`], so ids, road-user
//! classes, sizes and the coordinate conversion ([`coords::sumo_to_world`]) are identical for a
//! live run and for its trace.

pub mod agents;
pub mod coords;
pub mod cosim;
mod error;
pub mod fcd;
pub mod install;
pub mod net;
pub mod occluders;
pub mod poly;
mod process;
pub mod traci;
pub mod trips;
mod xml;

pub use cosim::{SumoOptions, TraciTraffic};
pub use error::SumoError;
pub use fcd::{FcdOptions, FcdTraffic};
pub use install::{find_sumo, SumoInstall};
pub use net::read_net;
pub use trips::TripSpec;
