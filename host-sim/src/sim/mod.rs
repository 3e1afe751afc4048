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
mod run;
mod scenario;

pub use factory::ProtocolFactory;
pub use output::{write_outputs, OutputError, RunReport};
pub use run::{run, run_in_world, RunResult};
pub use scenario::{build_world, World};

use std::time::{Duration, Instant};

use civs_firmware::config::{ObuConfig, MAX_OBJECTS};
use civs_firmware::congestion;
use civs_firmware::messages::{Bsm, Cpm};
use rayon::prelude::*;

use crate::channel::{Channel, Delivery, MessageKind, Station, TickOutcome, Transmission};
use crate::config::RunConfig;
use crate::metrics::ids::IdMap;
use crate::metrics::{Metrics, Reception, SentCpm, TickInput, TickRow, VehicleTick};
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
}

/// One connected vehicle's state between ticks.
struct Vehicle<'a> {
    id: u32,
    protocol: Box<dyn Protocol + 'a>,
    /// Messages delivered to it last tick (filled only if the protocol reads them).
    bsms: Vec<Bsm>,
    cpms: Vec<Cpm>,
    /// Bits it received last tick from other stations (for ψ).
    received_bits: u64,
}

/// A running simulation.
pub struct Simulation<'a> {
    traffic: Box<dyn TrafficSource + 'a>,
    sensing: SensingWorld,
    cameras: CameraConfig,
    channel: Channel,
    obu: ObuConfig,
    factory: ProtocolFactory<'a>,
    vehicles: Vec<Vehicle<'a>>,
    metrics: Metrics,
    seed: u64,
    tick: u32,
    stages: StageTimes,
    /// CPM and BSM receptions of the tick, kept to reuse their allocations.
    reception_buffers: (Vec<Reception>, Vec<Reception>),
    /// The channel's outcome of the tick, kept to reuse its allocations.
    channel_outcome: TickOutcome,
}

/// Wall time spent in each stage of the loop (for `civs bench sim`; never in `metrics.json`).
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
}

/// This tick's messages: what goes on the channel, and the CPMs as the metrics count them.
struct Outgoing {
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
            traffic,
            sensing: SensingWorld::new(map),
            cameras: config.sensors.clone(),
            channel,
            obu,
            factory,
            vehicles: Vec::new(),
            metrics: Metrics::new(config.metrics),
            seed: config.seed,
            tick: 0,
            stages: StageTimes::default(),
            reception_buffers: (Vec::new(), Vec::new()),
            channel_outcome: TickOutcome::default(),
        })
    }

    /// The traffic source's description.
    pub fn traffic_description(&self) -> String {
        self.traffic.describe()
    }

    /// The metrics so far.
    pub fn metrics(&self) -> &Metrics {
        &self.metrics
    }

    /// Wall time per stage so far.
    pub fn stage_times(&self) -> StageTimes {
        self.stages
    }

    /// Ticks simulated so far.
    pub fn ticks_done(&self) -> u32 {
        self.tick
    }

    /// Simulate one tick. `Ok(None)` when the traffic source ended (end of an FCD trace).
    pub fn step(&mut self) -> Result<Option<TickRow>, SimError> {
        let t = self.tick;
        let mut clock = Instant::now();
        let agents: Vec<Agent> = match self.traffic.step(0.1) {
            Ok(agents) => agents.to_vec(),
            Err(TrafficError::Ended { .. }) => return Ok(None),
            Err(source) => return Err(SimError::Traffic { tick: t, source }),
        };
        self.stages.traffic += lap(&mut clock);

        self.sensing.update(&agents);
        let connected: Vec<&Agent> = agents
            .iter()
            .filter(|a| a.kind == AgentKind::ConnectedCar)
            .collect();
        self.align_vehicles(&connected);
        let sensed = self.sense_all(t, &connected);
        self.stages.sensing += lap(&mut clock);

        let decided = self.decide_all(t, &connected, sensed);
        self.stages.protocols += lap(&mut clock);

        let outgoing = self.transmissions(&connected, &decided);
        let stations: Vec<Station> = connected
            .iter()
            .map(|a| Station {
                id: a.id,
                position: (a.pose.x, a.pose.y),
            })
            .collect();
        // Reused across ticks: the deliveries of a dense tick are megabytes.
        let mut outcome = std::mem::take(&mut self.channel_outcome);
        self.channel
            .tick_into(t, &outgoing.tx, &stations, &mut outcome);
        self.stages.channel += lap(&mut clock);

        let (cpm_receptions, bsm_receptions) =
            self.deliver(t, &connected, &decided, &outgoing, &outcome);
        let vehicle_ticks: Vec<VehicleTick> = connected
            .iter()
            .zip(&decided)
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
            })
            .collect();
        let row = self.metrics.record_tick(&TickInput {
            tick: t,
            agents: &agents,
            vehicles: &vehicle_ticks,
            cpms: &outgoing.cpms,
            cpm_receptions: &cpm_receptions,
            bsm_receptions: &bsm_receptions,
            channel_load: outcome.mean_load,
        });
        self.reception_buffers = (cpm_receptions, bsm_receptions);
        self.channel_outcome = outcome;
        self.stages.metrics += lap(&mut clock);
        self.tick += 1;
        Ok(Some(row))
    }

    /// Every connected vehicle's detections, nearest first, at most what a CPM can carry. In
    /// parallel; each vehicle's draws come from its own (seed, tick, vehicle) stream.
    fn sense_all(&self, t: u32, connected: &[&Agent]) -> Vec<Vec<Detection>> {
        let (sensing, cameras, seed) = (&self.sensing, &self.cameras, self.seed);
        connected
            .par_iter()
            .map(|ego| {
                let mut rng = sensing_rng(seed, t, ego.id);
                let mut detections = sensing.sense(ego, cameras, &mut rng);
                // Stable: equal distances keep the sensor's order.
                detections.sort_by(|a, b| a.distance_m.total_cmp(&b.distance_m));
                detections.truncate(MAX_OBJECTS);
                detections
            })
            .collect()
    }

    /// Every connected vehicle's protocol decision on what its OBU knows, in parallel.
    fn decide_all(
        &mut self,
        t: u32,
        connected: &[&Agent],
        sensed: Vec<Vec<Detection>>,
    ) -> Vec<Decided> {
        let obu = &self.obu;
        self.vehicles
            .par_iter_mut()
            .zip(connected.par_iter())
            .zip(sensed)
            .map(|((vehicle, ego), detections)| {
                let objects: Vec<_> = detections.iter().map(|d| d.object).collect();
                let view = ObuView {
                    tick: t,
                    own: own_bsm(ego, t),
                    detections: &objects,
                    received_bsms: &vehicle.bsms,
                    received_cpms: &vehicle.cpms,
                };
                let cpm = vehicle.protocol.decide(&view);
                let psi = psi_level(obu, vehicle.received_bits);
                Decided {
                    detections,
                    cpm,
                    psi,
                }
            })
            .collect()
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

    /// Turn the channel's deliveries into receptions for the metrics and into next tick's
    /// inboxes (messages, and received bits for ψ).
    fn deliver(
        &mut self,
        t: u32,
        connected: &[&Agent],
        decided: &[Decided],
        outgoing: &Outgoing,
        outcome: &TickOutcome,
    ) -> (Vec<Reception>, Vec<Reception>) {
        for v in &mut self.vehicles {
            v.bsms.clear();
            v.cpms.clear();
            v.received_bits = 0;
        }
        // Reused across ticks: tens of thousands of receptions a tick in dense traffic.
        let (mut cpm_receptions, mut bsm_receptions) = std::mem::take(&mut self.reception_buffers);
        let reads: Vec<bool> = self
            .vehicles
            .iter()
            .map(|v| v.protocol.reads_received_messages())
            .collect();
        if !reads.iter().any(|&r| r) {
            self.deliver_counts(outgoing, outcome, &mut cpm_receptions, &mut bsm_receptions);
            return (cpm_receptions, bsm_receptions);
        }
        cpm_receptions.clear();
        bsm_receptions.clear();
        let starts = &outcome.starts;
        for (tx_index, message) in outgoing.tx.iter().enumerate() {
            let (Some(&start), Some(&end)) = (starts.get(tx_index), starts.get(tx_index + 1))
            else {
                break;
            };
            let Some(group) = outcome.deliveries.get(start..end) else {
                continue;
            };
            let cpm_index = outgoing.tx_cpm.get(tx_index).copied().flatten();
            let receptions = match message.kind {
                MessageKind::Cpm => &mut cpm_receptions,
                MessageKind::Bsm => &mut bsm_receptions,
            };
            let sender = message.sender;
            let bits = u64::from(message.bits);
            receptions.extend(group.iter().map(|delivery| Reception {
                index: cpm_index.unwrap_or(0),
                sender,
                receiver: delivery.receiver,
                distance_m: delivery.distance_m,
                delivered: delivery.delivered,
            }));
            let from = outgoing.tx_from[tx_index];
            for delivery in group {
                if !delivery.delivered || delivery.receiver == sender {
                    continue;
                }
                // The stations given to the channel are the connected vehicles, in order.
                let rx = delivery.station as usize;
                let receiver = &mut self.vehicles[rx];
                receiver.received_bits += bits;
                if reads[rx] {
                    match message.kind {
                        MessageKind::Bsm => receiver.bsms.push(own_bsm(connected[from], t)),
                        MessageKind::Cpm => {
                            if let Some(cpm) = decided[from].cpm.as_ref() {
                                receiver.cpms.push(cpm.clone());
                            }
                        }
                    }
                }
            }
        }
        (cpm_receptions, bsm_receptions)
    }

    /// [`deliver`](Self::deliver) when no protocol reads its messages: only the receptions and
    /// the bits for ψ, in parallel over transmissions (each fills its own slice of the receptions;
    /// the bits are integer sums, so the split does not matter).
    fn deliver_counts(
        &mut self,
        outgoing: &Outgoing,
        outcome: &TickOutcome,
        cpm_receptions: &mut Vec<Reception>,
        bsm_receptions: &mut Vec<Reception>,
    ) {
        let starts = &outcome.starts;
        let groups: Vec<&[Delivery]> = (0..outgoing.tx.len())
            .map_while(|k| {
                let (start, end) = (*starts.get(k)?, *starts.get(k + 1)?);
                Some(outcome.deliveries.get(start..end).unwrap_or(&[]))
            })
            .collect();
        let (mut cpm_total, mut bsm_total) = (0, 0);
        for (message, group) in outgoing.tx.iter().zip(&groups) {
            match message.kind {
                MessageKind::Cpm => cpm_total += group.len(),
                MessageKind::Bsm => bsm_total += group.len(),
            }
        }
        let blank = Reception {
            index: 0,
            sender: 0,
            receiver: 0,
            distance_m: 0.0,
            delivered: false,
        };
        // Every element is overwritten below: last tick's stay in place of a fresh fill.
        cpm_receptions.truncate(cpm_total);
        cpm_receptions.resize(cpm_total, blank);
        bsm_receptions.truncate(bsm_total);
        bsm_receptions.resize(bsm_total, blank);
        let (mut cpm_rest, mut bsm_rest) =
            (cpm_receptions.as_mut_slice(), bsm_receptions.as_mut_slice());
        let mut jobs = Vec::with_capacity(groups.len());
        for (tx_index, group) in groups.iter().enumerate() {
            let message = &outgoing.tx[tx_index];
            let rest = match message.kind {
                MessageKind::Cpm => &mut cpm_rest,
                MessageKind::Bsm => &mut bsm_rest,
            };
            let (head, tail) = std::mem::take(rest).split_at_mut(group.len());
            *rest = tail;
            jobs.push((tx_index, *group, head));
        }
        let n = self.vehicles.len();
        let bits = jobs
            .into_par_iter()
            .with_min_len(16)
            .fold(
                || vec![0u64; n],
                |mut bits, (tx_index, group, out)| {
                    let message = &outgoing.tx[tx_index];
                    let index = outgoing.tx_cpm[tx_index].unwrap_or(0);
                    let (sender, size) = (message.sender, u64::from(message.bits));
                    for (r, delivery) in out.iter_mut().zip(group) {
                        *r = Reception {
                            index,
                            sender,
                            receiver: delivery.receiver,
                            distance_m: delivery.distance_m,
                            delivered: delivery.delivered,
                        };
                        // No branch on the (coin-flip) outcome. The stations given to the
                        // channel are the connected vehicles, in order.
                        let counts = delivery.delivered && delivery.receiver != sender;
                        if let Some(b) = bits.get_mut(delivery.station as usize) {
                            *b += size * u64::from(counts);
                        }
                    }
                    bits
                },
            )
            .reduce(
                || vec![0u64; n],
                |mut a, b| {
                    for (x, y) in a.iter_mut().zip(&b) {
                        *x += y;
                    }
                    a
                },
            );
        for (v, b) in self.vehicles.iter_mut().zip(bits) {
            v.received_bits = b;
        }
    }

    /// Make `self.vehicles` line up with this tick's connected vehicles: keep the state of those
    /// still present, create it for newcomers, drop it for those that left.
    fn align_vehicles(&mut self, connected: &[&Agent]) {
        let mut previous: IdMap<u32, Vehicle<'a>> =
            self.vehicles.drain(..).map(|v| (v.id, v)).collect();
        for a in connected {
            let vehicle = previous.remove(&a.id).unwrap_or_else(|| Vehicle {
                id: a.id,
                protocol: self.factory.make(),
                bsms: Vec::new(),
                cpms: Vec::new(),
                received_bits: 0,
            });
            self.vehicles.push(vehicle);
        }
    }
}

/// The OBU parameters of a run: the paper's, with the channel's γ and τ and one sensor
/// description per configured camera.
pub fn obu_config(config: &RunConfig) -> ObuConfig {
    // `Into<f64>` then `as f32`: the channel keeps its parameters in f32 or f64.
    fn narrow(x: impl Into<f64>) -> f32 {
        x.into() as f32
    }
    ObuConfig {
        gamma_bps: narrow(config.channel.gamma_bps),
        tau_s: narrow(config.channel.tau_s),
        cpm_sensor_descriptions: u32::try_from(config.sensors.cameras.len()).unwrap_or(u32::MAX),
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
