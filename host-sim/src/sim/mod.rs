//! The simulation loop: one 100 ms tick at a time.
//!
//! 1. the traffic source steps (any [`TrafficSource`]: built-in, SUMO, FCD);
//! 2. the sensing world indexes the tick's road users;
//! 3. every connected vehicle senses (in parallel; its RNG is a function of (seed, tick, vehicle)
//!    only, [`sensing_rng`](crate::sensors::sensing_rng), so the result does not depend on
//!    threads);
//! 4. every connected vehicle's protocol decides on what its OBU knows (in parallel, each with its
//!    own memory): its detections, the BSMs and CPMs delivered to it in the previous tick;
//! 5. the tick's [`TickRecord`](crate::tick::TickRecord) is built: the connected vehicles as
//!    stations, what each detected, its ψ and CPM, and every message (a BSM from every station,
//!    then its CPM);
//! 6. the channel carries the record's messages (draws counter-based);
//! 7. deliveries become the receivers' messages of the next tick, the metrics account the record
//!    with the channel's outcome, and (in training) the rewards are computed from the same.
//!
//! A vehicle that leaves the traffic drops out: its protocol memory, inbox and knowledge go.
//!
//! Files: `front.rs` (steps 1–3), `back.rs` (4–7), `inbox.rs` (the deliveries into inboxes),
//! `obu.rs` (what an OBU is handed), `reward.rs` (Eq. 6–7), `stages.rs` (timing), and
//! `run.rs`/`output.rs`/`scenario.rs`/`factory.rs` around the loop.

mod back;
mod factory;
mod front;
mod inbox;
mod obu;
mod output;
pub mod reward;
mod run;
mod scenario;
mod stages;

pub use factory::{CustomFactory, ProtocolFactory};
pub use obu::obu_config;
pub use output::{write_outputs, OutputDir, OutputError, RoadUsers, RunReport, LOCK_FILE};
pub use reward::RewardConfig;
pub use run::{run, run_in_world, NothingSimulated, RunResult};
pub use scenario::{build_world, build_world_at, sumo_options, trip_spec, World, SUMO_LOG};
pub use stages::StageTimes;

use civs_model::env::Agent as Learning;

use crate::channel::Channel;
use crate::config::RunConfig;
use crate::ids::IdSet;
use crate::metrics::{Metrics, TickRow};
use crate::protocols::learner::Learner;
use crate::protocols::{Protocol, ProtocolError};
use crate::sensors::SensingWorld;
use crate::world::{Map, TrafficError, TrafficSource};

use back::Back;
use front::{Front, Sensed};

/// Why a run failed.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The configuration was refused.
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
    /// A protocol could not be built (bad ETSI parameter, unreadable or refused model).
    #[error(transparent)]
    Protocol(#[from] ProtocolError),
    /// The map or traffic source could not be built.
    #[error("{0}")]
    World(String),
    /// A part of the world (map, traffic model, SUMO network or process, routes, FCD trace)
    /// could not be built; its error is the source.
    #[error("{what}: {source}")]
    WorldPart {
        /// What was being built.
        what: String,
        /// Why it failed.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync + 'static>,
    },
    /// A traffic source is not available in this build.
    #[error("--traffic {kind} is not available: {why}")]
    NotAvailable {
        /// The traffic kind.
        kind: &'static str,
        /// Why.
        why: String,
    },
    /// The traffic source failed during the run.
    #[error("traffic failed at tick {tick}: {source}")]
    Traffic {
        /// The tick.
        tick: u32,
        /// The source's error.
        source: TrafficError,
    },
    /// The channel refused its configuration.
    #[error(transparent)]
    Channel(#[from] crate::channel::ChannelConfigError),
    /// Vehicles are learners but the tick was stepped without a learner to act for them.
    #[error(
        "the vehicles wait for a learner's actions: step with Simulation::step_with(Some(agent))"
    )]
    NoLearner,
    /// The learner answered with a different number of actions than vehicles observed.
    #[error("the learner gave {given} actions for {observed} observed vehicles at tick {tick}")]
    Actions {
        /// The tick.
        tick: u32,
        /// Observations handed over.
        observed: usize,
        /// Actions returned.
        given: usize,
    },
    /// The run ended with nothing, or no connected vehicle, simulated.
    #[error(transparent)]
    NothingSimulated(#[from] run::NothingSimulated),
}

/// What decides a vehicle's CPM: a protocol, or (in training) the learner through its OBU state.
pub(crate) enum Brain<'a> {
    /// A protocol deciding on its own.
    Protocol(Box<dyn Protocol + 'a>),
    /// The learner's action on the firmware's state (boxed: the window is a few hundred bytes).
    Learner(Box<Learner>),
}

impl Brain<'_> {
    fn reads_received_messages(&self) -> bool {
        match self {
            Brain::Protocol(p) => p.reads_received_messages(),
            Brain::Learner(_) => true,
        }
    }
}

/// A running simulation.
///
/// A tick's protocols, channel, inbox deliveries and metrics run alongside the next tick's
/// traffic and cameras (which depend on none of them), so the cores have work while either side
/// is serial; the results are those of running them one after the other.
pub struct Simulation<'a> {
    front: Front<'a>,
    back: Back<'a>,
    tick: u32,
    /// Ticks of the run: the tick after the last is not sensed ahead.
    ticks: u32,
    stages: StageTimes,
    /// The next tick's traffic and cameras, when already computed.
    ahead: Option<Result<Option<Sensed>, SimError>>,
    /// Every road user seen so far, and their count by kind.
    seen: IdSet<u32>,
    road_users: RoadUsers,
}

impl<'a> Simulation<'a> {
    /// A simulation of `traffic` on `map` with the run's sensing, channel and metric settings.
    pub fn new(
        map: &Map,
        traffic: Box<dyn TrafficSource + 'a>,
        config: &RunConfig,
        factory: ProtocolFactory<'a>,
    ) -> Result<Self, SimError> {
        let channel = Channel::new(config.channel, config.seed)?;
        let obu = obu_config(config);
        Ok(Simulation {
            front: Front {
                traffic,
                sensing: SensingWorld::new(map),
                cameras: config.sensors.clone(),
                seed: config.seed,
            },
            back: Back::new(channel, obu, factory, Metrics::new(config.metrics)),
            tick: 0,
            ticks: config.ticks(),
            stages: StageTimes::default(),
            ahead: None,
            seen: IdSet::default(),
            road_users: RoadUsers::default(),
        })
    }

    /// Compute every Transmit's reward with `reward` and hand it to the learner
    /// ([`Simulation::step_with`]).
    pub fn with_rewards(mut self, reward: RewardConfig) -> Self {
        self.back.reward = Some(reward);
        self
    }

    /// The road users seen so far (in at least one tick), by kind.
    pub fn road_users(&self) -> RoadUsers {
        self.road_users
    }

    /// End the traffic source after the last tick; what it has to say (see
    /// [`TrafficSource::finish`]).
    pub fn finish(&mut self) -> Vec<String> {
        self.front.traffic.finish()
    }

    /// The traffic source's description.
    pub fn traffic_description(&self) -> String {
        self.front.traffic.describe()
    }

    /// The metrics so far.
    pub fn metrics(&self) -> &Metrics {
        &self.back.metrics
    }

    /// Wall time per stage so far.
    pub fn stage_times(&self) -> StageTimes {
        self.stages
    }

    /// Ticks simulated so far.
    pub fn ticks_done(&self) -> u32 {
        self.tick
    }

    /// Simulate one tick with the vehicles' own protocols. `Ok(None)` when the traffic source
    /// ended (end of an FCD trace).
    pub fn step(&mut self) -> Result<Option<TickRow>, SimError> {
        self.step_with(None)
    }

    /// Simulate one tick; vehicles built as learners ([`ProtocolFactory::Learner`]) take their
    /// actions from `learning`, which then receives their rewards. The one tick function of the
    /// workspace: `civs simulate` calls it without a learner, training with one.
    pub fn step_with(
        &mut self,
        learning: Option<&mut (dyn Learning + '_)>,
    ) -> Result<Option<TickRow>, SimError> {
        let t = self.tick;
        let sensed = match self.ahead.take() {
            Some(ahead) => ahead?,
            None => self.front.sense(t, &mut self.stages)?,
        };
        let Some(Sensed { agents, detections }) = sensed else {
            return Ok(None);
        };
        for a in &agents {
            if self.seen.insert(a.id) {
                self.road_users.count(a.kind);
            }
        }
        // This tick's protocols, channel and metrics, and meanwhile the next tick's traffic and
        // cameras (which need none of them).
        let (front, back, more) = (&mut self.front, &mut self.back, t + 1 < self.ticks);
        let (mut row, mut back_stages) = (None, StageTimes::default());
        let mut ahead_stages = StageTimes::default();
        let ahead = rayon::in_place_scope(|scope| {
            scope.spawn(|_| {
                row = Some(back.tick(t, &agents, detections, &mut back_stages, learning))
            });
            more.then(|| front.sense(t + 1, &mut ahead_stages))
        });
        self.stages += back_stages;
        self.stages += ahead_stages;
        self.ahead = ahead;
        self.tick += 1;
        row.transpose()
    }
}

#[cfg(test)]
mod tests;
