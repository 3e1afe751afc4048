//! # civs-sim — the CIVS host platform
//!
//! The world the paper evaluates on, as a fast deterministic simulator: maps, traffic (built-in
//! or SUMO), roof cameras with occlusion, the paper's V2X channel, the CPM protocols (the paper's
//! baseline, ETSI's generation rules, and the DQN through the firmware itself), and the metrics.

/// The simulation's tick, seconds: the firmware's [`civs_firmware::config::TICK_MS`].
pub const TICK_S: f64 = civs_firmware::config::TICK_MS as f64 / 1000.0;

mod bench_cmd;
pub mod channel;
pub mod cli;
pub mod config;
pub mod console;
pub mod env;
pub mod hil;
pub mod ids;
pub mod map;
pub mod metrics;
pub mod plot;
pub mod protocols;
pub mod reproduce;
pub mod run_args;
pub mod sensors;
pub mod sim;
pub mod sumo;
pub mod tick;
pub mod traffic;
#[cfg(feature = "train")]
pub mod train_cmd;
pub mod world;
