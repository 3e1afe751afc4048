//! What a run writes: `metrics.json`, `ticks.csv` and `config.toml`.
//!
//! `metrics.json` has a fixed key order ([`RunReport`]'s fields), numbers rounded to six decimals,
//! and `wall_seconds` as its only run-to-run varying key (last). It is written to a temporary
//! file and renamed into place, and only after a successful run, so a `metrics.json` is always a
//! complete run's.

use std::io::Write;
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::config::RunConfig;
use crate::metrics::{MetricsSummary, TickRow};
use crate::world::AgentKind;

/// Round to six decimals, the precision of `metrics.json`.
pub(crate) fn round6(x: f64) -> f64 {
    (x * 1e6).round() / 1e6
}

/// The content of `metrics.json`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RunReport {
    /// Map name.
    pub map: String,
    /// Protocol name.
    pub protocol: String,
    /// Traffic source, as it describes itself.
    pub traffic: String,
    /// Run seed.
    pub seed: u64,
    /// Connected vehicles configured.
    pub vehicles: usize,
    /// Simulated seconds (ticks × 0.1 s; less than configured if the traffic source ended).
    pub sim_seconds: f64,
    /// Whether the traffic source ended before the configured duration.
    pub ended_early: bool,
    /// The road users that took part (in at least one tick), by kind: the mix simulated.
    pub road_users: RoadUsers,
    /// The metrics (flattened into this object).
    #[serde(flatten)]
    pub metrics: MetricsSummary,
    /// Wall-clock seconds the run took (the only key that varies between identical runs).
    pub wall_seconds: f64,
}

/// Road users by kind, each counted once however many ticks it took part in (`road_users` in
/// `metrics.json`). A class the traffic source left out (a SUMO network without room for it)
/// shows as 0.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct RoadUsers {
    /// Connected cars.
    pub connected_cars: u64,
    /// Cars without V2X.
    pub cars: u64,
    /// Buses.
    pub buses: u64,
    /// Trucks.
    pub trucks: u64,
    /// Bicycles.
    pub bicycles: u64,
    /// Pedestrians.
    pub pedestrians: u64,
}

impl RoadUsers {
    /// Count one more road user of `kind`.
    pub fn count(&mut self, kind: AgentKind) {
        *match kind {
            AgentKind::ConnectedCar => &mut self.connected_cars,
            AgentKind::Car => &mut self.cars,
            AgentKind::Bus => &mut self.buses,
            AgentKind::Truck => &mut self.trucks,
            AgentKind::Bicycle => &mut self.bicycles,
            AgentKind::Pedestrian => &mut self.pedestrians,
        } += 1;
    }
}

/// Why the outputs could not be written.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    /// A file could not be created or written.
    #[error("cannot write {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A value could not be serialised.
    #[error("cannot serialise {what}: {message}")]
    Serialise {
        /// Which file.
        what: &'static str,
        /// The serialiser's message.
        message: String,
    },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> OutputError + '_ {
    move |source| OutputError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Write `bytes` to `path` through a temporary file in the same directory and a rename.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), OutputError> {
    let tmp = path.with_extension("tmp");
    let mut file = std::fs::File::create(&tmp).map_err(io(&tmp))?;
    file.write_all(bytes).map_err(io(&tmp))?;
    file.sync_all().map_err(io(&tmp))?;
    std::fs::rename(&tmp, path).map_err(io(path))
}

/// `metrics.json`'s text.
pub fn report_json(report: &RunReport) -> Result<String, OutputError> {
    let mut text = serde_json::to_string_pretty(report).map_err(|e| OutputError::Serialise {
        what: "metrics.json",
        message: e.to_string(),
    })?;
    text.push('\n');
    Ok(text)
}

/// Write `ticks.csv` and `config.toml`, then `metrics.json` last, into `dir` (created).
pub fn write_outputs(
    dir: &Path,
    config: &RunConfig,
    rows: &[TickRow],
    report: &RunReport,
) -> Result<(), OutputError> {
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let ticks = dir.join("ticks.csv");
    let mut writer = csv::Writer::from_writer(Vec::new());
    for row in rows {
        writer.serialize(row).map_err(|e| OutputError::Serialise {
            what: "ticks.csv",
            message: e.to_string(),
        })?;
    }
    let csv_bytes = writer.into_inner().map_err(|e| OutputError::Serialise {
        what: "ticks.csv",
        message: e.to_string(),
    })?;
    write_atomically(&ticks, &csv_bytes)?;
    let toml_text = config.to_toml().map_err(|e| OutputError::Serialise {
        what: "config.toml",
        message: e.to_string(),
    })?;
    write_atomically(&dir.join("config.toml"), toml_text.as_bytes())?;
    write_atomically(&dir.join("metrics.json"), report_json(report)?.as_bytes())
}
