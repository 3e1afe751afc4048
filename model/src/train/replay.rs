//! Experience replay in the firmware's compact state encoding: a transition is two 160-byte
//! states, an action and a reward (328 bytes), so a million fit in about 330 MB; states are
//! expanded into input tensors by the firmware's own `StateWindow::write_input` when sampled.

use civs_firmware::config::INPUT_LEN;
use civs_firmware::policy::Action;
use civs_firmware::window::{CompactState, StateWindow};
use rand::Rng;

/// One transition `(s, a, r, s')`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transition {
    /// State at t.
    pub state: CompactState,
    /// Action at t.
    pub action: Action,
    /// Reward of that action.
    pub reward: f32,
    /// The same vehicle's state at t + 1.
    pub next: CompactState,
}

/// A ring buffer of transitions with uniform sampling.
#[derive(Clone, Debug)]
pub struct Replay {
    items: Vec<Transition>,
    capacity: usize,
    /// Where the next push goes once full.
    next: usize,
    pushed: u64,
}

/// A sampled batch, expanded: `states` and `next` are `batch × INPUT_LEN` floats.
#[derive(Clone, Debug, Default)]
pub struct Batch {
    /// Input tensors of the states.
    pub states: Vec<f32>,
    /// Actions as indices (0 = Transmit, 1 = Discard: the network's output order).
    pub actions: Vec<i64>,
    /// Rewards.
    pub rewards: Vec<f32>,
    /// Input tensors of the next states.
    pub next: Vec<f32>,
}

/// The network's output index of an action: `[Q(Transmit), Q(Discard)]`.
pub fn action_index(action: Action) -> usize {
    match action {
        Action::Transmit => 0,
        Action::Discard => 1,
    }
}

/// The action of an output index.
pub fn action_of(index: usize) -> Action {
    if index == 0 {
        Action::Transmit
    } else {
        Action::Discard
    }
}

/// The input tensor of a compact state, written by the firmware. A state the firmware refuses
/// (never one it encoded) is an error naming the byte.
pub fn expand(
    state: &CompactState,
    out: &mut [f32; INPUT_LEN],
) -> Result<(), civs_firmware::window::CompactError> {
    StateWindow::from_compact(state)?.write_input(out);
    Ok(())
}

impl Replay {
    /// An empty buffer holding at most `capacity` transitions (at least 1).
    pub fn new(capacity: usize) -> Self {
        let capacity = capacity.max(1);
        Replay {
            items: Vec::with_capacity(capacity.min(1 << 20)),
            capacity,
            next: 0,
            pushed: 0,
        }
    }

    /// Transitions held.
    pub fn len(&self) -> usize {
        self.items.len()
    }

    /// Whether it holds none.
    pub fn is_empty(&self) -> bool {
        self.items.is_empty()
    }

    /// Transitions ever pushed.
    pub fn pushed(&self) -> u64 {
        self.pushed
    }

    /// Add one, replacing the oldest when full.
    pub fn push(&mut self, t: Transition) {
        if self.items.len() < self.capacity {
            self.items.push(t);
        } else if let Some(slot) = self.items.get_mut(self.next) {
            *slot = t;
            self.next = (self.next + 1) % self.capacity;
        }
        self.pushed += 1;
    }

    /// Up to `count` states spread evenly over the buffer (calibration of the quantisation).
    pub fn spread_states(&self, count: usize) -> Vec<CompactState> {
        let n = self.items.len();
        if n == 0 || count == 0 {
            return Vec::new();
        }
        let step = (n / count).max(1);
        self.items
            .iter()
            .step_by(step)
            .take(count)
            .map(|t| t.state)
            .collect()
    }

    /// A uniform sample of `batch` transitions (with replacement), expanded into `out`.
    pub fn sample(&self, batch: usize, rng: &mut impl Rng, out: &mut Batch) -> anyhow::Result<()> {
        anyhow::ensure!(!self.items.is_empty(), "the replay buffer is empty");
        out.states.clear();
        out.actions.clear();
        out.rewards.clear();
        out.next.clear();
        let mut tensor = [0.0f32; INPUT_LEN];
        for _ in 0..batch {
            let t = &self.items[rng.gen_range(0..self.items.len())];
            expand(&t.state, &mut tensor)?;
            out.states.extend_from_slice(&tensor);
            expand(&t.next, &mut tensor)?;
            out.next.extend_from_slice(&tensor);
            out.actions.push(action_index(t.action) as i64);
            out.rewards.push(t.reward);
        }
        Ok(())
    }
}
