//! A whole run: the world, the protocol, every tick, the report.

use crate::config::RunConfig;
use crate::metrics::TickRow;
use crate::protocols::drl::Model;
use crate::protocols::{ProtocolError, ProtocolKind};
use crate::world::{Map, TrafficSource};

use super::output::{self, RunReport};
use super::{build_world, obu_config, ProtocolFactory, SimError, Simulation, StageTimes};

/// A finished run: its report and its per-tick rows.
#[derive(Clone, Debug)]
pub struct RunResult {
    /// `metrics.json`'s content.
    pub report: RunReport,
    /// `ticks.csv`'s rows.
    pub rows: Vec<TickRow>,
    /// Wall time per stage.
    pub stages: StageTimes,
    /// What the traffic source said at its end (SUMO: how many warnings it wrote, and where),
    /// after the world's warnings from before the run.
    pub notes: Vec<String>,
}

/// Run `config` (validated here) on the world it names; `progress(done, total)` is called after
/// every tick.
pub fn run(config: &RunConfig, progress: &mut dyn FnMut(u32, u32)) -> Result<RunResult, SimError> {
    config.validate()?;
    let world = build_world(config)?;
    let mut result = run_in_world(config, &world.map, world.traffic, progress)?;
    result.notes.splice(0..0, world.warnings);
    Ok(result)
}

/// Run `config` on a given map and traffic source (the CLI's worlds, or a test's stand-ins).
pub fn run_in_world(
    config: &RunConfig,
    map: &Map,
    traffic: Box<dyn TrafficSource + '_>,
    progress: &mut dyn FnMut(u32, u32),
) -> Result<RunResult, SimError> {
    let started = std::time::Instant::now();
    let blob = match (config.protocol, &config.model) {
        (ProtocolKind::Drl, Some(path)) => Some(crate::protocols::drl::read_blob(path)?),
        (ProtocolKind::Drl, None) => return Err(ProtocolError::MissingModel.into()),
        _ => None,
    };
    let model = match (&blob, &config.model) {
        (Some(bytes), Some(path)) => Some(Model::from_blob(bytes, &path.display().to_string())?),
        _ => None,
    };
    let obu = obu_config(config);
    let factory = ProtocolFactory::new(config.protocol, config, obu, model)?;
    let mut sim = Simulation::new(map, traffic, config, factory)?;
    let total = config.ticks();
    let mut rows = Vec::with_capacity(total as usize);
    let mut ended_early = false;
    for done in 0..total {
        match sim.step()? {
            Some(row) => rows.push(row),
            None => {
                ended_early = true;
                break;
            }
        }
        progress(done + 1, total);
    }
    let wall_seconds = output::round6(started.elapsed().as_secs_f64());
    let notes = sim.finish();
    let report = RunReport {
        map: map.name.clone(),
        protocol: config.protocol.name().into(),
        traffic: sim.traffic_description(),
        seed: config.seed,
        vehicles: config.vehicles,
        sim_seconds: output::round6(f64::from(sim.ticks_done()) * crate::TICK_S),
        ended_early,
        road_users: sim.road_users(),
        metrics: sim.metrics().summary(),
        wall_seconds,
    };
    Ok(RunResult {
        report,
        rows,
        stages: sim.stage_times(),
        notes,
    })
}
