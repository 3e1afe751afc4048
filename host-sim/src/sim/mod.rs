//! The simulation loop: one 100 ms tick at a time.
//!
//! 1. the traffic source steps (any [`TrafficSource`]: built-in, SUMO, FCD);
//! 2. the sensing world indexes the tick's road users;
//! 3. every connected vehicle senses (in parallel; its RNG is a function of (seed, tick, vehicle)
//!    only, [`sensing_rng`], so the result does not depend on threads);
//! 4. every connected vehicle's protocol decides on what its OBU knows (in parallel, each with its
//!    own memory): its detections, the BSMs and CPMs delivered to it in the previous tick;
//! 5. the channel carries a BSM from every connected vehicle and the CPMs (draws counter-based);
//! 6. deliveries become the receivers' messages of the next tick, and the metrics account the tick.
//!
//! A vehicle that leaves the traffic drops out: its protocol memory, inbox and knowledge go.

mod factory;
mod output;
pub mod reward;
mod run;
mod scenario;

pub use factory::{CustomFactory, ProtocolFactory};
pub use output::{write_outputs, OutputDir, OutputError, RoadUsers, RunReport, LOCK_FILE};
pub use reward::RewardConfig;
pub use run::{run, run_in_world, NothingSimulated, RunResult};
pub use scenario::{build_world, build_world_at, trip_spec, World, SUMO_LOG};

use std::time::{Duration, Instant};

use civs_firmware::config::{ObuConfig, MAX_OBJECTS};
use civs_firmware::congestion;
use civs_firmware::messages::{Bsm, Cpm};
use civs_firmware::policy::Action;
use civs_model::env::{Agent as Learning, Feedback, Observation};
use rayon::prelude::*;

use crate::channel::{Channel, MessageKind, Station, TickOutcome, Transmission};
use crate::config::RunConfig;
use crate::ids::{IdMap, IdSet};
use crate::metrics::{MessageReceptions, Metrics, SentCpm, TickInput, TickRow, VehicleTick};
use crate::protocols::learner::Learner;
use crate::protocols::{ObuView, Protocol, ProtocolError};
use crate::sensors::{sensing_rng, CameraConfig, Detection, SensingWorld, Truth};
use crate::world::{Agent, AgentKind, Map, TrafficError, TrafficSource};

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
    #[error("{0}")]
    Channel(String),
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

/// One connected vehicle's state between ticks.
struct Vehicle<'a> {
    id: u32,
    brain: Brain<'a>,
    /// The last tick its cameras detected each road user (for the reward's φ; training only).
    last_detected: reward::LastDetected,
    /// Messages delivered to it last tick (filled only if the protocol reads them).
    bsms: Vec<Bsm>,
    cpms: Vec<Cpm>,
    /// Bits it received last tick from other stations (for ψ).
    received_bits: u64,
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

/// The OBUs, the channel and the metrics: everything a tick does once its cameras have sensed.
struct Back<'a> {
    channel: Channel,
    obu: ObuConfig,
    factory: ProtocolFactory<'a>,
    vehicles: Vec<Vehicle<'a>>,
    metrics: Metrics,
    /// The channel's outcome of the tick, kept to reuse its allocations.
    channel_outcome: TickOutcome,
    /// The reward's weights, when a learner is trained.
    reward: Option<RewardConfig>,
}

/// The traffic source and the cameras: everything a tick needs before the protocols decide.
struct Front<'a> {
    traffic: Box<dyn TrafficSource + 'a>,
    sensing: SensingWorld,
    cameras: CameraConfig,
    seed: u64,
}

/// One tick's road users and what the connected vehicles' cameras detect.
struct Sensed {
    agents: Vec<Agent>,
    /// Per connected vehicle, in the order of `agents`.
    detections: Vec<Vec<Detection>>,
}

impl Front<'_> {
    /// Tick `t`'s traffic step and cameras; `Ok(None)` when the traffic source ended.
    fn sense(&mut self, t: u32, stages: &mut StageTimes) -> Result<Option<Sensed>, SimError> {
        let mut clock = Instant::now();
        let agents: Vec<Agent> = match self.traffic.step(crate::TICK_S as f32) {
            Ok(agents) => agents.to_vec(),
            Err(TrafficError::Ended { .. }) => return Ok(None),
            Err(source) => return Err(SimError::Traffic { tick: t, source }),
        };
        stages.traffic += lap(&mut clock);
        self.sensing.update(&agents);
        let (sensing, cameras, seed) = (&self.sensing, &self.cameras, self.seed);
        // Pieces of at most 8 road users: the core that finishes the tick's channel and metrics
        // first finds sensing left to take (CPU use 192% → 198% at 200 vehicles).
        let detections = agents
            .par_iter()
            .with_max_len(8)
            .filter(|a| a.kind == AgentKind::ConnectedCar)
            .map(|ego| {
                let mut rng = sensing_rng(seed, t, ego.id);
                let mut detections = sensing.sense(ego, cameras, &mut rng);
                // Stable: equal distances keep the sensor's order.
                detections.sort_by(|a, b| a.distance_m.total_cmp(&b.distance_m));
                detections.truncate(MAX_OBJECTS);
                detections
            })
            .collect();
        stages.sensing += lap(&mut clock);
        Ok(Some(Sensed { agents, detections }))
    }
}

/// Wall time spent in each stage of the loop (for `civs bench sim`; never in `metrics.json`).
/// A tick's protocols, channel and metrics run alongside the next tick's traffic and sensing:
/// their times overlap, and the stages add up to more than the run's wall time.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StageTimes {
    /// Traffic source steps.
    pub traffic: Duration,
    /// Sensing-world updates and every vehicle's cameras.
    pub sensing: Duration,
    /// Protocol decisions.
    pub protocols: Duration,
    /// Message assembly and the channel.
    pub channel: Duration,
    /// Deliveries into inboxes and the metrics.
    pub metrics: Duration,
}

impl std::ops::AddAssign for StageTimes {
    fn add_assign(&mut self, other: StageTimes) {
        self.traffic += other.traffic;
        self.sensing += other.sensing;
        self.protocols += other.protocols;
        self.channel += other.channel;
        self.metrics += other.metrics;
    }
}

/// The time since `clock`, restarting it.
fn lap(clock: &mut Instant) -> Duration {
    let now = Instant::now();
    let elapsed = now - *clock;
    *clock = now;
    elapsed
}

/// What one vehicle did this tick.
struct Decided {
    detections: Vec<Detection>,
    cpm: Option<Cpm>,
    psi: u8,
    /// The learner's action, for a learner's vehicle.
    action: Option<Action>,
}

/// This tick's messages: what goes on the channel, and the CPMs as the metrics count them.
pub(crate) struct Outgoing {
    tx: Vec<Transmission>,
    /// Per transmission: the index of its CPM in `cpms` (`None` for BSMs).
    tx_cpm: Vec<Option<usize>>,
    /// Per transmission: the sender's index among the connected vehicles.
    tx_from: Vec<usize>,
    cpms: Vec<SentCpm>,
}

impl<'a> Simulation<'a> {
    /// A simulation of `traffic` on `map` with the run's sensing, channel and metric settings.
    pub fn new(
        map: &Map,
        traffic: Box<dyn TrafficSource + 'a>,
        config: &RunConfig,
        factory: ProtocolFactory<'a>,
    ) -> Result<Self, SimError> {
        let channel = Channel::new(config.channel, config.seed)
            .map_err(|e| SimError::Channel(e.to_string()))?;
        let obu = obu_config(config);
        Ok(Simulation {
            front: Front {
                traffic,
                sensing: SensingWorld::new(map),
                cameras: config.sensors.clone(),
                seed: config.seed,
            },
            back: Back {
                channel,
                obu,
                factory,
                vehicles: Vec::new(),
                metrics: Metrics::new(config.metrics),
                channel_outcome: TickOutcome::default(),
                reward: None,
            },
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

impl<'a> Back<'a> {
    /// Tick `t` once sensed: the protocols decide, the channel carries the messages, the inboxes
    /// fill for the next tick, and the metrics account it.
    fn tick(
        &mut self,
        t: u32,
        agents: &[Agent],
        detections: Vec<Vec<Detection>>,
        stages: &mut StageTimes,
        learning: Option<&mut (dyn Learning + '_)>,
    ) -> Result<TickRow, SimError> {
        let mut learning = learning;
        let mut clock = Instant::now();
        let connected: Vec<&Agent> = agents
            .iter()
            .filter(|a| a.kind == AgentKind::ConnectedCar)
            .collect();
        self.align_vehicles(&connected);
        let decided = self.decide_all(t, &connected, detections, learning.as_deref_mut())?;
        stages.protocols += lap(&mut clock);

        let outgoing = self.transmissions(&connected, &decided);
        let stations: Vec<Station> = connected
            .iter()
            .map(|a| Station {
                id: a.id,
                position: (a.pose.x, a.pose.y),
            })
            .collect();
        // Reused across ticks: the deliveries of a dense tick are megabytes.
        let outcome = &mut self.channel_outcome;
        self.channel.tick_into(t, &outgoing.tx, &stations, outcome);
        stages.channel += lap(&mut clock);

        let messages = messages(&outgoing, outcome);
        Self::deliver(
            &mut self.vehicles,
            t,
            &connected,
            &decided,
            &outgoing,
            &messages,
            &outcome.received_bits,
        );
        let vehicle_ticks = vehicle_ticks(&connected, &decided);
        let station_ids: Vec<u32> = stations.iter().map(|s| s.id).collect();
        let row = self.metrics.record_tick(&TickInput {
            tick: t,
            agents,
            vehicles: &vehicle_ticks,
            cpms: &outgoing.cpms,
            messages: &messages,
            stations: &station_ids,
            channel_load: outcome.mean_load,
        });
        if let (Some(learning), Some(cfg)) = (learning, self.reward) {
            let feedback = self.feedback(&cfg, t, &decided, &vehicle_ticks, &outgoing);
            learning.feedback(t, &feedback);
        }
        stages.metrics += lap(&mut clock);
        Ok(row)
    }

    /// The learners' rewards of tick `t`, one per vehicle that took a learner's action, in
    /// vehicle order (the order of the tick's observations).
    fn feedback(
        &mut self,
        cfg: &RewardConfig,
        t: u32,
        decided: &[Decided],
        vehicle_ticks: &[VehicleTick],
        outgoing: &Outgoing,
    ) -> Vec<Feedback> {
        let mut memories: Vec<&mut reward::LastDetected> = self
            .vehicles
            .iter_mut()
            .map(|v| &mut v.last_detected)
            .collect();
        reward::note_detections(cfg, t, vehicle_ticks, &mut memories);
        let memories: Vec<&reward::LastDetected> =
            self.vehicles.iter().map(|v| &v.last_detected).collect();
        let rewards = reward::rewards(
            cfg,
            t,
            vehicle_ticks,
            &memories,
            outgoing,
            &self.channel_outcome,
        );
        (decided.iter().zip(vehicle_ticks).zip(rewards))
            .filter_map(|((d, v), reward)| {
                d.action.map(|action| Feedback {
                    vehicle: v.id,
                    action,
                    reward,
                })
            })
            .collect()
    }

    /// Every connected vehicle's decision on what its OBU knows, in parallel: a protocol decides
    /// at once; a learner's vehicle hands its state to `learning`, which chooses every learner's
    /// action in one call, and then sends the firmware's CPM on a Transmit.
    fn decide_all(
        &mut self,
        t: u32,
        connected: &[&Agent],
        sensed: Vec<Vec<Detection>>,
        learning: Option<&mut (dyn Learning + '_)>,
    ) -> Result<Vec<Decided>, SimError> {
        let obu = &self.obu;
        let mut decided: Vec<(Decided, Option<Observation>)> = self
            .vehicles
            .par_iter_mut()
            .zip(connected.par_iter())
            .zip(sensed)
            .map(|((vehicle, ego), detections)| {
                let objects: Vec<_> = detections.iter().map(|d| d.object).collect();
                let psi = psi_level(obu, vehicle.received_bits);
                let Vehicle {
                    brain, bsms, cpms, ..
                } = vehicle;
                let view = ObuView {
                    tick: t,
                    own: own_bsm(ego, t),
                    detections: &objects,
                    received_bsms: bsms,
                    received_cpms: cpms,
                };
                let (cpm, observed) = match brain {
                    Brain::Protocol(p) => (p.decide(&view), None),
                    Brain::Learner(l) => {
                        let state = l.observe(&view);
                        let observation = Observation {
                            vehicle: ego.id,
                            state,
                        };
                        (None, Some(observation))
                    }
                };
                let d = Decided {
                    detections,
                    cpm,
                    psi,
                    action: None,
                };
                (d, observed)
            })
            .collect();
        let observations: Vec<Observation> = decided.iter().filter_map(|(_, o)| *o).collect();
        if !observations.is_empty() {
            let learning = learning.ok_or(SimError::NoLearner)?;
            let mut actions = Vec::with_capacity(observations.len());
            learning.act(t, &observations, &mut actions);
            if actions.len() != observations.len() {
                return Err(SimError::Actions {
                    tick: t,
                    observed: observations.len(),
                    given: actions.len(),
                });
            }
            let learners = (decided.iter_mut().zip(&self.vehicles).zip(connected))
                .filter(|(((_, o), _), _)| o.is_some());
            for ((((d, _), vehicle), ego), &action) in learners.zip(&actions) {
                let objects: Vec<_> = d.detections.iter().map(|d| d.object).collect();
                let view = ObuView {
                    tick: t,
                    own: own_bsm(ego, t),
                    detections: &objects,
                    received_bsms: &vehicle.bsms,
                    received_cpms: &vehicle.cpms,
                };
                d.cpm = Learner::act(&view, action);
                d.action = Some(action);
            }
        }
        Ok(decided.into_iter().map(|(d, _)| d).collect())
    }

    /// Every connected vehicle's BSM, then its CPM if it sends one, in vehicle order.
    fn transmissions(&self, connected: &[&Agent], decided: &[Decided]) -> Outgoing {
        let mut out = Outgoing {
            tx: Vec::with_capacity(connected.len() * 2),
            tx_cpm: Vec::with_capacity(connected.len() * 2),
            tx_from: Vec::with_capacity(connected.len() * 2),
            cpms: Vec::new(),
        };
        let bsm_bits = self.obu.bsm_bytes * 8;
        for (from, (ego, d)) in connected.iter().zip(decided).enumerate() {
            let position = (ego.pose.x, ego.pose.y);
            out.tx.push(Transmission {
                sender: ego.id,
                position,
                kind: MessageKind::Bsm,
                bits: bsm_bits,
            });
            out.tx_cpm.push(None);
            out.tx_from.push(from);
            if let Some(cpm) = &d.cpm {
                let bytes = cpm.size_bytes(&self.obu);
                out.tx.push(Transmission {
                    sender: ego.id,
                    position,
                    kind: MessageKind::Cpm,
                    bits: bytes * 8,
                });
                out.tx_cpm.push(Some(out.cpms.len()));
                out.tx_from.push(from);
                out.cpms.push(SentCpm {
                    sender: ego.id,
                    bytes,
                    objects: cpm.objects.len() as u32,
                    agents: truth_of(cpm, &d.detections),
                });
            }
        }
        out
    }

    /// Turn the channel's deliveries into next tick's inboxes: the bits each vehicle received
    /// (for ψ) and, for protocols that read them, the messages.
    fn deliver(
        vehicles: &mut [Vehicle<'_>],
        t: u32,
        connected: &[&Agent],
        decided: &[Decided],
        outgoing: &Outgoing,
        messages: &[MessageReceptions<'_>],
        received_bits: &[u64],
    ) {
        // The stations given to the channel are the connected vehicles, in order.
        for (i, v) in vehicles.iter_mut().enumerate() {
            v.bsms.clear();
            v.received_bits = received_bits.get(i).copied().unwrap_or(0);
        }
        let reads: Vec<bool> = vehicles
            .iter()
            .map(|v| v.brain.reads_received_messages())
            .collect();
        if !reads.iter().any(|&r| r) {
            vehicles.iter_mut().for_each(|v| v.cpms.clear());
            return;
        }
        // Which transmissions each receiver gets, in transmission order (serial and cheap); then
        // the receivers copy theirs in parallel (a CPM is kilobytes, and hundreds arrive).
        let mut inboxes: Vec<Vec<u32>> = vec![Vec::new(); vehicles.len()];
        for (tx_index, (message, group)) in outgoing.tx.iter().zip(messages).enumerate() {
            for delivery in group.receptions {
                if !delivery.delivered() {
                    continue;
                }
                // The stations given to the channel are the connected vehicles, in order.
                let rx = delivery.station() as usize;
                if !reads.get(rx).copied().unwrap_or(false)
                    || connected.get(rx).is_none_or(|a| a.id == message.sender)
                {
                    continue;
                }
                inboxes[rx].push(tx_index as u32);
            }
        }
        let fill = |(receiver, inbox): (&mut Vehicle<'_>, Vec<u32>)| {
            // Last tick's CPMs are overwritten in place: a CPM's list has room for 64 objects
            // and carries a few, and a clone would copy all of the room.
            let mut cpms = 0;
            for tx_index in inbox {
                let tx_index = tx_index as usize;
                let from = outgoing.tx_from[tx_index];
                match outgoing.tx[tx_index].kind {
                    MessageKind::Bsm => receiver.bsms.push(own_bsm(connected[from], t)),
                    MessageKind::Cpm => {
                        if let Some(cpm) = decided[from].cpm.as_ref() {
                            match receiver.cpms.get_mut(cpms) {
                                Some(slot) => copy_cpm(cpm, slot),
                                None => receiver.cpms.push(cpm.clone()),
                            }
                            cpms += 1;
                        }
                    }
                }
            }
            receiver.cpms.truncate(cpms);
        };
        vehicles.par_iter_mut().zip(inboxes).for_each(fill);
    }

    /// Make `self.vehicles` line up with this tick's connected vehicles: keep the state of those
    /// still present, create it for newcomers, drop it for those that left.
    fn align_vehicles(&mut self, connected: &[&Agent]) {
        let mut previous: IdMap<u32, Vehicle<'a>> =
            self.vehicles.drain(..).map(|v| (v.id, v)).collect();
        for a in connected {
            let vehicle = previous.remove(&a.id).unwrap_or_else(|| Vehicle {
                id: a.id,
                brain: self.factory.make(a.id),
                last_detected: reward::LastDetected::default(),
                bsms: Vec::new(),
                cpms: Vec::new(),
                received_bits: 0,
            });
            self.vehicles.push(vehicle);
        }
    }
}

/// `*to = from.clone()`, copying only the objects `from` carries.
fn copy_cpm(from: &Cpm, to: &mut Cpm) {
    let Cpm {
        station,
        tick,
        pose,
        speed,
        sensor_info,
        objects,
    } = from;
    (to.station, to.tick, to.pose) = (*station, *tick, *pose);
    (to.speed, to.sensor_info) = (*speed, *sensor_info);
    to.objects.clear();
    // Cannot fail: both lists have the same capacity.
    let _ = to.objects.extend_from_slice(objects);
}

/// What the metrics need of each connected vehicle: the road users behind its detections, ψ.
fn vehicle_ticks(connected: &[&Agent], decided: &[Decided]) -> Vec<VehicleTick> {
    connected
        .iter()
        .zip(decided)
        .map(|(ego, d)| VehicleTick {
            id: ego.id,
            detected: d
                .detections
                .iter()
                .filter_map(|det| match det.truth {
                    Truth::Agent(id) => Some(id),
                    Truth::Obstacle(_) => None,
                })
                .collect(),
            psi: d.psi,
            sent: d.cpm.is_some(),
        })
        .collect()
}

/// Every transmission of the tick with its deliveries (the channel groups them by transmission:
/// `starts[k]..starts[k + 1]`), for the metrics.
fn messages<'o>(outgoing: &Outgoing, outcome: &'o TickOutcome) -> Vec<MessageReceptions<'o>> {
    (outgoing.tx.iter().zip(&outgoing.tx_cpm).enumerate())
        .map(|(k, (tx, &cpm))| MessageReceptions {
            sender: tx.sender,
            cpm,
            receptions: outcome.of(k),
        })
        .collect()
}

/// The OBU parameters of a run: the paper's, with the channel's γ and τ, the message sizes and ψ
/// thresholds of `[obu]`, and one sensor description per configured camera.
pub fn obu_config(config: &RunConfig) -> ObuConfig {
    // `Into<f64>` then `as f32`: the channel keeps its parameters in f32 or f64.
    fn narrow(x: impl Into<f64>) -> f32 {
        x.into() as f32
    }
    let obu = &config.obu;
    ObuConfig {
        gamma_bps: narrow(config.channel.gamma_bps),
        tau_s: narrow(config.channel.tau_s),
        cpm_sensor_descriptions: u32::try_from(config.sensors.cameras.len()).unwrap_or(u32::MAX),
        bsm_bytes: obu.bsm_bytes,
        cpm_header_bytes: obu.cpm_header_bytes,
        cpm_object_bytes: obu.cpm_object_bytes,
        cpm_sensor_info_bytes: obu.cpm_sensor_info_bytes,
        psi_thresholds: obu.psi_thresholds,
        ..ObuConfig::PAPER
    }
}

/// A connected vehicle's BSM at tick `t`.
fn own_bsm(a: &Agent, t: u32) -> Bsm {
    Bsm {
        station: a.id,
        tick: t,
        pose: a.pose,
        speed: a.speed,
        acceleration: a.acceleration,
    }
}

/// ψ from the bits received in the previous tick, as the firmware's `congestion::estimate`
/// computes it from the messages themselves.
fn psi_level(obu: &ObuConfig, received_bits: u64) -> u8 {
    if received_bits == 0 {
        return congestion::NetworkLoad::IDLE.level();
    }
    congestion::level_of_share(obu, congestion::channel_share(obu, received_bits)).level()
}

/// The ground-truth agents behind a CPM's objects: each object's track id is looked up among the
/// sender's detections of this tick (street furniture left out).
fn truth_of(cpm: &Cpm, detections: &[Detection]) -> Vec<u32> {
    let mut agents = Vec::with_capacity(cpm.objects.len());
    // The objects are usually a subsequence of the detections (periodic, ETSI): scan on from the
    // last match, and from the start only when the order differs (the firmware re-sorts).
    let mut cursor = 0;
    for o in &cpm.objects {
        let found = (cursor..detections.len())
            .chain(0..cursor)
            .find(|&i| detections[i].object.id == o.id);
        if let Some(i) = found {
            cursor = i + 1;
            if let Truth::Agent(id) = detections[i].truth {
                agents.push(id);
            }
        }
    }
    agents
}

#[cfg(test)]
mod tests;
