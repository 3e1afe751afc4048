//! CPM protocols: what each connected vehicle decides to broadcast, tick by tick.
//!
//! A protocol is handed exactly what a real OBU knows at a tick ([`ObuView`]): its own state, the
//! objects its cameras perceive this tick (in its vehicle frame, noisy, with its own track ids),
//! the BSMs and CPMs it received during the previous tick, and the tick number. It returns the CPM
//! to broadcast, or `None`. Nothing here sees ground truth.
//!
//! - [`periodic::Periodic`] — the paper's baseline (Aoki et al. 2020, §V): a CPM every tick with
//!   every locally perceived object, whenever it perceives any.
//! - [`etsi::Etsi`] — the ETSI object-inclusion and generation rules (TR 103 562 V2.1.1 §4.3 /
//!   TS 103 324 §6.1), optionally with the look-ahead of Thandavarayan et al., IEEE TVT 2020.
//!   [`etsi_dcc`] adds reactive DCC (TS 102 687) on the generation interval (`etsi-dcc`).
//! - [`drl::Drl`] — the firmware's DQN decision (`civs_firmware::policy`), Transmit or Discard.

pub mod drl;
pub mod etsi;
pub mod etsi_dcc;
pub mod learner;
pub mod novelty;
pub mod periodic;
pub mod random;

use civs_firmware::config::MAX_OBJECTS;
use civs_firmware::messages::{Bsm, Cpm, Cpms, ObjectList, PerceivedObject};
use serde::{Deserialize, Serialize};

pub use civs_firmware::config::TICK_MS;
/// Ticks per second.
pub const TICKS_PER_S: u32 = 1000 / TICK_MS;

/// Everything a connected vehicle's OBU knows at one tick.
#[derive(Clone, Copy, Debug)]
pub struct ObuView<'a> {
    /// The tick (100 ms) being decided.
    pub tick: u32,
    /// The vehicle's own state, exactly as it broadcasts it in its BSM this tick.
    pub own: Bsm,
    /// Objects its cameras perceive this tick, in its vehicle frame, at most
    /// [`MAX_OBJECTS`], nearest first.
    pub detections: &'a [PerceivedObject],
    /// BSMs it received during the previous tick.
    pub received_bsms: &'a [Bsm],
    /// CPMs it received during the previous tick (the simulator hands references to the CPMs
    /// as their senders sent them: [`Cpms::Refs`]).
    pub received_cpms: Cpms<'a>,
}

impl ObuView<'_> {
    /// The same inputs as the firmware's decision takes them.
    pub fn tick_inputs(&self) -> civs_firmware::policy::TickInputs<'_> {
        civs_firmware::policy::TickInputs {
            tick: self.tick,
            ego: self.own,
            detections: self.detections,
            bsms: self.received_bsms,
            cpms: self.received_cpms,
        }
    }
}

/// A CPM protocol, one instance per connected vehicle (it keeps that vehicle's memory).
pub trait Protocol: Send {
    /// Decide this tick's CPM: `Some` to broadcast it, `None` to send nothing.
    fn decide(&mut self, view: &ObuView<'_>) -> Option<Cpm>;

    /// Whether it reads `received_bsms` / `received_cpms`. When `false` the simulator may hand
    /// it empty lists and save copying every received CPM (a CPM is kilobytes, and a vehicle
    /// receives hundreds per tick in dense traffic); what it receives is measured all the same.
    fn reads_received_messages(&self) -> bool {
        true
    }
}

/// Which protocol a run uses (`--protocol`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum ProtocolKind {
    /// The paper's baseline: a CPM every 100 ms with every perceived object.
    Periodic,
    /// ETSI TS 103 324 object-inclusion rules, generation period 100–1000 ms.
    Etsi,
    /// ETSI rules plus look-ahead (Thandavarayan et al., IEEE TVT 2020).
    EtsiLookahead,
    /// ETSI rules under reactive DCC (TS 102 687), as Artery runs them by default.
    EtsiDcc,
    /// The firmware's DQN decision with the model blob given by `--model`.
    Drl,
    /// A reference: every perceived object, on a seeded random share of ticks
    /// (`[random] transmit_share`), to tell a learned policy from random thinning.
    Random,
    /// A reference hand rule: transmit only when some detected object is not within
    /// `[novelty] radius_m` (2 m) of an object reported in the CPMs received the tick before.
    Novelty,
}

impl ProtocolKind {
    /// The name used on the command line and in `metrics.json`.
    pub fn name(self) -> &'static str {
        match self {
            ProtocolKind::Periodic => "periodic",
            ProtocolKind::Etsi => "etsi",
            ProtocolKind::EtsiLookahead => "etsi-lookahead",
            ProtocolKind::EtsiDcc => "etsi-dcc",
            ProtocolKind::Drl => "drl",
            ProtocolKind::Random => "random",
            ProtocolKind::Novelty => "novelty",
        }
    }
}

/// When the sensor-information container goes into a CPM: in the first CPM and then whenever
/// at least one second has passed since it was last included (ETSI TS 103 324 §6.1.3; the
/// once-a-second size model of `DESIGN.md` §1).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SensorInfoClock {
    last_included: Option<u32>,
}

impl SensorInfoClock {
    /// Whether a CPM generated at `tick` carries the container; records it if so.
    pub fn take(&mut self, tick: u32) -> bool {
        let due = match self.last_included {
            None => true,
            Some(last) => tick.saturating_sub(last) >= TICKS_PER_S,
        };
        if due {
            self.last_included = Some(tick);
        }
        due
    }
}

/// A CPM from `view.own` carrying `objects` (at most [`MAX_OBJECTS`]; extra ones are dropped,
/// which cannot happen with a view built by the simulator).
pub fn build_cpm<'a>(
    view: &ObuView<'_>,
    sensor_info: bool,
    objects: impl IntoIterator<Item = &'a PerceivedObject>,
) -> Cpm {
    let mut list = ObjectList::new();
    for object in objects.into_iter().take(MAX_OBJECTS) {
        // Cannot fail: `take(MAX_OBJECTS)` bounds the count by the capacity.
        let _ = list.push(*object);
    }
    Cpm {
        station: view.own.station,
        tick: view.tick,
        pose: view.own.pose,
        speed: view.own.speed,
        sensor_info,
        objects: list,
    }
}

/// Why a protocol could not be built.
#[derive(Debug, thiserror::Error)]
pub enum ProtocolError {
    /// An ETSI parameter is outside its allowed range.
    #[error("etsi.{key} = {value}: allowed {allowed}")]
    EtsiParameter {
        /// The key under `[etsi]`.
        key: &'static str,
        /// The value given.
        value: String,
        /// The allowed range.
        allowed: &'static str,
    },
    /// A tracker parameter under `[etsi.tracker]` is out of range.
    #[error("etsi.tracker: {0}")]
    Tracker(#[source] civs_firmware::tracker::TrackerError),
    /// `--protocol drl` without `--model`.
    #[error(
        "protocol drl needs a model blob: pass --model FILE (or `model = \"FILE\"` in the config)"
    )]
    MissingModel,
    /// The model blob file could not be read, or is no file a blob can be (its message names
    /// the path).
    #[error(transparent)]
    ModelUnreadable(#[from] civs_model::blob_file::BlobFileError),
    /// The firmware refused the model blob.
    #[error("model blob {path} refused by the firmware: {source}")]
    ModelRefused {
        /// Path given.
        path: String,
        /// The firmware's error.
        #[source]
        source: civs_firmware::qnet::BlobError,
    },
}
