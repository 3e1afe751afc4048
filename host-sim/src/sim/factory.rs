//! One protocol instance per connected vehicle, built as vehicles appear.

use civs_firmware::config::ObuConfig;

use crate::config::RunConfig;
use crate::protocols::drl::{Drl, Model};
use crate::protocols::etsi::Etsi;
use crate::protocols::learner::Learner;
use crate::protocols::novelty::{Novelty, NoveltyConfig};
use crate::protocols::periodic::Periodic;
use crate::protocols::random::{RandomConfig, RandomShare};
use crate::protocols::{Protocol, ProtocolError, ProtocolKind};

use super::Brain;

/// Builds one vehicle's protocol instance.
#[derive(Clone)]
pub enum ProtocolFactory<'a> {
    /// The paper's baseline.
    Periodic,
    /// ETSI rules (plain or look-ahead): a fresh, validated instance cloned per vehicle.
    Etsi(Box<Etsi>),
    /// The firmware's DQN on a validated model.
    Drl(ObuConfig, Box<Model<'a>>),
    /// Random thinning with the run's seed.
    Random(RandomConfig, u64),
    /// The novelty hand rule.
    Novelty(NoveltyConfig),
    /// Training: every vehicle's action comes from the learner ([`super::Simulation::step_with`]).
    Learner(ObuConfig),
    /// Built by a closure, called once per new vehicle in vehicle order (`civs hil`'s remote
    /// OBUs).
    Custom(CustomFactory<'a>),
}

/// A closure that builds one vehicle's protocol.
pub type CustomFactory<'a> = std::sync::Arc<dyn Fn() -> Box<dyn Protocol + 'a> + Send + Sync + 'a>;

impl<'a> ProtocolFactory<'a> {
    /// The factory for `kind`; `model` is needed for [`ProtocolKind::Drl`] only.
    pub fn new(
        kind: ProtocolKind,
        config: &RunConfig,
        obu: ObuConfig,
        model: Option<Model<'a>>,
    ) -> Result<Self, ProtocolError> {
        Ok(match kind {
            ProtocolKind::Periodic => ProtocolFactory::Periodic,
            ProtocolKind::Etsi | ProtocolKind::EtsiLookahead => {
                let lookahead = kind == ProtocolKind::EtsiLookahead;
                ProtocolFactory::Etsi(Box::new(Etsi::new(config.etsi, lookahead, config.seed)?))
            }
            ProtocolKind::EtsiDcc => {
                ProtocolFactory::Etsi(Box::new(Etsi::with_dcc(config.etsi, config.seed, obu)?))
            }
            ProtocolKind::Drl => {
                ProtocolFactory::Drl(obu, Box::new(model.ok_or(ProtocolError::MissingModel)?))
            }
            ProtocolKind::Random => ProtocolFactory::Random(config.random, config.seed),
            ProtocolKind::Novelty => ProtocolFactory::Novelty(config.novelty),
        })
    }

    pub(super) fn make(&self, station: u32) -> Brain<'a> {
        let protocol: Box<dyn Protocol + 'a> = match self {
            ProtocolFactory::Learner(obu) => return Brain::Learner(Box::new(Learner::new(*obu))),
            ProtocolFactory::Random(config, seed) => {
                Box::new(RandomShare::new(*config, *seed, station))
            }
            ProtocolFactory::Novelty(config) => Box::new(Novelty::new(*config)),
            ProtocolFactory::Periodic => Box::new(Periodic::new()),
            ProtocolFactory::Etsi(fresh) => Box::new(fresh.as_ref().clone()),
            ProtocolFactory::Drl(obu, model) => Box::new(Drl::new(*obu, model)),
            ProtocolFactory::Custom(make) => make(),
        };
        Brain::Protocol(protocol)
    }
}
