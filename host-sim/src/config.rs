//! The run configuration: every key of `civs simulate`, as a TOML file (`--config run.toml`)
//! and as command-line flags (which override the file).
//!
//! Unknown keys and bad values are refused with a message naming the key and what is allowed
//! (serde's `deny_unknown_fields`, plus [`RunConfig::validate`] for ranges). The configuration a
//! run used is written beside its results as `config.toml`, re-runnable with `--config`.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::channel::ChannelConfig;
use crate::metrics::MetricsConfig;
use crate::protocols::etsi::EtsiConfig;
use crate::protocols::novelty::NoveltyConfig;
use crate::protocols::random::RandomConfig;
use crate::protocols::ProtocolKind;
use crate::sensors::CameraConfig;
use crate::traffic::TrafficConfig;

/// Where road-user states come from (`--traffic`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum TrafficKind {
    /// The built-in microscopic model on a built-in map (nothing to install).
    Builtin,
    /// SUMO co-simulation over TraCI (`--net`; optional `--routes`, `--additional`).
    Sumo,
    /// Replay of a SUMO FCD trace (`--fcd`, with `--net` for the roads).
    Fcd,
}

impl TrafficKind {
    /// The name used on the command line.
    pub fn name(self) -> &'static str {
        match self {
            TrafficKind::Builtin => "builtin",
            TrafficKind::Sumo => "sumo",
            TrafficKind::Fcd => "fcd",
        }
    }
}

/// The built-in maps `--map` accepts.
pub const BUILTIN_MAPS: [&str; 2] = ["town01", "town02"];

/// Everything a run depends on. Defaults: the paper's test setting (Town02, 200 connected
/// vehicles, 160 s, the periodic baseline, seed 1).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunConfig {
    /// Built-in map, `town01` or `town02` (ignored with SUMO traffic, whose `net` brings roads).
    pub map: String,
    /// Connected vehicles (the density), 1–1000. Overrides `traffic_model.connected`.
    pub vehicles: usize,
    /// Simulated duration, seconds (> 0; rounded down to whole 100 ms ticks).
    pub duration: f64,
    /// CPM protocol: periodic, etsi, etsi-lookahead or drl.
    pub protocol: ProtocolKind,
    /// Seed of every random draw in the run.
    pub seed: u64,
    /// Traffic source: builtin, sumo or fcd.
    pub traffic: TrafficKind,
    /// SUMO network (`.net.xml`), for `traffic = "sumo"` or `"fcd"`.
    pub net: Option<PathBuf>,
    /// SUMO additional file (polygons, POIs as occluders), optional.
    pub additional: Option<PathBuf>,
    /// SUMO routes (`.rou.xml`) for `traffic = "sumo"` (without: random trips for `vehicles`
    /// connected cars), or the vehicle types of an FCD trace.
    pub routes: Option<PathBuf>,
    /// SUMO FCD trace, for `traffic = "fcd"`.
    pub fcd: Option<PathBuf>,
    /// Model blob of the firmware's DQN, for `protocol = "drl"`.
    pub model: Option<PathBuf>,
    /// Extra command-line options handed to `sumo` verbatim, for `traffic = "sumo"` (e.g.
    /// `["--time-to-teleport", "60"]`).
    pub sumo_args: Vec<String>,
    /// The built-in traffic model (`[traffic_model]`); its `connected` is always `vehicles`.
    pub traffic_model: TrafficConfig,
    /// The roof cameras and their detector (`[sensors]`).
    pub sensors: CameraConfig,
    /// The V2X channel.
    pub channel: ChannelConfig,
    /// The ETSI generation rules (for `etsi` and `etsi-lookahead`).
    pub etsi: EtsiConfig,
    /// The metric definitions' parameters.
    pub metrics: MetricsConfig,
    /// The OBU's message sizes and network-load thresholds (`[obu]`).
    pub obu: ObuSettings,
    /// The `random` reference protocol (`[random]`).
    pub random: RandomConfig,
    /// The `novelty` reference protocol (`[novelty]`).
    pub novelty: NoveltyConfig,
}

/// The OBU parameters a run may change (`[obu]`): message sizes on air and the ψ thresholds,
/// as `DESIGN.md` reads them by default. The rest of the firmware's `ObuConfig` (the projection's
/// geometry, γ and τ from `[channel]`, one sensor description per camera) is not a key here: the
/// projection is what a trained model was trained on.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ObuSettings {
    /// BSM size on air, bytes (300: SAE J2735 with security overhead).
    pub bsm_bytes: u32,
    /// CPM header and station data, bytes (121).
    pub cpm_header_bytes: u32,
    /// Bytes per perceived object in a CPM (35).
    pub cpm_object_bytes: u32,
    /// Bytes per sensor description (one per camera) in the sensor-information container, sent
    /// once a second (35).
    pub cpm_sensor_info_bytes: u32,
    /// Channel-busy shares between ψ levels 1|2, 2|3, 3|4, 4|5 (0.30, 0.40, 0.50, 0.65: the
    /// ETSI TS 102 687 DCC reactive thresholds).
    pub psi_thresholds: [f32; 4],
}

impl Default for ObuSettings {
    fn default() -> Self {
        let paper = civs_firmware::config::ObuConfig::PAPER;
        ObuSettings {
            bsm_bytes: paper.bsm_bytes,
            cpm_header_bytes: paper.cpm_header_bytes,
            cpm_object_bytes: paper.cpm_object_bytes,
            cpm_sensor_info_bytes: paper.cpm_sensor_info_bytes,
            psi_thresholds: paper.psi_thresholds,
        }
    }
}

impl ObuSettings {
    /// Sizes within 1..=65535 bytes (the sensor container may be 0), thresholds rising strictly
    /// within (0, 1).
    fn validate(&self) -> Result<(), ConfigError> {
        let sizes = [
            ("obu.bsm_bytes", self.bsm_bytes, 1),
            ("obu.cpm_header_bytes", self.cpm_header_bytes, 1),
            ("obu.cpm_object_bytes", self.cpm_object_bytes, 1),
            ("obu.cpm_sensor_info_bytes", self.cpm_sensor_info_bytes, 0),
        ];
        for (key, value, least) in sizes {
            if !(least..=65_535).contains(&value) {
                return Err(invalid(key, value, format!("{least}..=65535 bytes")));
            }
        }
        let t = self.psi_thresholds;
        let rising = t.windows(2).all(|w| w[0] < w[1]);
        if !(rising && t[0] > 0.0 && t[3] < 1.0) {
            return Err(invalid(
                "obu.psi_thresholds",
                format!("{t:?}"),
                "four shares rising strictly within (0, 1), e.g. [0.30, 0.40, 0.50, 0.65]",
            ));
        }
        Ok(())
    }
}

impl Default for RunConfig {
    fn default() -> Self {
        RunConfig {
            map: "town02".into(),
            vehicles: 200,
            duration: 160.0,
            protocol: ProtocolKind::Periodic,
            seed: 1,
            traffic: TrafficKind::Builtin,
            net: None,
            additional: None,
            routes: None,
            fcd: None,
            model: None,
            sumo_args: Vec::new(),
            traffic_model: TrafficConfig {
                connected: 200,
                ..TrafficConfig::default()
            },
            sensors: CameraConfig::default(),
            channel: ChannelConfig::default(),
            etsi: EtsiConfig::default(),
            metrics: MetricsConfig::default(),
            obu: ObuSettings::default(),
            random: RandomConfig::default(),
            novelty: NoveltyConfig::default(),
        }
    }
}

/// Why a configuration was refused.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read config file {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file is not valid TOML for a run configuration (unknown key, wrong type, bad enum
    /// value); toml's message names the key, its line, and the allowed keys or values.
    #[error("config file {path}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// toml's message.
        message: String,
    },
    /// A value is out of its allowed range.
    #[error("{key} = {value}: allowed {allowed}")]
    Invalid {
        /// The key (dotted for nested sections).
        key: String,
        /// The value given.
        value: String,
        /// What is allowed.
        allowed: String,
    },
    /// A section's own check failed; its error (kept as the source) names the key and the
    /// allowed values.
    #[error(transparent)]
    Section(Box<dyn std::error::Error + Send + Sync + 'static>),
    /// The configuration could not be written.
    #[error("cannot serialise the configuration: {0}")]
    Serialise(String),
}

/// Most distance bins of the PRR-by-distance metric (1 m bins over 300 m fit comfortably).
pub const MAX_PRR_BINS: usize = 1000;

fn invalid(key: &str, value: impl ToString, allowed: impl ToString) -> ConfigError {
    ConfigError::Invalid {
        key: key.into(),
        value: value.to_string(),
        allowed: allowed.to_string(),
    }
}

impl RunConfig {
    /// Parse a configuration from TOML text; `origin` names it in messages.
    ///
    /// `[traffic_model] connected` is refused unless it equals `vehicles` (as in the
    /// `config.toml` of runs before it was left out): the density is `vehicles`, and a different
    /// `connected` would be silently replaced by it.
    pub fn from_toml(text: &str, origin: &Path) -> Result<Self, ConfigError> {
        let parse_error = |e: toml::de::Error| ConfigError::Parse {
            path: origin.to_path_buf(),
            message: e.to_string(),
        };
        let mut config: RunConfig = toml::from_str(text).map_err(parse_error)?;
        let table: toml::Table = toml::from_str(text).map_err(parse_error)?;
        let connected = table
            .get("traffic_model")
            .and_then(|t| t.get("connected"))
            .and_then(toml::Value::as_integer);
        if let Some(connected) = connected {
            if usize::try_from(connected).ok() != Some(config.vehicles) {
                return Err(ConfigError::Parse {
                    path: origin.to_path_buf(),
                    message: format!(
                        "traffic_model.connected = {connected} is not used: the number of \
                         connected vehicles is the key `vehicles` (here {}); set vehicles = \
                         {connected} (or --vehicles) instead and leave out connected",
                        config.vehicles
                    ),
                });
            }
        }
        // Not written into config.toml: it is `vehicles`, always.
        config.traffic_model.connected = config.vehicles;
        Ok(config)
    }

    /// Read and parse a configuration file.
    pub fn from_file(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml(&text, path)
    }

    /// The configuration as TOML, re-readable with [`RunConfig::from_toml`].
    pub fn to_toml(&self) -> Result<String, ConfigError> {
        toml::to_string(self).map_err(|e| ConfigError::Serialise(e.to_string()))
    }

    /// Leave out the keys the chosen traffic and protocol do not use, so that `config.toml`
    /// does not claim them; one warning for each, naming the key and what would use it. Sections
    /// (`[etsi]`, `[random]`, `[novelty]`, `[traffic_model]`) are always written whole, for a
    /// rerun with another protocol, but one set to other than its defaults that this run does
    /// not use gets a warning too.
    pub fn clear_unused(&mut self) -> Vec<String> {
        let mut warnings = Vec::new();
        let traffic = self.traffic.name();
        let mut clear = |key: &str, slot: &mut Option<PathBuf>, used_by: &str| {
            if let Some(path) = slot.take() {
                warnings.push(format!(
                    "{key} = {} is not used with traffic = {traffic} (only {used_by}); it is left \
                     out of config.toml",
                    path.display()
                ));
            }
        };
        match self.traffic {
            TrafficKind::Builtin => {
                clear("net", &mut self.net, "traffic = sumo or fcd read a network");
                clear(
                    "additional",
                    &mut self.additional,
                    "traffic = sumo or fcd read SUMO polygons",
                );
                clear(
                    "routes",
                    &mut self.routes,
                    "traffic = sumo or fcd read SUMO routes",
                );
                clear("fcd", &mut self.fcd, "traffic = fcd replays a trace");
            }
            TrafficKind::Sumo => clear("fcd", &mut self.fcd, "traffic = fcd replays a trace"),
            TrafficKind::Fcd => {}
        }
        if self.traffic != TrafficKind::Sumo && !self.sumo_args.is_empty() {
            warnings.push(format!(
                "sumo_args = {:?} are not used with traffic = {traffic} (only traffic = sumo \
                 starts SUMO); they are left out of config.toml",
                self.sumo_args
            ));
            self.sumo_args.clear();
        }
        let protocol = self.protocol.name();
        if self.protocol != ProtocolKind::Drl {
            if let Some(model) = self.model.take() {
                warnings.push(format!(
                    "model = {} is not used by protocol = {protocol} (only drl decides with a \
                     model blob); it is left out of config.toml",
                    model.display()
                ));
            }
        }
        let etsi_protocol = matches!(
            self.protocol,
            ProtocolKind::Etsi | ProtocolKind::EtsiLookahead | ProtocolKind::EtsiDcc
        );
        let sections = [
            (
                "[etsi]",
                self.etsi != EtsiConfig::default() && !etsi_protocol,
                "etsi, etsi-lookahead and etsi-dcc",
            ),
            (
                "[random]",
                self.random != RandomConfig::default() && self.protocol != ProtocolKind::Random,
                "random",
            ),
            (
                "[novelty]",
                self.novelty != NoveltyConfig::default() && self.protocol != ProtocolKind::Novelty,
                "novelty",
            ),
        ];
        for (section, unused, users) in sections {
            if unused {
                warnings.push(format!(
                    "{section} differs from its defaults but protocol = {protocol} does not use \
                     it (only {users} do)"
                ));
            }
        }
        let generated = match self.traffic {
            TrafficKind::Builtin => true,
            TrafficKind::Sumo => self.routes.is_none(),
            TrafficKind::Fcd => false,
        };
        let mut model = self.traffic_model.clone();
        model.connected = TrafficConfig::default().connected;
        if !generated && model != TrafficConfig::default() {
            warnings.push(format!(
                "[traffic_model] differs from its defaults but is not used with traffic = \
                 {traffic}{} (the road users come from {})",
                if self.traffic == TrafficKind::Sumo {
                    " and routes"
                } else {
                    ""
                },
                if self.traffic == TrafficKind::Sumo {
                    "the routes"
                } else {
                    "the trace"
                }
            ));
        }
        warnings
    }

    /// Ticks of 100 ms the run simulates.
    pub fn ticks(&self) -> u32 {
        (self.duration / crate::TICK_S + 1e-6).floor() as u32
    }

    /// Check every value against its allowed range and the combination of keys.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.traffic == TrafficKind::Builtin && !BUILTIN_MAPS.contains(&self.map.as_str()) {
            return Err(invalid("map", &self.map, BUILTIN_MAPS.join(", ")));
        }
        if !(1..=1000).contains(&self.vehicles) {
            return Err(invalid("vehicles", self.vehicles, "1..=1000"));
        }
        if !(self.duration.is_finite() && self.duration >= 0.1 && self.duration <= 86_400.0) {
            return Err(invalid("duration", self.duration, "0.1..=86400 seconds"));
        }
        let need = |key: &str, value: &Option<PathBuf>, why: &str| match value {
            Some(_) => Ok(()),
            None => Err(invalid(key, "(missing)", why)),
        };
        match self.traffic {
            TrafficKind::Builtin => {}
            TrafficKind::Sumo => {
                // Without routes, random trips are generated for `vehicles` connected cars.
                need("net", &self.net, "a SUMO .net.xml path with traffic = sumo")?;
            }
            TrafficKind::Fcd => {
                need("net", &self.net, "a SUMO .net.xml path with traffic = fcd")?;
                need("fcd", &self.fcd, "a SUMO FCD .xml path with traffic = fcd")?;
            }
        }
        if self.protocol == ProtocolKind::Drl {
            need(
                "model",
                &self.model,
                "a model blob path with protocol = drl",
            )?;
        }
        self.etsi.validate().map_err(|e| match e {
            crate::protocols::ProtocolError::EtsiParameter {
                key,
                value,
                allowed,
            } => invalid(&format!("etsi.{key}"), value, allowed),
            other => ConfigError::Section(Box::new(other)),
        })?;
        self.obu.validate()?;
        let share = self.random.transmit_share;
        if !(0.0..=1.0).contains(&share) {
            return Err(invalid(
                "random.transmit_share",
                share,
                "a share within 0..=1",
            ));
        }
        let radius = self.novelty.radius_m;
        if !(radius.is_finite() && radius >= 0.0) {
            return Err(invalid(
                "novelty.radius_m",
                radius,
                "a finite distance ≥ 0 m",
            ));
        }
        // The loop steps one tick of 100 ms; the channel's τ is that tick (Eq. 1).
        if (self.channel.tau_s - crate::TICK_S).abs() > 1e-9 {
            return Err(invalid(
                "channel.tau_s",
                self.channel.tau_s,
                "0.1 s: the simulation steps 100 ms ticks and τ is the tick (Eq. 1)",
            ));
        }
        // Their messages name the key (`sensors.…`, `channel.…`) and the allowed values.
        self.sensors
            .validate()
            .map_err(|e| ConfigError::Section(Box::new(e)))?;
        self.channel
            .validate()
            .map_err(|e| ConfigError::Section(Box::new(e)))?;
        let m = &self.metrics;
        if !(m.eval_radius_m > 0.0 && m.eval_radius_m.is_finite()) {
            return Err(invalid(
                "metrics.eval_radius_m",
                m.eval_radius_m,
                "a finite number > 0",
            ));
        }
        if !(1..=100).contains(&m.window_ticks) {
            return Err(invalid("metrics.window_ticks", m.window_ticks, "1..=100"));
        }
        if !(m.prr_bin_m > 0.0 && m.prr_range_m >= m.prr_bin_m && m.prr_range_m.is_finite()) {
            return Err(invalid(
                "metrics.prr_range_m / prr_bin_m",
                format!("{} / {}", m.prr_range_m, m.prr_bin_m),
                "0 < prr_bin_m ≤ prr_range_m, finite",
            ));
        }
        // Receptions only happen within the communication range, and every bin costs memory.
        if f64::from(m.prr_range_m) > self.channel.range_m {
            return Err(invalid(
                "metrics.prr_range_m",
                m.prr_range_m,
                format!("at most channel.range_m = {} m", self.channel.range_m),
            ));
        }
        if m.prr_range_m / m.prr_bin_m > MAX_PRR_BINS as f32 {
            return Err(invalid(
                "metrics.prr_bin_m",
                m.prr_bin_m,
                format!("at least prr_range_m / {MAX_PRR_BINS} (at most {MAX_PRR_BINS} bins)"),
            ));
        }
        Ok(())
    }
}
