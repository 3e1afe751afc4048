//! A vehicle whose action comes from outside: the learner's side of training.
//!
//! Its state is built exactly as the `drl` protocol's firmware [`Decision`] builds it, by the
//! firmware's own functions in the same order — circular projection, network load ψ, the state
//! window — from exactly what its OBU is handed; only the forward pass is left out, because the
//! action is the trainer's (ε-greedy over the network being trained). A Transmit sends the CPM
//! the firmware assembles.
//!
//! [`Decision`]: civs_firmware::policy::Decision

use civs_firmware::config::ObuConfig;
use civs_firmware::messages::Cpm;
use civs_firmware::policy::{cpm_of, Action};
use civs_firmware::window::{CompactState, Row, StateWindow};
use civs_firmware::{congestion, projection};

use super::ObuView;

/// One vehicle's OBU state during training.
#[derive(Clone, Debug)]
pub struct Learner {
    config: ObuConfig,
    window: StateWindow,
}

impl Learner {
    /// A vehicle with an empty window.
    pub fn new(config: ObuConfig) -> Self {
        Learner {
            config,
            window: StateWindow::new(),
        }
    }

    /// Push this tick's row (projection and ψ, by the firmware) and return the state window.
    pub fn observe(&mut self, view: &ObuView<'_>) -> CompactState {
        let i = view.tick_inputs();
        let cells = projection::project(&self.config, &i.ego, i.detections, i.bsms, i.cpms);
        let psi = congestion::estimate(&self.config, i.ego.station, i.bsms, i.cpms);
        self.window.push(i.tick, Row { cells, psi });
        self.window.to_compact()
    }

    /// The CPM of `action`, as the firmware's decision sends it ([`cpm_of`]).
    pub fn act(view: &ObuView<'_>, action: Action) -> Option<Cpm> {
        cpm_of(action, &view.tick_inputs())
    }
}
