//! Real traffic from SUMO: road networks, TraCI co-simulation and FCD replay.
//!
//! - [`read_net`] turns any SUMO `.net.xml` (and optionally an additional file with `<poly>` /
//!   `<poi>` shapes) into a [`Map`](crate::world::Map).
//! - [`TraciTraffic::launch`] starts `sumo` as a child process and steps it over our own small
//!   TraCI client ([`traci`]), reading every road user through subscriptions; SUMO runs up to
//!   [`SumoOptions::ahead`] ticks ahead of the simulation (or in lock-step, with the same agents).
//! - [`FcdTraffic::open`] replays a SUMO `--fcd-output` trace, streamed one timestep at a time.
//! - [`clean_up_on_signals`] makes SIGINT, SIGTERM and SIGHUP kill and reap the SUMO children and
//!   remove their generated trips before the process ends.
//! - Every file may be gzip-compressed (`.net.xml.gz`, an FCD trace `.xml.gz`).
//! - [`find_sumo`] locates the installation (`SUMO_HOME`, `sumo` on `PATH`, or the `eclipse-sumo`
//!   Python wheel).
//!
//! Both traffic sources hand SUMO's raw states to one [`agents::AgentTracker`], so ids, road-user
//! classes, sizes and the coordinate conversion ([`coords::sumo_to_world`]) are identical for a
//! live run and for its trace: step *k* of [`TraciTraffic`] and timestep *k* of the trace that
//! SUMO writes with `--fcd-output` for the same scenario give the same agents — to the decimals
//! the trace has: write it with `--precision 6` (SUMO's default is 2 decimals, up to 5 mm off;
//! tested with `--precision 6` in `tests/sumo_traci.rs`).
//!
//! ```no_run
//! use std::path::Path;
//! use civs_sim::sumo::{read_net, FcdOptions, FcdTraffic, SumoOptions, TraciTraffic};
//! use civs_sim::world::TrafficSource;
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let net = Path::new("grid.net.xml");
//! let map = read_net(net, None)?; // or Some(Path::new("buildings.poly.xml"))
//!
//! // Live: SUMO drives 50 random connected cars (or set `opts.routes`).
//! let mut opts = SumoOptions::new(net);
//! opts.trips.connected = 50;
//! opts.seed = 7;
//! let mut live = TraciTraffic::launch(&opts)?;
//! let agents = live.step(0.1)?;
//!
//! // Replay: a trace of `sumo ... --step-length 0.1 --fcd-output trace.xml --precision 6`.
//! let types = FcdOptions::with_route_files(&["my.rou.xml"])?;
//! let mut replay = FcdTraffic::open(Path::new("trace.xml"), &types)?;
//! let agents = replay.step(0.1)?;
//! # let _ = (map, agents);
//! # Ok(())
//! # }
//! ```

pub mod agents;
pub(crate) mod cleanup;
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

pub use cleanup::clean_up_on_signals;
pub use cosim::{SumoOptions, TraciTraffic, DEFAULT_AHEAD};
pub use error::SumoError;
pub use fcd::{FcdOptions, FcdTraffic};
pub use install::{find_sumo, SumoInstall};
pub use net::read_net;
/// SUMO started as the co-simulation starts it (environment, stderr drained), for `civs bench`.
pub(crate) use process::spawn as spawn_sumo;
pub use trips::TripSpec;
