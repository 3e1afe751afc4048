//! A whole run: the world, the protocol, every tick, the report.

use crate::config::{RunConfig, TrafficKind};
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
    let road_users = sim.road_users();
    let report = RunReport {
        map: map.name.clone(),
        protocol: config.protocol.name().into(),
        traffic: sim.traffic_description(),
        seed: config.seed,
        vehicles: road_users.connected_cars,
        vehicles_configured: config.vehicles,
        sim_seconds: output::round6(f64::from(sim.ticks_done()) * crate::TICK_S),
        ended_early,
        road_users,
        metrics: sim.metrics().summary(),
        wall_seconds,
    };
    check_simulated(config, &report)?;
    Ok(RunResult {
        report,
        rows,
        stages: sim.stage_times(),
        notes,
    })
}

/// Why a run that went to its end is no result: nothing, or no connected vehicle, was simulated.
/// Each message says what to change.
#[derive(Debug, thiserror::Error)]
pub enum NothingSimulated {
    /// The traffic source ended before the first tick.
    #[error("nothing was simulated: {traffic} ended before the first tick; {hint}")]
    NoTicks {
        /// The traffic source's description.
        traffic: String,
        /// What to do.
        hint: String,
    },
    /// Ticks ran, but no connected vehicle took part in any of them: every metric is undefined.
    #[error(
        "no connected vehicle took part in the {seconds} s simulated ({traffic}), so every metric \
         would be null; {hint}"
    )]
    NoConnectedVehicles {
        /// Seconds simulated.
        seconds: f64,
        /// The traffic source's description.
        traffic: String,
        /// What to do.
        hint: String,
    },
}

/// Refuse a finished run in which nothing, or no connected vehicle, was simulated (the built-in
/// traffic always has `vehicles` ≥ 1 connected cars; SUMO routes or an FCD trace may have none).
fn check_simulated(config: &RunConfig, report: &RunReport) -> Result<(), NothingSimulated> {
    let path = |p: &Option<std::path::PathBuf>| {
        p.as_deref()
            .map_or_else(|| "(none)".into(), |p| p.display().to_string())
    };
    if report.sim_seconds == 0.0 {
        let hint = match config.traffic {
            TrafficKind::Fcd => format!(
                "the FCD trace {} has no <timestep> inside its <fcd-export>: write it with sumo \
                 --fcd-output on a scenario with traffic",
                path(&config.fcd)
            ),
            _ => "give a traffic source with road users from its first step".into(),
        };
        return Err(NothingSimulated::NoTicks {
            traffic: report.traffic.clone(),
            hint,
        });
    }
    if report.road_users.connected_cars == 0 {
        let hint = match (config.traffic, &config.routes) {
            (TrafficKind::Sumo, Some(_)) => format!(
                "the routes {} have no car that departs within the run (vClass passenger — SUMO's \
                 default — or another car class: private, taxi, hov, evehicle, emergency, …): \
                 add some, give a longer --duration, or leave out --routes to have random trips \
                 generated for --vehicles cars",
                path(&config.routes)
            ),
            (TrafficKind::Sumo, None) => {
                "none of the generated trips could depart (see sumo.log in the output folder)"
                    .into()
            }
            (TrafficKind::Fcd, _) => format!(
                "the FCD trace {} has no car (vClass passenger or another car class, by its \
                 type; give the scenario's routes with --routes for its <vType>s)",
                path(&config.fcd)
            ),
            (TrafficKind::Builtin, _) => "give --vehicles 1 or more".into(),
        };
        return Err(NothingSimulated::NoConnectedVehicles {
            seconds: report.sim_seconds,
            traffic: report.traffic.clone(),
            hint,
        });
    }
    Ok(())
}
