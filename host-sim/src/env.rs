//! The simulated world as the learner's environment ([`civs_model::env::Environment`]).
//!
//! An episode is a run of `civs simulate` — the same world, the same tick function
//! ([`Simulation::step_with`]) — whose connected vehicles are learners: the firmware builds each
//! one's state, the trainer chooses every action, the simulator computes each Transmit's reward.

use anyhow::Context;
use civs_model::env::{Agent, Environment, Episode, EpisodeFigures};

use crate::config::RunConfig;
use crate::metrics::MetricsSummary;
use crate::protocols::drl::Model;
use crate::protocols::ProtocolKind;
use crate::sim::{build_world, obu_config, ProtocolFactory, RewardConfig, Simulation};

/// The built-in worlds with a base run configuration (sensors, channel, metrics, `[obu]`) and the
/// reward's weights.
#[derive(Clone, Debug)]
pub struct SimEnvironment {
    /// Everything but map, vehicles, seed and duration, which each episode sets.
    pub base: RunConfig,
    /// Eq. 6–7's weights.
    pub reward: RewardConfig,
}

impl SimEnvironment {
    /// The run configuration of `episode`.
    pub fn config_of(&self, episode: &Episode) -> RunConfig {
        let mut config = self.base.clone();
        config.map = episode.map.clone();
        config.vehicles = episode.vehicles as usize;
        config.traffic_model.connected = config.vehicles;
        config.seed = episode.seed;
        config.duration = episode.duration_s;
        config.model = None;
        config
    }
}

impl Environment for SimEnvironment {
    fn run_episode(
        &mut self,
        episode: &Episode,
        agent: &mut dyn Agent,
        progress: &mut dyn FnMut(u32, u32),
    ) -> anyhow::Result<EpisodeFigures> {
        let config = self.config_of(episode);
        let what = || format!("episode {}", episode.label());
        config.validate().with_context(what)?;
        self.reward
            .validate()
            .map_err(anyhow::Error::msg)
            .with_context(what)?;
        let world = build_world(&config).with_context(what)?;
        let factory = ProtocolFactory::Learner(obu_config(&config));
        let mut sim = Simulation::new(&world.map, world.traffic, &config, factory)
            .with_context(what)?
            .with_rewards(self.reward);
        let ticks = config.ticks();
        for t in 0..ticks {
            let row = sim.step_with(Some(&mut *agent)).with_context(what)?;
            progress(t + 1, ticks);
            if row.is_none() {
                break;
            }
        }
        agent.end_episode();
        Ok(figures(&sim.metrics().summary()))
    }

    fn evaluate(
        &mut self,
        episode: &Episode,
        blob: &[u8],
        progress: &mut dyn FnMut(u32, u32),
    ) -> anyhow::Result<EpisodeFigures> {
        let mut config = self.config_of(episode);
        config.protocol = ProtocolKind::Drl;
        let what = || format!("held-out episode {}", episode.label());
        let world = build_world(&config).with_context(what)?;
        let model = Model::from_blob(blob, "the checkpoint's blob").with_context(what)?;
        let obu = obu_config(&config);
        let factory = ProtocolFactory::new(ProtocolKind::Drl, &config, obu, Some(model))
            .with_context(what)?;
        let mut sim =
            Simulation::new(&world.map, world.traffic, &config, factory).with_context(what)?;
        let ticks = config.ticks();
        for t in 0..ticks {
            let row = sim.step().with_context(what)?;
            progress(t + 1, ticks);
            if row.is_none() {
                break;
            }
        }
        Ok(figures(&sim.metrics().summary()))
    }
}

/// The learner's figures of a run's metrics.
fn figures(m: &MetricsSummary) -> EpisodeFigures {
    EpisodeFigures {
        ticks: m.ticks,
        detection_ratio: m.detection_ratio,
        detection_ratio_tracked: m.detection_ratio_tracked,
        packet_reception_ratio: m.packet_reception_ratio,
        objects_per_vehicle_per_s: m.objects_per_vehicle_per_s,
        transmit_share: m.transmit_share,
    }
}

/// An agent that decides as the `drl` protocol does — the firmware's int8 network on the state
/// the firmware built — and keeps every state it was handed: the states `civs verify` checks.
pub struct RecordingAgent<'a> {
    plan: civs_firmware::qnet::Plan<'a>,
    arena: Box<civs_firmware::qnet::Arena>,
    /// The states recorded, in order.
    pub states: Vec<civs_firmware::window::CompactState>,
}

impl<'a> RecordingAgent<'a> {
    /// An agent deciding with `blob` (validated by the firmware).
    pub fn new(blob: &'a [u8]) -> anyhow::Result<Self> {
        let plan = civs_firmware::qnet::Plan::from_blob(blob)
            .map_err(|e| anyhow::anyhow!("the firmware refuses the model blob: {e}"))?;
        Ok(RecordingAgent {
            plan,
            arena: Box::new(civs_firmware::qnet::Arena::new()),
            states: Vec::new(),
        })
    }
}

impl Agent for RecordingAgent<'_> {
    fn act(
        &mut self,
        _tick: u32,
        observations: &[civs_model::env::Observation],
        actions: &mut Vec<civs_firmware::policy::Action>,
    ) {
        actions.clear();
        let mut input = [0.0f32; civs_firmware::config::INPUT_LEN];
        for o in observations {
            // The firmware decodes what it encoded; a refusal would be a firmware bug, and
            // leaves a Discard.
            match civs_firmware::window::StateWindow::from_compact(&o.state) {
                Ok(w) => {
                    w.write_input(&mut input);
                    let q = self.plan.forward_i8(&input, &mut self.arena);
                    actions.push(civs_firmware::policy::decide(&q));
                }
                Err(_) => actions.push(civs_firmware::policy::Action::Discard),
            }
            self.states.push(o.state);
        }
    }

    fn feedback(&mut self, _tick: u32, _feedback: &[civs_model::env::Feedback]) {}
}
