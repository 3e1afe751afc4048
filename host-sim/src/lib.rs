//! # civs-sim — the CIVS host platform
//!
//! The world the paper evaluates on, as a fast deterministic simulator: maps, traffic (built-in
//! or SUMO), roof cameras with occlusion, the paper's V2X channel, the CPM protocols (the paper's
//! baseline, ETSI's generation rules, and the DQN through the firmware itself), and the metrics.

pub mod channel;
pub mod cli;
pub mod config;
pub mod hil;
pub mod map;
pub mod metrics;
pub mod plot;
pub mod protocols;
pub mod sensors;
pub mod sim;
pub mod sumo;
pub mod traffic;
pub mod world;
