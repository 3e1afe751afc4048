//! The paper's DQN decision (Aoki et al. 2020, §III) through the firmware itself: each connected
//! vehicle runs the firmware's decision (`civs_firmware::policy`: state window, circular projection,
//! network load ψ, int8 Q-network) on exactly what a real OBU is handed each tick — its
//! detections, the BSMs and CPMs it received, the tick — and broadcasts the CPM the firmware
//! assembles when the action is Transmit.
//!
//! The vehicles share one [`PackedPlan`]: the blob's weights prepared once for the host's int8
//! kernels (the same bits as the firmware's own pass, which the Cortex-M image runs). Each
//! vehicle keeps a [`SharedDecision`], a `Decision` without its own plan and arena (the
//! firmware's stages, and the outcome a `Decision` gives on the same weights).

use civs_firmware::config::ObuConfig;
use civs_firmware::messages::Cpm;
use civs_firmware::policy::SharedDecision;
use civs_firmware::qnet::{PackedPlan, Plan};
use std::sync::Arc;

use super::{ObuView, Protocol, ProtocolError};

/// A model blob read from a file, validated once and its weights prepared once; every
/// vehicle's decision borrows it.
#[derive(Clone)]
pub struct Model<'a> {
    packed: Arc<PackedPlan<'a>>,
}

impl<'a> Model<'a> {
    /// Validate `blob` (read from `path`, which only names it in errors).
    pub fn from_blob(blob: &'a [u8], path: &str) -> Result<Self, ProtocolError> {
        let plan = Plan::from_blob(blob).map_err(|e| ProtocolError::ModelRefused {
            path: path.into(),
            source: e,
        })?;
        Ok(Model {
            packed: Arc::new(PackedPlan::new(plan)),
        })
    }
}

/// Read a model blob file: a regular file of at most the largest valid blob's length
/// ([`civs_model::blob_file`]).
pub fn read_blob(path: &std::path::Path) -> Result<Vec<u8>, ProtocolError> {
    Ok(civs_model::blob_file::read_blob_file(path)?)
}

/// One vehicle's firmware decision.
pub struct Drl<'a> {
    decision: SharedDecision,
    packed: Arc<PackedPlan<'a>>,
}

impl<'a> Drl<'a> {
    /// A fresh decision maker (empty window) on `model`.
    pub fn new(config: ObuConfig, model: &Model<'a>) -> Self {
        Drl {
            decision: SharedDecision::new(config),
            packed: Arc::clone(&model.packed),
        }
    }
}

impl Protocol for Drl<'_> {
    fn decide(&mut self, view: &ObuView<'_>) -> Option<Cpm> {
        self.decision.tick(&view.tick_inputs(), &self.packed).cpm
    }
}
