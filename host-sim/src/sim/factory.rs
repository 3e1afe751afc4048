//! One protocol instance per connected vehicle, built as vehicles appear.

use civs_firmware::config::ObuConfig;

use crate::config::RunConfig;
use crate::protocols::drl::{Drl, Model};
use crate::protocols::etsi::Etsi;
use crate::protocols::periodic::Periodic;
use crate::protocols::{Protocol, ProtocolError, ProtocolKind};

/// Builds one vehicle's protocol instance.
#[derive(Clone)]
pub enum ProtocolFactory<'a> {
    /// The paper's baseline.
    Periodic,
    /// ETSI rules (plain or look-ahead): a fresh, validated instance cloned per vehicle.
    Etsi(Box<Etsi>),
    /// The firmware's DQN on a validated model.
    Drl(ObuConfig, Box<Model<'a>>),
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
                ProtocolFactory::Etsi(Box::new(Etsi::new(config.etsi, lookahead)?))
            }
            ProtocolKind::Drl => {
                ProtocolFactory::Drl(obu, Box::new(model.ok_or(ProtocolError::MissingModel)?))
            }
        })
    }

    pub(super) fn make(&self) -> Box<dyn Protocol + 'a> {
        match self {
            ProtocolFactory::Periodic => Box::new(Periodic::new()),
            ProtocolFactory::Etsi(fresh) => Box::new(fresh.as_ref().clone()),
            ProtocolFactory::Drl(obu, model) => Box::new(Drl::new(*obu, **model)),
            ProtocolFactory::Custom(make) => make(),
        }
    }
}
