//! `civs-model`: the model tooling's command line.
//!
//! - `civs-model random-blob --seed N --out PATH [--no-float]`: a blob from seeded RANDOM
//!   weights, for tests and bring-up only;
//! - `civs-model quantize --weights W --states S --out PATH`: trained weights into the int8 blob;
//! - `civs-model inspect PATH`: print a blob's header and validate it (exit code 1 if invalid).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use civs_firmware::qnet::arch::{LayerKind, LAYERS, TOTAL_MACS};
use civs_firmware::qnet::{format, Plan};
use clap::{Parser, Subcommand};

/// Model tooling of CIVS-OBU: the firmware's int8 DQN blobs.
#[derive(Parser, Debug)]
#[command(name = "civs-model", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Write a model blob from seeded RANDOM weights. FOR TESTS AND BRING-UP ONLY: its decisions
    /// mean nothing; never use it for results.
    ///
    /// The weights are He-initialised from the seed, quantised to int8 with activation ranges
    /// calibrated on random valid states drawn from the same seed; the same seed always gives
    /// the same bytes.
    RandomBlob {
        /// Seed of the weights and of the calibration states.
        #[arg(long)]
        seed: u64,
        /// Where to write the blob.
        #[arg(long)]
        out: PathBuf,
        /// Leave out the f32 section (the firmware's f32 path then refuses to run).
        #[arg(long)]
        no_float: bool,
        /// Random valid states used to calibrate the activation ranges.
        #[arg(long, default_value_t = 256)]
        calibration_states: usize,
    },
    /// Quantise trained float weights (`weights.bin` of `civs train`) into the firmware's int8
    /// blob, calibrated on recorded states (`calibration.states`: 160-byte compact states, as
    /// `civs train` writes them).
    Quantize {
        /// The float weights.
        #[arg(long)]
        weights: PathBuf,
        /// The calibration states.
        #[arg(long)]
        states: PathBuf,
        /// Where to write the blob.
        #[arg(long)]
        out: PathBuf,
        /// Leave out the f32 section.
        #[arg(long)]
        no_float: bool,
    },
    /// Print a model blob's header and validate it; exit code 1 with the loader's error if it is
    /// not a valid blob for this firmware.
    Inspect {
        /// The blob file.
        path: PathBuf,
    },
}

fn random_blob(seed: u64, out: &PathBuf, no_float: bool, states: usize) -> anyhow::Result<()> {
    eprintln!(
        "WARNING: RANDOM WEIGHTS (seed {seed}) - for tests and bring-up only, never for results"
    );
    let blob =
        civs_model::random_blob(seed, states, !no_float).context("quantising the random model")?;
    std::fs::write(out, &blob).with_context(|| format!("writing {}", out.display()))?;
    let mut text = String::new();
    writeln!(
        text,
        "wrote {} ({} bytes, {}) from RANDOM weights, seed {seed}: for tests and bring-up only",
        out.display(),
        blob.len(),
        if no_float { "int8 only" } else { "int8 + f32" },
    )?;
    print_out(&text)
}

fn quantize_weights(
    weights: &PathBuf,
    states: &PathBuf,
    out: &PathBuf,
    no_float: bool,
) -> anyhow::Result<()> {
    use civs_firmware::window::StateWindow;
    let bytes = std::fs::read(weights).with_context(|| format!("reading {}", weights.display()))?;
    let model = civs_model::FloatModel::from_weights_bytes(&bytes)
        .with_context(|| format!("{} is no weights file", weights.display()))?;
    let raw = std::fs::read(states).with_context(|| format!("reading {}", states.display()))?;
    let compact = civs_model::state::compact_states(&raw)
        .map_err(|e| anyhow::anyhow!("{}: {e}", states.display()))?;
    anyhow::ensure!(!compact.is_empty(), "{}: no states", states.display());
    let mut tensors = Vec::with_capacity(compact.len());
    for state in &compact {
        let mut t = [0.0f32; civs_firmware::config::INPUT_LEN];
        if let Ok(window) = StateWindow::from_compact(state) {
            window.write_input(&mut t);
        }
        tensors.push(t);
    }
    let blob = civs_model::quantize(&model, &tensors)
        .context("quantising")?
        .to_blob(!no_float)
        .context("writing the blob")?;
    std::fs::write(out, &blob).with_context(|| format!("writing {}", out.display()))?;
    print_out(&format!(
        "wrote {} ({} bytes) from {} calibrated on {} states\n",
        out.display(),
        blob.len(),
        weights.display(),
        tensors.len()
    ))
}

fn inspect(path: &Path) -> anyhow::Result<ExitCode> {
    let blob = civs_model::blob_file::read_blob_file(path)?;
    let plan = match Plan::from_blob(&blob) {
        Ok(plan) => plan,
        Err(e) => {
            eprintln!("{}: invalid model blob: {e}", path.display());
            return Ok(ExitCode::from(1));
        }
    };
    let h = plan.header();
    let mut text = String::new();
    writeln!(text, "{}: valid CIVS model blob", path.display())?;
    writeln!(
        text,
        "  magic     {:?}",
        String::from_utf8_lossy(&format::MAGIC)
    )?;
    writeln!(text, "  version   {}", h.version)?;
    writeln!(
        text,
        "  flags     {:#06x} ({})",
        h.flags,
        if plan.has_float() {
            "int8 + f32"
        } else {
            "int8 only"
        }
    )?;
    writeln!(text, "  length    {} bytes", h.len)?;
    writeln!(text, "  crc32     {:#010x}", h.crc)?;
    writeln!(
        text,
        "  layers (int8 MACs per forward, padded taps included: {TOTAL_MACS})"
    )?;
    for (shape, a) in LAYERS.iter().zip(h.activations.iter()) {
        let kind = match shape.kind {
            LayerKind::Conv => format!(
                "conv {}@{}x{} stride {} pad {}",
                shape.out_channels, shape.kernel_h, shape.kernel_w, shape.stride, shape.pad
            ),
            LayerKind::Dense => format!("dense {} <- {}", shape.out_channels, shape.in_channels),
        };
        writeln!(
            text,
            "    {:<6} {:<28} in {}x{}x{} (scale {:.6e}, zp {:>4}) -> out {}x{}x{}{}",
            shape.name,
            kind,
            shape.in_channels,
            shape.in_h,
            shape.in_w,
            a.scale,
            a.zero_point,
            shape.out_channels,
            shape.out_h,
            shape.out_w,
            if shape.relu {
                ", ReLU"
            } else {
                ", int32 accumulators"
            },
        )?;
    }
    print_out(&text)?;
    Ok(ExitCode::SUCCESS)
}

/// Writes `text` to standard output; a closed pipe (`civs-model inspect … | head -1`) ends the
/// output quietly instead of failing.
fn print_out(text: &str) -> anyhow::Result<()> {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    match out.write_all(text.as_bytes()).and_then(|()| out.flush()) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        written => written.context("cannot write to standard output"),
    }
}

fn main() -> anyhow::Result<ExitCode> {
    let cli = Cli::parse();
    match &cli.command {
        Command::RandomBlob {
            seed,
            out,
            no_float,
            calibration_states,
        } => {
            random_blob(*seed, out, *no_float, *calibration_states)?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Quantize {
            weights,
            states,
            out,
            no_float,
        } => {
            quantize_weights(weights, states, out, *no_float)?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Inspect { path } => inspect(path),
    }
}
