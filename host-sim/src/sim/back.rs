//! The back of a tick, once its cameras have sensed: the protocols decide, the tick's record is
//! built, the channel carries it, the inboxes fill for the next tick, the metrics account it and
//! (in training) the learner gets its rewards.

use std::time::Instant;

use civs_firmware::config::ObuConfig;
use civs_firmware::messages::{Cpm, Cpms};
use civs_firmware::policy::Action;
use civs_model::env::{Agent as Learning, Feedback, Observation};
use rayon::prelude::*;

use crate::channel::{Channel, TickOutcome};
use crate::ids::IdMap;
use crate::metrics::{Metrics, TickInput, TickRow};
use crate::protocols::learner::Learner;
use crate::protocols::ObuView;
use crate::sensors::{Detection, Truth};
use crate::tick::{Aired, PerStation, SentCpm, StationTick, TickRecord};
use crate::world::{Agent, AgentKind};

use super::inbox::{self, Inbox, Receiver};
use super::obu::{own_bsm, psi_level};
use super::stages::{lap, StageTimes};
use super::{reward, Brain, ProtocolFactory, RewardConfig, SimError};

/// One connected vehicle's state between ticks.
struct Vehicle<'a> {
    id: u32,
    brain: Brain<'a>,
    /// The last tick its cameras detected each road user (for the reward's φ; training only).
    last_detected: reward::LastDetected,
    /// What the channel handed it last tick.
    inbox: Inbox,
}

/// The OBUs, the channel and the metrics: everything a tick does once its cameras have sensed.
pub(super) struct Back<'a> {
    channel: Channel,
    obu: ObuConfig,
    factory: ProtocolFactory<'a>,
    /// The tick's stations' state, aligned with the connected vehicles at the start of a tick.
    vehicles: PerStation<Vehicle<'a>>,
    pub(super) metrics: Metrics,
    /// The channel's outcome of the tick, kept to reuse its allocations.
    channel_outcome: TickOutcome,
    /// Last tick's decisions: the CPMs this tick's inboxes point into.
    last: PerStation<Decided>,
    /// The reward's weights, when a learner is trained.
    pub(super) reward: Option<RewardConfig>,
}

/// What one vehicle did this tick.
struct Decided {
    detections: Vec<Detection>,
    /// The CPM it sends, if any.
    cpm: Option<Cpm>,
    psi: u8,
    /// The learner's action, for a learner's vehicle.
    action: Option<Action>,
}

impl<'a> Back<'a> {
    /// No vehicles yet; no rewards until [`Back::reward`] is set.
    pub(super) fn new(
        channel: Channel,
        obu: ObuConfig,
        factory: ProtocolFactory<'a>,
        metrics: Metrics,
    ) -> Self {
        Back {
            channel,
            obu,
            factory,
            vehicles: PerStation::new(),
            metrics,
            channel_outcome: TickOutcome::default(),
            last: PerStation::new(),
            reward: None,
        }
    }

    /// Tick `t` once sensed: the protocols decide, the channel carries the messages, the inboxes
    /// fill for the next tick, and the metrics account it.
    pub(super) fn tick(
        &mut self,
        t: u32,
        agents: &[Agent],
        detections: Vec<Vec<Detection>>,
        stages: &mut StageTimes,
        learning: Option<&mut (dyn Learning + '_)>,
    ) -> Result<TickRow, SimError> {
        let mut learning = learning;
        let mut clock = Instant::now();
        let connected: PerStation<&Agent> = (agents.iter())
            .filter(|a| a.kind == AgentKind::ConnectedCar)
            .collect();
        self.align_vehicles(&connected);
        let decided = self.decide_all(t, &connected, detections, learning.as_deref_mut())?;
        stages.protocols += lap(&mut clock);

        let record = self.record(t, &connected, &decided);
        // Reused across ticks: the deliveries of a dense tick are megabytes.
        let outcome = &mut self.channel_outcome;
        let (transmissions, stations) = (record.transmissions(), record.channel_stations());
        self.channel
            .tick_into(t, &transmissions, &stations, outcome);
        stages.channel += lap(&mut clock);

        let aired = Aired {
            record: &record,
            outcome: &self.channel_outcome,
        };
        let receivers = (self.vehicles.iter_mut())
            .map(|v| Receiver {
                reads: v.brain.reads_received_messages(),
                inbox: &mut v.inbox,
            })
            .collect();
        inbox::deliver(receivers, &connected, aired);
        let row = self.metrics.record_tick(&TickInput { agents, aired });
        if let (Some(learning), Some(cfg)) = (learning, self.reward) {
            let feedback = feedback(&mut self.vehicles, &cfg, aired, &decided);
            learning.feedback(t, &feedback);
        }
        // What the next tick's inboxes point into (a move of the list, not of the CPMs).
        self.last = decided;
        stages.metrics += lap(&mut clock);
        Ok(row)
    }

    /// The tick's record: per station what the metrics and rewards read, and its messages.
    fn record(
        &self,
        t: u32,
        connected: &PerStation<&Agent>,
        decided: &PerStation<Decided>,
    ) -> TickRecord {
        let stations = (connected.iter().zip(decided))
            .map(|(ego, d)| StationTick {
                id: ego.id,
                position: (ego.pose.x, ego.pose.y),
                detected: (d.detections.iter())
                    .filter_map(|det| match det.truth {
                        Truth::Agent(id) => Some(id),
                        Truth::Obstacle(_) => None,
                    })
                    .collect(),
                psi: d.psi,
                cpm: d.cpm.as_ref().map(|cpm| SentCpm {
                    bytes: cpm.size_bytes(&self.obu),
                    objects: cpm.objects.len() as u32,
                    agents: truth_of(cpm, &d.detections),
                }),
            })
            .collect();
        TickRecord::new(t, stations, self.obu.bsm_bytes * 8)
    }

    /// Every connected vehicle's decision on what its OBU knows, in parallel: a protocol decides
    /// at once; a learner's vehicle hands its state to `learning`, which chooses every learner's
    /// action in one call, and then sends the firmware's CPM on a Transmit.
    fn decide_all(
        &mut self,
        t: u32,
        connected: &PerStation<&Agent>,
        sensed: Vec<Vec<Detection>>,
        learning: Option<&mut (dyn Learning + '_)>,
    ) -> Result<PerStation<Decided>, SimError> {
        let (obu, last) = (&self.obu, &self.last);
        let mut decided: Vec<(Decided, Option<Observation>)> = (self.vehicles.as_mut_slice())
            .par_iter_mut()
            .zip(connected.as_slice().par_iter())
            .zip(sensed)
            .map(|((vehicle, ego), detections)| {
                let objects: Vec<_> = detections.iter().map(|d| d.object).collect();
                let psi = psi_level(obu, vehicle.inbox.received_bits);
                let Vehicle { brain, inbox, .. } = vehicle;
                let cpms = received(inbox, last);
                let view = ObuView {
                    tick: t,
                    own: own_bsm(ego, t),
                    detections: &objects,
                    received_bsms: &inbox.bsms,
                    received_cpms: Cpms::Refs(&cpms),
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
                let cpms = received(&vehicle.inbox, &self.last);
                let view = ObuView {
                    tick: t,
                    own: own_bsm(ego, t),
                    detections: &objects,
                    received_bsms: &vehicle.inbox.bsms,
                    received_cpms: Cpms::Refs(&cpms),
                };
                d.cpm = Learner::act(&view, action);
                d.action = Some(action);
            }
        }
        Ok(decided.into_iter().map(|(d, _)| d).collect())
    }

    /// Make `self.vehicles` line up with this tick's connected vehicles (station `i` is
    /// `connected[i]`): keep the state of those still present, create it for newcomers, drop it
    /// for those that left.
    fn align_vehicles(&mut self, connected: &PerStation<&Agent>) {
        let mut previous: IdMap<u32, Vehicle<'a>> =
            self.vehicles.drain().map(|v| (v.id, v)).collect();
        for a in connected {
            let vehicle = previous.remove(&a.id).unwrap_or_else(|| Vehicle {
                id: a.id,
                brain: self.factory.make(a.id),
                last_detected: reward::LastDetected::default(),
                inbox: Inbox::default(),
            });
            self.vehicles.push(vehicle);
        }
    }
}

/// The CPMs an inbox points to among last tick's decisions, in the order received.
fn received<'l>(inbox: &Inbox, last: &'l PerStation<Decided>) -> Vec<&'l Cpm> {
    (inbox.cpms.iter())
        .filter_map(|&from| last.get(from).and_then(|d| d.cpm.as_ref()))
        .collect()
}

/// The learners' rewards of the tick, one per station that took a learner's action, in station
/// order (the order of the tick's observations).
fn feedback(
    vehicles: &mut PerStation<Vehicle<'_>>,
    cfg: &RewardConfig,
    aired: Aired<'_>,
    decided: &PerStation<Decided>,
) -> Vec<Feedback> {
    let mut memories: PerStation<&mut reward::LastDetected> =
        vehicles.iter_mut().map(|v| &mut v.last_detected).collect();
    reward::note_detections(cfg, aired.record, &mut memories);
    let memories: PerStation<&reward::LastDetected> =
        vehicles.iter().map(|v| &v.last_detected).collect();
    let rewards = reward::rewards(cfg, aired, &memories);
    (decided.iter().zip(aired.record.stations()).zip(rewards))
        .filter_map(|((d, s), reward)| {
            d.action.map(|action| Feedback {
                vehicle: s.id,
                action,
                reward,
            })
        })
        .collect()
}

/// The ground-truth agents behind a CPM's objects: each object's track id is looked up among the
/// sender's detections of this tick (street furniture left out).
pub(super) fn truth_of(cpm: &Cpm, detections: &[Detection]) -> Vec<u32> {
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
