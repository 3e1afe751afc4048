//! The learner: one Q-network shared by every connected vehicle, trained by Double DQN
//! (van Hasselt et al. 2016) with a target network, Huber loss, Adam and experience replay;
//! acting ε-greedy. Every vehicle-tick is a transition.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use burn::module::Module;
use burn::nn::loss::{HuberLossConfig, Reduction};
use burn::optim::grad_clipping::GradientClippingConfig;
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Device, Int, Tensor, TensorData};
use civs_firmware::config::INPUT_LEN;
use civs_firmware::policy::Action;
use civs_firmware::window::CompactState;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::config::DqnConfig;
use super::net::{batch_tensor, values, QNet};
use super::replay::{action_of, expand, Batch, Replay, Transition};
use crate::env::{Agent, Feedback, Observation};
use crate::network::FloatModel;

/// Running figures for the progress bar and the log.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Stats {
    /// Gradient steps taken.
    pub steps: u64,
    /// Transitions (vehicle-ticks) seen.
    pub transitions: u64,
    /// Mean Huber loss of the recent steps.
    pub loss: f64,
    /// Mean reward per vehicle-tick, recent.
    pub reward: f64,
    /// Share of Transmit among recent actions.
    pub transmit_share: f64,
}

/// A vehicle's transition waiting for its next state.
#[derive(Clone, Copy, Debug)]
struct Pending {
    state: CompactState,
    action: Action,
    reward: Option<f32>,
}

/// The DQN learner ([`Agent`] of the environment).
pub struct DqnAgent {
    config: DqnConfig,
    device: Device,
    online: QNet,
    target: QNet,
    optimizer: burn::optim::ModuleOptimizer,
    replay: Replay,
    rng: ChaCha8Rng,
    pending: HashMap<u32, Pending>,
    batch: Batch,
    ticks: u64,
    stats: Stats,
    /// Exponential averages (about the last 1,000 values).
    avg_loss: f64,
    avg_reward: f64,
    avg_transmit: f64,
    /// Diverged weights or a failed step: kept to report, training stops.
    error: Option<String>,
    /// The figures, for a progress bar while the environment holds the agent.
    shared: Arc<Mutex<Stats>>,
}

/// Weight of a new value in the running averages.
const AVERAGE: f64 = 1e-3;

impl DqnAgent {
    /// A learner whose network starts from `initial` (seeded weights, or a checkpoint's).
    pub fn new(config: DqnConfig, initial: &FloatModel, resumed: Stats) -> anyhow::Result<Self> {
        config.validate().map_err(anyhow::Error::msg)?;
        let device = Device::flex().autodiff();
        let online = QNet::from_float_model(initial, &device)?;
        let target = online.valid();
        let optimizer = AdamConfig::new()
            .with_grad_clipping(Some(GradientClippingConfig::Norm(config.grad_clip_norm)))
            .init();
        let rng = ChaCha8Rng::seed_from_u64(config.seed ^ resumed.transitions);
        Ok(DqnAgent {
            replay: Replay::new(config.replay_capacity),
            config,
            device,
            online,
            target,
            optimizer,
            rng,
            pending: HashMap::new(),
            batch: Batch::default(),
            ticks: 0,
            stats: resumed,
            avg_loss: resumed.loss,
            avg_reward: resumed.reward,
            avg_transmit: resumed.transmit_share,
            error: None,
            shared: Arc::new(Mutex::new(resumed)),
        })
    }

    /// The figures so far.
    pub fn stats(&self) -> Stats {
        Stats {
            loss: self.avg_loss,
            reward: self.avg_reward,
            transmit_share: self.avg_transmit,
            ..self.stats
        }
    }

    /// A handle on the figures, updated every tick.
    pub fn shared_stats(&self) -> Arc<Mutex<Stats>> {
        Arc::clone(&self.shared)
    }

    /// ε now.
    pub fn epsilon(&self) -> f64 {
        self.config.epsilon(self.stats.transitions)
    }

    /// The online network's weights in the firmware's layouts.
    pub fn float_model(&self) -> FloatModel {
        self.online.valid().to_float_model()
    }

    /// The online network without autodiff (for export).
    pub fn network(&self) -> QNet {
        self.online.valid()
    }

    /// The replay buffer (calibration states come from it).
    pub fn replay(&self) -> &Replay {
        &self.replay
    }

    /// A failure that stopped training, if any.
    pub fn error(&self) -> Option<&str> {
        self.error.as_deref()
    }

    /// Q-values of `states` by the online network, `[Q(Transmit), Q(Discard)]` each.
    fn q_values(&self, states: &[&CompactState]) -> anyhow::Result<Vec<[f32; 2]>> {
        let net = self.online.valid();
        let plain = Device::flex();
        let mut flat = Vec::with_capacity(states.len() * INPUT_LEN);
        let mut tensor = [0.0f32; INPUT_LEN];
        for s in states {
            expand(s, &mut tensor)?;
            flat.extend_from_slice(&tensor);
        }
        let q = values(net.forward(batch_tensor(flat, states.len(), &plain)));
        Ok(q.chunks_exact(2).map(|c| [c[0], c[1]]).collect())
    }

    /// One Double-DQN gradient step on a sampled batch; returns the loss.
    fn train_step(&mut self) -> anyhow::Result<f64> {
        let b = self.config.batch;
        self.replay.sample(b, &mut self.rng, &mut self.batch)?;
        let plain = Device::flex();
        // a* = argmax_a Q_online(s', a); y = r + γ · Q_target(s', a*).
        let next_online = values(self.online.valid().forward(batch_tensor(
            self.batch.next.clone(),
            b,
            &plain,
        )));
        let next_target = values(self.target.forward(batch_tensor(
            self.batch.next.clone(),
            b,
            &plain,
        )));
        let y: Vec<f32> = (0..b)
            .map(|i| {
                let best = if next_online[2 * i] >= next_online[2 * i + 1] {
                    0
                } else {
                    1
                };
                self.batch.rewards[i] + self.config.gamma * next_target[2 * i + best]
            })
            .collect();
        let states = batch_tensor(self.batch.states.clone(), b, &self.device);
        let q = self.online.forward(states);
        let actions = Tensor::<2, Int>::from_data(
            TensorData::new(self.batch.actions.clone(), [b, 1]),
            &self.device,
        );
        let q_sa = q.gather(1, actions);
        let target = Tensor::<2>::from_data(TensorData::new(y, [b, 1]), &self.device);
        let loss = HuberLossConfig::new(1.0)
            .init()
            .forward(q_sa, target, Reduction::Mean);
        let loss_value = f64::from(values(loss.clone()).first().copied().unwrap_or(f32::NAN));
        anyhow::ensure!(
            loss_value.is_finite(),
            "the loss is {loss_value}: training diverged"
        );
        let grads = GradientsParams::from_grads(loss.backward(), &self.online);
        let online = std::mem::replace(&mut self.online, QNet::new(&self.device));
        self.online = self
            .optimizer
            .step(self.config.learning_rate, online, grads);
        self.stats.steps += 1;
        if self.stats.steps % self.config.target_update_steps == 0 {
            self.target = self.online.valid();
        }
        Ok(loss_value)
    }
}

impl Agent for DqnAgent {
    fn act(&mut self, _tick: u32, observations: &[Observation], actions: &mut Vec<Action>) {
        actions.clear();
        let epsilon = self.epsilon();
        // Complete the pending transitions with these next states.
        for o in observations {
            if let Some(p) = self.pending.remove(&o.vehicle) {
                if let Some(reward) = p.reward {
                    self.replay.push(Transition {
                        state: p.state,
                        action: p.action,
                        reward,
                        next: o.state,
                    });
                }
            }
        }
        let explore: Vec<bool> = observations
            .iter()
            .map(|_| self.rng.gen_bool(epsilon))
            .collect();
        let greedy: Vec<&CompactState> = (observations.iter().zip(&explore))
            .filter(|(_, &e)| !e)
            .map(|(o, _)| &o.state)
            .collect();
        let q = if greedy.is_empty() || self.error.is_some() {
            Vec::new()
        } else {
            match self.q_values(&greedy) {
                Ok(q) => q,
                Err(e) => {
                    self.error = Some(format!("acting failed: {e:#}"));
                    Vec::new()
                }
            }
        };
        let mut q = q.into_iter();
        for (o, &e) in observations.iter().zip(&explore) {
            let action = if e {
                action_of(self.rng.gen_range(0..2))
            } else {
                match q.next() {
                    Some([transmit, discard]) if transmit > discard => Action::Transmit,
                    Some(_) => Action::Discard,
                    None => action_of(self.rng.gen_range(0..2)),
                }
            };
            actions.push(action);
            self.pending.insert(
                o.vehicle,
                Pending {
                    state: o.state,
                    action,
                    reward: None,
                },
            );
        }
    }

    fn feedback(&mut self, _tick: u32, feedback: &[Feedback]) {
        for f in feedback {
            if let Some(p) = self.pending.get_mut(&f.vehicle) {
                p.reward = Some(f.reward);
            }
            self.stats.transitions += 1;
            self.avg_reward += AVERAGE * (f64::from(f.reward) - self.avg_reward);
            let sent = f64::from(u8::from(f.action == Action::Transmit));
            self.avg_transmit += AVERAGE * (sent - self.avg_transmit);
        }
        self.ticks += 1;
        let ready = self.replay.pushed() >= self.config.learning_starts
            && self.replay.len() >= self.config.batch;
        if self.error.is_none()
            && ready
            && self.ticks % u64::from(self.config.train_every_ticks) == 0
        {
            match self.train_step() {
                Ok(loss) => self.avg_loss += 0.01 * (loss - self.avg_loss),
                Err(e) => {
                    self.error = Some(format!(
                        "gradient step {} failed: {e:#}",
                        self.stats.steps + 1
                    ))
                }
            }
        }
        let now = self.stats();
        if let Ok(mut shared) = self.shared.lock() {
            *shared = now;
        }
    }

    fn end_episode(&mut self) {
        // The episode's last transitions have no next state: truncated, not terminal.
        self.pending.clear();
    }
}
