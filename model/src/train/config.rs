//! The trainer's hyperparameters (`[dqn]` of `model/train.toml`), each with the common practice
//! it departs from or follows.

use serde::{Deserialize, Serialize};

/// Double DQN with a target network, Huber loss, Adam, experience replay and ε-greedy
/// exploration, one network shared by every connected vehicle.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DqnConfig {
    /// Seed of the weights' initialisation, exploration and replay sampling.
    pub seed: u64,
    /// Discount γ.
    pub gamma: f32,
    /// Adam's learning rate.
    pub learning_rate: f64,
    /// Transitions per gradient step.
    pub batch: usize,
    /// Replay capacity, transitions.
    pub replay_capacity: usize,
    /// Transitions collected before the first gradient step.
    pub learning_starts: u64,
    /// One gradient step every this many ticks of simulation (all vehicles' transitions of
    /// those ticks enter the buffer).
    pub train_every_ticks: u32,
    /// Gradient steps between copies of the online network into the target network.
    pub target_update_steps: u64,
    /// ε at the start.
    pub epsilon_start: f64,
    /// ε at the end of the decay, and after.
    pub epsilon_end: f64,
    /// Transitions (vehicle-ticks) over which ε decays linearly.
    pub epsilon_decay_transitions: u64,
    /// Gradients clipped to this global L2 norm.
    pub grad_clip_norm: f32,
}

impl Default for DqnConfig {
    fn default() -> Self {
        DqnConfig {
            seed: 2020,
            gamma: 0.5,
            learning_rate: 2.5e-4,
            batch: 64,
            replay_capacity: 1_000_000,
            learning_starts: 20_000,
            train_every_ticks: 2,
            target_update_steps: 500,
            epsilon_start: 1.0,
            epsilon_end: 0.05,
            epsilon_decay_transitions: 2_000_000,
            grad_clip_norm: 10.0,
        }
    }
}

impl DqnConfig {
    /// Every value in its range, or a message naming the key.
    pub fn validate(&self) -> Result<(), String> {
        let bad = |key: &str, value: String, allowed: &str| {
            Err(format!("dqn.{key} = {value}: allowed {allowed}"))
        };
        if !(0.0..1.0).contains(&self.gamma) {
            return bad("gamma", self.gamma.to_string(), "0 <= gamma < 1");
        }
        if !(self.learning_rate > 0.0 && self.learning_rate < 1.0) {
            return bad(
                "learning_rate",
                self.learning_rate.to_string(),
                "0 < lr < 1",
            );
        }
        if !(1..=4096).contains(&self.batch) {
            return bad("batch", self.batch.to_string(), "1..=4096");
        }
        if self.replay_capacity < self.batch {
            return bad(
                "replay_capacity",
                self.replay_capacity.to_string(),
                "at least batch",
            );
        }
        if self.train_every_ticks == 0 {
            return bad("train_every_ticks", "0".into(), "at least 1");
        }
        if self.target_update_steps == 0 {
            return bad("target_update_steps", "0".into(), "at least 1");
        }
        for (key, e) in [
            ("epsilon_start", self.epsilon_start),
            ("epsilon_end", self.epsilon_end),
        ] {
            if !(0.0..=1.0).contains(&e) {
                return bad(key, e.to_string(), "0..=1");
            }
        }
        if !(self.grad_clip_norm > 0.0 && self.grad_clip_norm.is_finite()) {
            return bad(
                "grad_clip_norm",
                self.grad_clip_norm.to_string(),
                "a finite norm > 0",
            );
        }
        Ok(())
    }

    /// ε after `transitions` vehicle-ticks.
    pub fn epsilon(&self, transitions: u64) -> f64 {
        if self.epsilon_decay_transitions == 0 {
            return self.epsilon_end;
        }
        let done = (transitions as f64 / self.epsilon_decay_transitions as f64).min(1.0);
        self.epsilon_start + (self.epsilon_end - self.epsilon_start) * done
    }
}
