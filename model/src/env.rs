//! The simulated world as a reinforcement-learning environment, seen from the learner.
//!
//! Every connected vehicle is an agent sharing one Q-network (`DESIGN.md` §1). At every 100 ms
//! tick the environment hands the learner each vehicle's state — the firmware's own state window
//! in its compact encoding ([`CompactState`]) — asks for every vehicle's action at once, runs the
//! tick (channel, deliveries, metrics), and hands back each vehicle's reward (Eq. 6–7, computed by
//! the simulator from its ground truth; a Discard earns 0). The transition of a vehicle is its
//! state at t, its action, its reward, and its state at t + 1 (the next tick's observation of the
//! same vehicle); a vehicle that leaves the traffic, or the end of an episode, ends it.
//!
//! The simulator implements [`Environment`] (`civs-sim`'s `env` module); the trainer implements
//! [`Agent`]. `civs simulate` runs the same tick function with fixed protocols instead of an
//! agent, so what is trained is what is evaluated.

use civs_firmware::policy::Action;
use civs_firmware::window::CompactState;
use serde::{Deserialize, Serialize};

/// One vehicle's state at a tick, as its OBU builds it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Observation {
    /// The vehicle (its station id).
    pub vehicle: u32,
    /// Its state window, compact.
    pub state: CompactState,
}

/// What one vehicle's action at a tick earned.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Feedback {
    /// The vehicle.
    pub vehicle: u32,
    /// The action it took.
    pub action: Action,
    /// Its reward (Eq. 6–7 summed over the objects of its CPM and the receivers that got it,
    /// times the reward scale; 0 for a Discard).
    pub reward: f32,
}

/// One scenario: a map, a density, a seed, a duration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Episode {
    /// Map name (`town01`, `town02`).
    pub map: String,
    /// Connected vehicles.
    pub vehicles: u32,
    /// Seed of the traffic, sensing and channel.
    pub seed: u64,
    /// Simulated seconds.
    pub duration_s: f64,
}

impl Episode {
    /// A short label, `town01/150/seed 4`.
    pub fn label(&self) -> String {
        format!("{}/{}/seed {}", self.map, self.vehicles, self.seed)
    }
}

/// The figures of an episode the learner logs (the paper's metrics; `None` where undefined).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeFigures {
    /// Ticks simulated.
    pub ticks: u64,
    /// Detection ratio within 75 m, per tick (the paper's reading).
    pub detection_ratio: Option<f64>,
    /// Detection ratio with 1 s of memory.
    pub detection_ratio_tracked: Option<f64>,
    /// CPM packet reception ratio.
    pub packet_reception_ratio: Option<f64>,
    /// Object records sent per vehicle per second.
    pub objects_per_vehicle_per_s: Option<f64>,
    /// Share of vehicle-ticks whose action was Transmit.
    pub transmit_share: Option<f64>,
}

/// The learner's side of an episode.
pub trait Agent: Send {
    /// Choose every observed vehicle's action for `tick`: `actions` is cleared and then holds
    /// one action per observation, in order.
    fn act(&mut self, tick: u32, observations: &[Observation], actions: &mut Vec<Action>);

    /// The rewards of the actions just taken (one per observation of the tick, in order).
    fn feedback(&mut self, tick: u32, feedback: &[Feedback]);

    /// The episode ended (its last tick's transitions have no next state).
    fn end_episode(&mut self) {}
}

/// The simulated world.
pub trait Environment {
    /// Run `episode` from its start to its end with `agent` choosing every vehicle's action;
    /// `progress(tick, ticks)` after every tick.
    fn run_episode(
        &mut self,
        episode: &Episode,
        agent: &mut dyn Agent,
        progress: &mut dyn FnMut(u32, u32),
    ) -> anyhow::Result<EpisodeFigures>;

    /// Run `episode` with every connected vehicle deciding through the firmware on the model
    /// `blob` (the `drl` protocol, int8): how a checkpoint is evaluated.
    fn evaluate(
        &mut self,
        episode: &Episode,
        blob: &[u8],
        progress: &mut dyn FnMut(u32, u32),
    ) -> anyhow::Result<EpisodeFigures>;
}
