//! The `civs` command: `simulate`, `bench sim` and `plot`.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::{Args, Parser, Subcommand};

use crate::config::{RunConfig, TrafficKind};
use crate::protocols::ProtocolKind;
use crate::sim;

/// CIVS: the connected-vehicle world of Aoki, Higuchi, Altintas (IEEE IV 2020) — maps, traffic,
/// occluding cameras, the V2X channel, CPM protocols and the paper's metrics.
#[derive(Debug, Parser)]
#[command(name = "civs", version, about)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Simulate one run and write DIR/metrics.json, DIR/ticks.csv and DIR/config.toml.
    Simulate(SimulateArgs),
    /// Measure the simulator's speed.
    Bench {
        /// What to measure.
        #[command(subcommand)]
        what: BenchCommand,
    },
    /// Host-in-the-loop: some vehicles' decisions made by `civs-obu` processes over the wire,
    /// each checked against the in-process firmware (non-zero exit on any mismatch).
    Hil(crate::hil::HilArgs),
    /// The paper's evaluation end to end: every protocol, density and seed on town02 and the
    /// model's training-time checkpoints, then Figures 7–9, results.json/.csv and REPORT.md.
    Reproduce(crate::reproduce::ReproduceArgs),
    /// Chart the metrics of one or more runs (their output directories) side by side.
    Plot(PlotArgs),
    /// Print the default configuration: every key of `--config` files with its default value,
    /// as TOML (save it, edit it, pass it with `--config`).
    Defaults,
    /// Train the paper's DQN on the simulated world: checkpoints, learning curve on held-out
    /// runs (seeds training never used), final weights, int8 blob and ONNX (needs a build with `--features train`).
    #[cfg(feature = "train")]
    Train(crate::train_cmd::TrainArgs),
    /// Record the states the firmware builds for every connected vehicle while deciding with a
    /// model blob (the `drl` protocol), as 160-byte compact states: calibration data for
    /// `civs-model quantize`.
    RecordStates(RecordArgs),
    /// Check that the firmware computes what was trained: tract-onnx runs the float ONNX on
    /// states recorded on town02, against the firmware's f32 and int8 paths; prints one table,
    /// fails when a bound fails (needs `--features train`).
    #[cfg(feature = "train")]
    Verify(crate::train_cmd::VerifyArgs),
    /// Write a trained checkpoint's float network (`weights.bin`) as ONNX, as `civs train`
    /// writes the last one's (needs `--features train`).
    #[cfg(feature = "train")]
    ExportOnnx(crate::train_cmd::ExportArgs),
}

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

/// `civs simulate`.
#[derive(Debug, Clone, Args)]
pub struct SimulateArgs {
    /// The run's keys.
    #[command(flatten)]
    pub run: RunArgs,
    /// Output directory (created).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// No progress bar (it is hidden anyway when stderr is not a terminal).
    #[arg(long)]
    pub quiet: bool,
}

/// `civs bench …`.
#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Simulated seconds per wall second of one run (release build recommended), with the
    /// machine it ran on. Defaults: town02, 200 vehicles, periodic, 160 s. With `--traffic sumo
    /// --net NET [--routes R]`: SUMO alone on the same routes (generated ones without --routes),
    /// then SUMO answering the co-simulation's TraCI subscriptions while civs only reads them (the
    /// least a co-simulation can take), then the co-simulation, back to back (`--rounds N` times,
    /// in turn), the ratios of their wall times and SUMO's own CPU time in each.
    Sim {
        /// The run's keys.
        #[command(flatten)]
        run: RunArgs,
        /// With --traffic sumo and no --routes: also write the routes generated for the run to
        /// FILE, to run SUMO (or `scripts/sumo-traci-cost.py`) on the very same traffic.
        #[arg(long, value_name = "FILE", conflicts_with = "routes")]
        save_routes: Option<PathBuf>,
        /// With --traffic sumo: rounds of the three runs in turn; medians and ranges are printed
        /// (on a shared machine a single round's ratios can be off by half).
        #[arg(long, value_name = "N", default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=100))]
        rounds: u32,
    },
    /// UDP round trips host ↔ one civs-obu (loopback, or --connect across a veth pair):
    /// p50/p99/p99.9 and decisions per second.
    Udp(crate::hil::bench::BenchUdpArgs),
}

/// `civs plot`.
#[derive(Debug, Clone, Args)]
pub struct PlotArgs {
    /// Run directories (each with a metrics.json).
    #[arg(required = true, value_name = "DIR")]
    pub runs: Vec<PathBuf>,
    /// The chart: .svg or .png.
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
}

/// `civs record-states`.
#[derive(Debug, Clone, Args)]
pub struct RecordArgs {
    /// The model blob the vehicles decide with.
    #[arg(long, value_name = "FILE")]
    pub model: PathBuf,
    /// Built-in map.
    #[arg(long, default_value = "town01")]
    pub map: String,
    /// Densities, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "50,100,150,200")]
    pub vehicles: Vec<u32>,
    /// Simulated seconds per density.
    #[arg(long, default_value_t = 20.0)]
    pub seconds: f64,
    /// Seed of the runs.
    #[arg(long, default_value_t = 3001)]
    pub seed: u64,
    /// Keep this many states, spread evenly over the recording.
    #[arg(long, default_value_t = 500)]
    pub keep: usize,
    /// Where to write them.
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
}

fn record_states(args: &RecordArgs) -> anyhow::Result<()> {
    use civs_model::env::{Environment as _, Episode};
    let blob = civs_model::blob_file::read_blob_file(&args.model)?;
    let mut env = crate::env::SimEnvironment {
        base: RunConfig::default(),
        reward: crate::sim::RewardConfig::default(),
    };
    let mut recorder = crate::env::RecordingAgent::new(&blob)?;
    for &vehicles in &args.vehicles {
        let episode = Episode {
            map: args.map.clone(),
            vehicles,
            seed: args.seed,
            duration_s: args.seconds,
        };
        env.run_episode(&episode, &mut recorder, &mut |_, _| {})?;
    }
    let all = &recorder.states;
    anyhow::ensure!(!all.is_empty(), "no vehicle-tick was recorded");
    let step = (all.len() / args.keep.max(1)).max(1);
    let kept: Vec<u8> = all
        .iter()
        .step_by(step)
        .take(args.keep)
        .flatten()
        .copied()
        .collect();
    std::fs::write(&args.out, &kept)
        .with_context(|| format!("cannot write {}", args.out.display()))?;
    eprintln!(
        "civs record-states: {} states recorded, {} kept in {}",
        all.len(),
        kept.len() / civs_firmware::window::COMPACT_LEN,
        args.out.display()
    );
    Ok(())
}

/// Run the command line.
pub fn main(cli: Cli) -> anyhow::Result<()> {
    if matches!(cli.command, Command::Simulate(_) | Command::Bench { .. }) {
        // SIGINT / SIGTERM / SIGHUP kill and reap a SUMO child and remove its files first.
        if let Err(e) = crate::sumo::clean_up_on_signals() {
            eprintln!("warning: cannot handle signals ({e}): an interrupted SUMO run may leave its child and temporary files behind");
        }
    }
    match cli.command {
        Command::Simulate(args) => simulate(&args),
        Command::Bench {
            what:
                BenchCommand::Sim {
                    run,
                    save_routes,
                    rounds,
                },
        } => bench_sim(&run, save_routes.as_deref(), rounds),
        Command::Bench {
            what: BenchCommand::Udp(args),
        } => crate::hil::bench::main(&args),
        Command::Plot(args) => crate::plot::plot(&args.runs, &args.out),
        Command::Reproduce(args) => crate::reproduce::main(&args),
        #[cfg(feature = "train")]
        Command::Train(args) => crate::train_cmd::train_command(&args),
        #[cfg(feature = "train")]
        Command::Verify(args) => crate::train_cmd::verify_command(&args),
        #[cfg(feature = "train")]
        Command::ExportOnnx(args) => crate::train_cmd::export_command(&args),
        Command::Hil(args) => crate::hil::main(&args),
        Command::RecordStates(args) => record_states(&args),
        Command::Defaults => {
            print_out(&format!(
                "{DEFAULTS_HEADER}{}",
                RunConfig::default().to_toml()?
            ))?;
            Ok(())
        }
    }
}

/// What `civs defaults` prints before the keys.
const DEFAULTS_HEADER: &str = "\
# civs run configuration: every key with its default (`civs defaults`). Pass an edited copy with
# `civs simulate --config FILE`; flags given on the command line override it. Units: metres,
# seconds, m/s, degrees for camera angles, bits per second for channel.gamma_bps, bytes for the
# [obu] message sizes. The meaning, unit and allowed values of each key are in `cargo doc -p
# civs-sim` (modules config, traffic, sensors, channel, protocols, metrics); a bad value is
# refused with its key and allowed values.

";

fn progress_bar(total: u32, quiet: bool) -> indicatif::ProgressBar {
    if quiet || !std::io::stderr().is_terminal() {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(u64::from(total));
    let style = indicatif::ProgressStyle::with_template(
        "{elapsed_precise} [{bar:40}] {pos}/{len} ticks ({per_sec}, eta {eta})",
    );
    if let Ok(style) = style {
        bar.set_style(style.progress_chars("=> "));
    }
    bar
}

fn simulate(args: &SimulateArgs) -> anyhow::Result<()> {
    let config = args.run.resolve()?;
    let metrics_path = args.out.join("metrics.json");
    // Locked for the whole run (sumo.log is written while SUMO runs); an earlier run's outputs
    // are removed, so they cannot pass for this run's if this one fails.
    let out = sim::OutputDir::claim(&args.out)?;
    let world = sim::build_world_at(&config, Some(out.path()))?;
    for w in &world.warnings {
        eprintln!("warning: {w}");
    }
    let bar = progress_bar(config.ticks(), args.quiet);
    let result = sim::run_in_world(&config, &world.map, world.traffic, &mut |done, _| {
        bar.set_position(u64::from(done))
    })?;
    bar.finish_and_clear();
    out.write(&config, &result.rows, &result.report)?;
    if result.report.ended_early {
        // Written as complete for the time that was simulated, but say so: a trace shorter than
        // --duration is easy to miss in metrics.json alone.
        eprintln!(
            "warning: the traffic source ended after {} s of the {} s asked for; metrics cover \
             the simulated time only (\"ended_early\": true in metrics.json)",
            result.report.sim_seconds, config.duration
        );
    }
    let asked = result.report.vehicles_configured as u64;
    if config.traffic == TrafficKind::Sumo
        && config.routes.is_none()
        && result.report.vehicles != asked
    {
        // Generated trips depart over the run; some may not have started, or not fit the network.
        eprintln!(
            "note: {} of the {asked} connected cars asked for took part (\"vehicles\" in \
             metrics.json; \"vehicles_configured\" is {asked})",
            result.report.vehicles
        );
    }
    if !args.quiet {
        for note in &result.notes {
            eprintln!("{note}");
        }
        eprintln!(
            "{} s simulated in {:.1} s; metrics in {}",
            result.report.sim_seconds,
            result.report.wall_seconds,
            metrics_path.display()
        );
    }
    Ok(())
}

/// The CPU model and core count, from `/proc/cpuinfo` and the OS.
pub fn machine_description() -> String {
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    let model = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|text| {
            text.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, v)| v.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    format!("{cores} cores available, {model}")
}

fn bench_sim(run: &RunArgs, save_routes: Option<&Path>, rounds: u32) -> anyhow::Result<()> {
    let config = run.resolve()?;
    if config.traffic == TrafficKind::Sumo {
        return bench_sumo(&config, save_routes, rounds);
    }
    if save_routes.is_some() {
        anyhow::bail!("--save-routes needs --traffic sumo (only a SUMO run generates routes)");
    }
    if rounds != 1 {
        anyhow::bail!(
            "--rounds needs --traffic sumo (run `civs bench sim` again for another round)"
        );
    }
    let result = sim::run(&config, &mut |_, _| {})?;
    let r = &result.report;
    let speed = r.sim_seconds / r.wall_seconds.max(1e-9);
    let build = if cfg!(debug_assertions) {
        "debug build (use --release)"
    } else {
        "release build"
    };
    let st = &result.stages;
    print_out(&format!(
        "civs bench sim: {} {} vehicles, {}, {} s simulated in {:.3} s wall = {:.1}× real time\n\
         machine: {}; {build}; rayon threads: {}\n\
         stages (wall s; a tick's protocols, channel and metrics run alongside the next tick's \
         traffic and sensing, so they overlap): traffic {:.3}, sensing {:.3}, protocols {:.3}, channel {:.3}, metrics {:.3}\n",
        r.map,
        r.vehicles,
        r.protocol,
        r.sim_seconds,
        r.wall_seconds,
        speed,
        machine_description(),
        rayon::current_num_threads(),
        st.traffic.as_secs_f64(),
        st.sensing.as_secs_f64(),
        st.protocols.as_secs_f64(),
        st.channel.as_secs_f64(),
        st.metrics.as_secs_f64()
    ))
}

/// `civs bench sim --traffic sumo`: on the run's routes (the trips the run would generate,
/// written to a temporary file, without `--routes`), `rounds` rounds of three runs in turn: SUMO
/// alone, SUMO over TraCI (the co-simulation's traffic alone, [`traci_alone`]: its floor) and the
/// co-simulation; their wall times, the co-simulation's ratios to the other two (medians of the
/// rounds' own ratios, so that each compares runs made minutes apart at most), and SUMO's own CPU
/// time in each. Each run is timed whole: SUMO's start, loading the network and routes, every
/// step; for the other two also reading the network and placing the occluders, and SUMO's close.
fn bench_sumo(config: &RunConfig, save_routes: Option<&Path>, rounds: u32) -> anyhow::Result<()> {
    use crate::sumo::{find_sumo, net::read_roads, trips::write_random_trips};
    let net = config
        .net
        .as_deref()
        .context("--traffic sumo needs --net")?;
    let install = find_sumo()?;
    let leftovers = crate::sumo::cleanup::Leftovers::new();
    let mut cosim = config.clone();
    let (routes, generated) = match &config.routes {
        Some(r) => {
            if save_routes.is_some() {
                // (`--routes` on the command line is refused by clap; this is `routes` from
                // `--config`.)
                anyhow::bail!(
                    "--save-routes writes generated routes, and this run has its own ({}): drop \
                     one of the two",
                    r.display()
                );
            }
            (r.clone(), false)
        }
        None => {
            let dir = std::env::temp_dir().join(format!("civs-bench-{}", std::process::id()));
            leftovers
                .create_temp_dir(&dir)
                .with_context(|| format!("cannot create {}", dir.display()))?;
            let info = read_roads(net)?;
            let mut warnings = Vec::new();
            let spec = sim::trip_spec(config, &info, &mut warnings)?;
            for w in &warnings {
                eprintln!("warning: {w}");
            }
            let file = dir.join("civs-trips.rou.xml");
            write_random_trips(&info, &spec, config.seed, &file)?;
            if let Some(to) = save_routes {
                std::fs::copy(&file, to).with_context(|| {
                    format!("cannot write the generated routes to {}", to.display())
                })?;
            }
            // As the run would pass it for its own generated trips.
            cosim
                .sumo_args
                .splice(0..0, ["--ignore-route-errors".to_string(), "true".into()]);
            (file, true)
        }
    };
    cosim.routes = Some(routes.clone());
    let mut args: Vec<String> = vec![
        "-n".into(),
        net.display().to_string(),
        "-r".into(),
        routes.display().to_string(),
        "--step-length".into(),
        "0.1".into(),
        "--seed".into(),
        config.seed.to_string(),
        "--no-step-log".into(),
        "true".into(),
        "--end".into(),
        format!("{}", f64::from(config.ticks()) / 10.0),
    ];
    if generated {
        args.extend(["--ignore-route-errors".into(), "true".into()]);
    }
    args.extend(config.sumo_args.iter().cloned());

    let mut samples = Vec::with_capacity(rounds as usize);
    let mut last = None;
    for _ in 0..rounds {
        let (sample, result) = bench_round(&install, &args, &cosim, &leftovers)?;
        samples.push(sample);
        last = Some(result);
    }
    let result = last.context("--rounds must be at least 1")?;
    let r = &result.report;
    let build = if cfg!(debug_assertions) {
        "debug build (use --release)"
    } else {
        "release build"
    };
    let users = r.road_users;
    // The median of one figure of the rounds with its unit and, over several rounds, its range.
    let figure = |f: &dyn Fn(&RoundSample) -> f64, digits: usize, unit: &str| {
        let mut v: Vec<f64> = samples.iter().map(f).collect();
        v.sort_by(f64::total_cmp);
        let median = v[v.len() / 2] * 0.5 + v[(v.len() - 1) / 2] * 0.5;
        match (v.first(), v.last()) {
            (Some(lo), Some(hi)) if v.len() > 1 => {
                format!("{median:.digits$}{unit} ({lo:.digits$}–{hi:.digits$}{unit})")
            }
            _ => format!("{median:.digits$}{unit}"),
        }
    };
    let rounds_note = if rounds == 1 {
        String::new()
    } else {
        format!("; medians of {rounds} rounds of the three in turn, ratios within each round")
    };
    let sumo_home = match (&install.home, std::env::var_os("SUMO_HOME")) {
        (Some(home), None) => format!("SUMO_HOME={} ", home.display()),
        _ => String::new(),
    };
    let sumo_cpu = if samples.iter().all(|s| s.cpu.is_some()) {
        let cpu = |i: usize| move |s: &RoundSample| s.cpu.map_or(0.0, |c| c[i]);
        let times = |i: usize| move |s: &RoundSample| s.cpu.map_or(0.0, |c| c[i] / c[0].max(1e-9));
        format!(
            "SUMO's own CPU: alone {}; over TraCI {} = {}; in the co-simulation {} = {}\n",
            figure(&cpu(0), 3, " s"),
            figure(&cpu(1), 3, " s"),
            figure(&times(1), 2, "×"),
            figure(&cpu(2), 3, " s"),
            figure(&times(2), 2, "×"),
        )
    } else {
        String::new()
    };
    print_out(&format!(
        "civs bench sim --traffic sumo: {} ({} connected cars, {} others), {}, {} s at 0.1 s steps{rounds_note}\n\
         SUMO alone:      {} wall  ({sumo_home}{} {})\n\
         SUMO over TraCI: {} wall  ({} SUMO alone: SUMO answering the co-simulation's \
         subscriptions while civs only reads the network and the replies; the least the co-simulation can take)\n\
         co-simulation:   {} wall  (civs simulate --traffic sumo on the same routes)\n\
         ratio: {} SUMO alone, {} SUMO over TraCI\n\
         {sumo_cpu}\
         machine: {}; {build}; rayon threads: {}\n\
         co-simulation stages of the last round (wall s, overlapping): waiting for SUMO {:.3}, sensing {:.3}, protocols {:.3}, channel {:.3}, metrics {:.3}\n",
        net.display(),
        users.connected_cars,
        users.cars + users.buses + users.trucks + users.bicycles + users.pedestrians,
        r.protocol,
        r.sim_seconds,
        figure(&|s| s.alone, 3, " s"),
        install.sumo.display(),
        args.join(" "),
        figure(&|s| s.traci, 3, " s"),
        figure(&|s| s.traci / s.alone.max(1e-9), 2, "×"),
        figure(&|s| s.together, 3, " s"),
        figure(&|s| s.together / s.alone.max(1e-9), 2, "×"),
        figure(&|s| s.together / s.traci.max(1e-9), 2, "×"),
        machine_description(),
        rayon::current_num_threads(),
        result.stages.traffic.as_secs_f64(),
        result.stages.sensing.as_secs_f64(),
        result.stages.protocols.as_secs_f64(),
        result.stages.channel.as_secs_f64(),
        result.stages.metrics.as_secs_f64(),
    ))
}

/// One round of `civs bench sim --traffic sumo`: wall seconds of SUMO alone, SUMO over TraCI and
/// the co-simulation, and SUMO's own CPU seconds in each (where the OS reports it).
struct RoundSample {
    alone: f64,
    traci: f64,
    together: f64,
    cpu: Option<[f64; 3]>,
}

/// Runs one round (see [`bench_sumo`]) and returns it with the co-simulation's result. SUMO
/// alone is started as the co-simulation starts SUMO (the same environment: with `SUMO_HOME` set,
/// SUMO validates its XML inputs, which costs it time), each SUMO is reaped before the next
/// starts, so the CPU time of the children reaped in between is that SUMO's.
fn bench_round(
    install: &crate::sumo::SumoInstall,
    args: &[String],
    cosim: &RunConfig,
    leftovers: &crate::sumo::cleanup::Leftovers,
) -> anyhow::Result<(RoundSample, sim::RunResult)> {
    let cpu_before = reaped_children_cpu();
    let started = std::time::Instant::now();
    let (child, stderr) = crate::sumo::spawn_sumo(install, args, None, leftovers)
        .context("cannot start SUMO alone")?;
    let status = child.wait_polling();
    let alone = started.elapsed().as_secs_f64();
    if !status.is_some_and(|s| s.success()) {
        stderr.wait_closed();
        anyhow::bail!(
            "SUMO alone failed ({}); last lines of its stderr:\n{}",
            status.map_or("no exit status".into(), |s| s.to_string()),
            stderr.text()
        );
    }
    let cpu_alone = reaped_children_cpu();
    let traci = traci_alone(cosim)?;
    let cpu_traci = reaped_children_cpu();
    let started = std::time::Instant::now();
    let world = sim::build_world(cosim)?;
    let result = sim::run_in_world(cosim, &world.map, world.traffic, &mut |_, _| {})?;
    let together = started.elapsed().as_secs_f64();
    let cpu_together = reaped_children_cpu();
    let cpu = match (cpu_before, cpu_alone, cpu_traci, cpu_together) {
        (Some(b), Some(a), Some(t), Some(c)) => Some([a - b, t - a, c - t]),
        _ => None,
    };
    Ok((
        RoundSample {
            alone,
            traci,
            together,
            cpu,
        },
        result,
    ))
}

/// The co-simulation's traffic alone: SUMO started as the run starts it, with the run's
/// subscriptions, stepped through the run's ticks by the reader thread, each tick's road users
/// taken and dropped, then closed. Wall seconds, timed whole as the co-simulation is (from
/// reading the network and placing its occluders to SUMO's close). SUMO computes and sends the
/// same state as in the co-simulation and civs does only what it must to receive it, so this is
/// the least the co-simulation can take, whatever civs does per tick.
fn traci_alone(cosim: &RunConfig) -> anyhow::Result<f64> {
    let started = std::time::Instant::now();
    let mut world = sim::build_world(cosim).context("SUMO over TraCI")?;
    for tick in 0..cosim.ticks() {
        match world.traffic.step(crate::TICK_S as f32) {
            Ok(_) => {}
            Err(crate::world::TrafficError::Ended { .. }) => {
                eprintln!(
                    "note: SUMO over TraCI: the traffic ended after {tick} of {} ticks",
                    cosim.ticks()
                );
                break;
            }
            Err(e) => return Err(e).context("SUMO over TraCI failed"),
        }
    }
    world.traffic.finish();
    drop(world);
    Ok(started.elapsed().as_secs_f64())
}

/// The user and system CPU seconds of this process's children that have been reaped so far
/// (`getrusage(RUSAGE_CHILDREN)`); `None` where that is not available.
fn reaped_children_cpu() -> Option<f64> {
    #[cfg(unix)]
    {
        // SAFETY: `getrusage` only writes the `rusage` it is given, which lives on this stack.
        let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
        if unsafe { libc::getrusage(libc::RUSAGE_CHILDREN, &mut usage) } != 0 {
            return None;
        }
        let seconds = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
        Some(seconds(usage.ru_utime) + seconds(usage.ru_stime))
    }
    #[cfg(not(unix))]
    {
        None
    }
}

/// Writes `text` to standard output; a closed pipe (`civs bench sim | head -1`) ends the output
/// quietly instead of failing.
fn print_out(text: &str) -> anyhow::Result<()> {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    match out.write_all(text.as_bytes()).and_then(|()| out.flush()) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        written => written.context("cannot write to standard output"),
    }
}

/// `e` and its causes on one line, as `civs` prints an error: each cause after a `: `, left out
/// where the text before it already ends with it (most of the errors here name their source in
/// their own message, as `cannot read model blob PATH: No such file or directory` does).
pub fn error_report(e: &anyhow::Error) -> String {
    let mut out = e.to_string();
    for cause in e.chain().skip(1) {
        let text = cause.to_string();
        // A cause the text already ends with, after a `: ` (or as all of it).
        let named = out == text || out.ends_with(&format!(": {text}"));
        if !named {
            out.push_str(": ");
            out.push_str(&text);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::error_report;

    #[derive(Debug, thiserror::Error)]
    #[error("cannot read model blob m.blob: {source}")]
    struct Named {
        #[source]
        source: std::io::Error,
    }

    #[test]
    fn a_cause_the_message_already_names_is_printed_once() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "No such file");
        let e = anyhow::Error::new(Named { source: io });
        assert_eq!(
            error_report(&e),
            "cannot read model blob m.blob: No such file"
        );
    }

    #[test]
    fn a_cause_that_only_ends_a_word_of_the_message_is_still_printed() {
        let io = std::io::Error::new(std::io::ErrorKind::TimedOut, "timed out");
        let e = anyhow::Error::new(io).context("SUMO connection timed out");
        assert_eq!(error_report(&e), "SUMO connection timed out: timed out");
    }

    #[test]
    fn a_context_and_a_cause_it_does_not_name_are_joined() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "No such file");
        let e = anyhow::Error::new(Named { source: io }).context("run drl-101");
        assert_eq!(
            error_report(&e),
            "run drl-101: cannot read model blob m.blob: No such file"
        );
    }
}
