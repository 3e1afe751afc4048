//! The `civs` command: `simulate`, `bench` (its `sim` in `bench_cmd.rs`), `plot`.

use std::io::IsTerminal;
use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, Parser, Subcommand};

use crate::config::{RunConfig, TrafficKind};
use crate::console::print_out;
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

pub use crate::run_args::RunArgs;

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
        } => crate::bench_cmd::bench_sim(&run.resolve()?, save_routes.as_deref(), rounds),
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
