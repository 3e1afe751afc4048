//! The keys of one run as `civs` flags ([`RunArgs`]), shared by the commands that run the world
//! (`simulate`, `bench sim`, `hil`): each flag overrides the `--config` file.

use std::path::PathBuf;

use clap::Args;

use crate::config::{RunConfig, TrafficKind};
use crate::protocols::ProtocolKind;

/// The keys of a run, each overriding the `--config` file (and the file the defaults).
#[derive(Debug, Clone, Default, Args)]
pub struct RunArgs {
    /// TOML file with any of the keys below and the sections traffic_model, sensors, channel,
    /// etsi, metrics and obu (a run's DIR/config.toml is one, with every key; `civs defaults`
    /// prints them all with their defaults). Flags override it.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Built-in map: town01 (≈394 m × 329 m, 20 junctions) or town02 (≈202 m × 202 m, 16
    /// junctions) [default: town02]. Ignored with --traffic sumo|fcd (the network brings roads).
    #[arg(long)]
    pub map: Option<String>,
    /// Connected vehicles (density), 1–1000 [default: 200].
    #[arg(long)]
    pub vehicles: Option<usize>,
    /// Simulated time, seconds, in 100 ms ticks [default: 160].
    #[arg(long, value_name = "SECONDS")]
    pub duration: Option<f64>,
    /// CPM protocol [default: periodic].
    #[arg(long, value_enum)]
    pub protocol: Option<ProtocolKind>,
    /// Seed of every random draw (traffic, detection, channel) [default: 1].
    #[arg(long)]
    pub seed: Option<u64>,
    /// Traffic source [default: builtin].
    #[arg(long, value_enum)]
    pub traffic: Option<TrafficKind>,
    /// SUMO network (.net.xml), for --traffic sumo|fcd.
    #[arg(long, value_name = "FILE")]
    pub net: Option<PathBuf>,
    /// SUMO additional file (polygons/POIs used as occluders), optional.
    #[arg(long, value_name = "FILE")]
    pub additional: Option<PathBuf>,
    /// SUMO routes (.rou.xml) for --traffic sumo (without: random trips for --vehicles cars),
    /// or the vehicle types of an FCD trace.
    #[arg(long, value_name = "FILE")]
    pub routes: Option<PathBuf>,
    /// SUMO FCD trace (fcd-export .xml), for --traffic fcd.
    #[arg(long, value_name = "FILE")]
    pub fcd: Option<PathBuf>,
    /// Firmware model blob, for --protocol drl.
    #[arg(long, value_name = "FILE")]
    pub model: Option<PathBuf>,
    /// An option for `sumo` itself, with --traffic sumo (repeat it: `--sumo-arg=--time-to-teleport
    /// --sumo-arg=60`). Appended to the file's `sumo_args`.
    #[arg(long = "sumo-arg", value_name = "ARG", allow_hyphen_values = true)]
    pub sumo_args: Vec<String>,
}

impl RunArgs {
    /// The configuration: the file (or the defaults) with the flags applied, validated.
    pub fn resolve(&self) -> anyhow::Result<RunConfig> {
        let mut c = match &self.config {
            Some(path) => RunConfig::from_file(path)?,
            None => RunConfig::default(),
        };
        if let Some(v) = &self.map {
            c.map = v.clone();
        }
        if let Some(v) = self.vehicles {
            c.vehicles = v;
        }
        if let Some(v) = self.duration {
            c.duration = v;
        }
        if let Some(v) = self.protocol {
            c.protocol = v;
        }
        if let Some(v) = self.seed {
            c.seed = v;
        }
        if let Some(v) = self.traffic {
            c.traffic = v;
        }
        for (flag, slot) in [
            (&self.net, &mut c.net),
            (&self.additional, &mut c.additional),
            (&self.routes, &mut c.routes),
            (&self.fcd, &mut c.fcd),
            (&self.model, &mut c.model),
        ] {
            if let Some(v) = flag {
                *slot = Some(v.clone());
            }
        }
        c.sumo_args.extend(self.sumo_args.iter().cloned());
        // The density is `vehicles`; the traffic model's own count follows it.
        c.traffic_model.connected = c.vehicles;
        c.validate()?;
        for warning in self.unused_flags(&c).into_iter().chain(c.clear_unused()) {
            eprintln!("warning: {warning}");
        }
        Ok(c)
    }

    /// Warnings for the flags given that `config` has no use for and that stay in it (their
    /// keys are not optional): `--map` with a SUMO network, `--vehicles` with routes or a trace.
    fn unused_flags(&self, config: &RunConfig) -> Vec<String> {
        let traffic = config.traffic.name();
        let mut warnings = Vec::new();
        if let (Some(map), false) = (&self.map, config.traffic == TrafficKind::Builtin) {
            warnings.push(format!(
                "--map {map} is not used with --traffic {traffic}: the network (--net) brings \
                 the roads"
            ));
        }
        let brought_by = match config.traffic {
            TrafficKind::Builtin => None,
            TrafficKind::Sumo => config.routes.as_ref().map(|_| "the routes (--routes)"),
            TrafficKind::Fcd => Some("the trace (--fcd)"),
        };
        if let (Some(n), Some(source)) = (self.vehicles, brought_by) {
            warnings.push(format!(
                "--vehicles {n} is not used with --traffic {traffic}: {source} bring the \
                 vehicles; metrics.json's `vehicles` counts those simulated"
            ));
        }
        warnings
    }
}
