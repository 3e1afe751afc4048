//! `civs train` (with the `train` feature): the paper's DQN trained on the simulated world.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use civs_model::env::Episode;
use civs_model::train::{self, DqnConfig, Event, TrainPlan};
use civs_model::FloatModel;
use serde::{Deserialize, Serialize};

use crate::config::RunConfig;
use crate::env::SimEnvironment;
use crate::sim::RewardConfig;

/// `model/train.toml`: every setting of a training run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainFile {
    /// The learner.
    pub dqn: DqnConfig,
    /// Eq. 6–7's weights.
    pub reward: RewardConfig,
    /// The training scenarios.
    pub data: DataPlan,
    /// The held-out runs each checkpoint is measured on.
    pub held_out: HeldOut,
    /// When to checkpoint.
    pub checkpoints: Checkpoints,
    /// What `--quick` changes.
    pub quick: Quick,
}

/// The training scenarios: every density × every seed on one map.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DataPlan {
    /// The training map (the paper trains on Map 1, `town01`).
    pub map: String,
    /// Connected vehicles of the scenarios.
    pub densities: Vec<u32>,
    /// Seeds of the scenarios.
    pub seeds: Vec<u64>,
    /// Simulated seconds per scenario.
    pub duration_s: f64,
}

/// Held-out (validation) runs: seeds the training never used, on the training map or another.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HeldOut {
    /// Map (`model/train.toml`: `town01`, so that the test map `town02` stays unseen).
    pub map: String,
    /// Densities.
    pub densities: Vec<u32>,
    /// Seed.
    pub seed: u64,
    /// Simulated seconds.
    pub duration_s: f64,
}

/// When to checkpoint.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Checkpoints {
    /// A checkpoint after every this many training scenarios.
    pub every_episodes: usize,
    /// States from the replay buffer the int8 quantisation is calibrated on.
    pub calibration_states: usize,
}

/// `--quick`: a smoke-sized run (minutes) of the same code.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Quick {
    /// Training densities.
    pub densities: Vec<u32>,
    /// Training seeds.
    pub seeds: Vec<u64>,
    /// Seconds per scenario.
    pub duration_s: f64,
    /// Held-out densities.
    pub held_out_densities: Vec<u32>,
    /// Held-out seconds.
    pub held_out_duration_s: f64,
    /// `dqn.learning_starts`.
    pub learning_starts: u64,
    /// `dqn.epsilon_decay_transitions`.
    pub epsilon_decay_transitions: u64,
    /// `checkpoints.every_episodes`.
    pub every_episodes: usize,
}

impl TrainFile {
    /// Read and validate a training configuration.
    pub fn from_file(path: &Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read training config {}", path.display()))?;
        let file: TrainFile =
            toml::from_str(&text).with_context(|| format!("training config {}", path.display()))?;
        file.validate()
            .with_context(|| format!("training config {}", path.display()))?;
        Ok(file)
    }

    /// The values' ranges.
    pub fn validate(&self) -> anyhow::Result<()> {
        self.dqn.validate().map_err(anyhow::Error::msg)?;
        self.reward.validate().map_err(anyhow::Error::msg)?;
        anyhow::ensure!(
            !self.data.densities.is_empty() && !self.data.seeds.is_empty(),
            "data.densities and data.seeds: give at least one of each"
        );
        anyhow::ensure!(
            self.data.duration_s >= 0.1 && self.held_out.duration_s >= 0.1,
            "data.duration_s and held_out.duration_s: at least 0.1 s"
        );
        anyhow::ensure!(
            !self.data.seeds.contains(&self.held_out.seed),
            "held_out.seed = {} is also a training seed: held-out runs use seeds training never used",
            self.held_out.seed
        );
        Ok(())
    }

    /// The `--quick` variant of this configuration.
    pub fn quick(&self) -> TrainFile {
        let mut f = self.clone();
        let q = &self.quick;
        f.data.densities = q.densities.clone();
        f.data.seeds = q.seeds.clone();
        f.data.duration_s = q.duration_s;
        f.held_out.densities = q.held_out_densities.clone();
        f.held_out.duration_s = q.held_out_duration_s;
        f.dqn.learning_starts = q.learning_starts;
        f.dqn.epsilon_decay_transitions = q.epsilon_decay_transitions;
        f.checkpoints.every_episodes = q.every_episodes;
        f
    }

    /// The episodes: seeds outer, densities inner, so every checkpoint has seen every density.
    pub fn plan(&self) -> TrainPlan {
        let episodes = (self.data.seeds.iter())
            .flat_map(|&seed| {
                self.data.densities.iter().map(move |&vehicles| Episode {
                    map: self.data.map.clone(),
                    vehicles,
                    seed,
                    duration_s: self.data.duration_s,
                })
            })
            .collect();
        let held_out = (self.held_out.densities.iter())
            .map(|&vehicles| Episode {
                map: self.held_out.map.clone(),
                vehicles,
                seed: self.held_out.seed,
                duration_s: self.held_out.duration_s,
            })
            .collect();
        TrainPlan {
            episodes,
            held_out,
            checkpoint_every_episodes: self.checkpoints.every_episodes,
            calibration_states: self.checkpoints.calibration_states,
        }
    }
}

/// `civs train`.
#[derive(Debug, Clone, clap::Args)]
pub struct TrainArgs {
    /// Training configuration (TOML; the shipped one is `model/train.toml`, every key documented).
    #[arg(long, value_name = "FILE", default_value = "model/train.toml")]
    pub config: PathBuf,
    /// Output directory: checkpoints, learning curve, final weights, blob and ONNX.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// A run of minutes instead of the full training (the config's `[quick]` section).
    #[arg(long)]
    pub quick: bool,
    /// Continue from DIR's last checkpoint (same configuration).
    #[arg(long)]
    pub resume: bool,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// Run `civs train`.
pub fn train_command(args: &TrainArgs) -> anyhow::Result<()> {
    let file = TrainFile::from_file(&args.config)?;
    let file = if args.quick { file.quick() } else { file };
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let used = args.out.join("train.toml");
    if args.resume {
        let before = std::fs::read_to_string(&used).with_context(|| {
            format!(
                "--resume: {} has no train.toml of an earlier run",
                args.out.display()
            )
        })?;
        let before: TrainFile =
            toml::from_str(&before).with_context(|| format!("{}", used.display()))?;
        anyhow::ensure!(
            before == file,
            "--resume: {} was trained with another configuration; resume with the same --config (and --quick)",
            args.out.display()
        );
    } else {
        std::fs::write(&used, toml::to_string_pretty(&file)?)
            .with_context(|| format!("cannot write {}", used.display()))?;
    }
    let plan = file.plan();
    let mut env = SimEnvironment {
        base: RunConfig::default(),
        reward: file.reward,
    };
    let initial = FloatModel::random(file.dqn.seed);
    // Each episode's ticks as the environment will run them.
    let ticks_of: Vec<u64> = (plan.episodes.iter())
        .map(|e| u64::from(env.config_of(e).ticks()))
        .collect();
    let total_ticks: u64 = ticks_of.iter().sum();
    let bar = if args.quiet || !std::io::stderr().is_terminal() {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(total_ticks)
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{elapsed_precise} [{bar:30}] {pos}/{len} ticks ({eta}) {msg}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    let started = Instant::now();
    let mut done_before = 0u64;
    let mut current = usize::MAX;
    let progress = train::train(
        &mut env,
        &file.dqn,
        &plan,
        &args.out,
        &initial,
        args.resume,
        &mut |event| match event {
            Event::Tick {
                episode,
                label,
                tick,
                stats,
                epsilon,
                ..
            } => {
                if current != episode {
                    done_before = ticks_of.iter().take(episode).sum();
                    current = episode;
                }
                bar.set_position(done_before + u64::from(tick));
                bar.set_message(format!(
                    "{label} | step {} | ε {epsilon:.3} | loss {:.4} | reward {:.3} | transmit {:.2}",
                    stats.steps, stats.loss, stats.reward, stats.transmit_share
                ));
            }
            Event::Checkpoint(row) => {
                let f = &row.figures;
                let show = |v: Option<f64>| v.map_or("-".into(), |x| format!("{x:.3}"));
                bar.println(format!(
                    "checkpoint {:>3} after {:>3} episodes, {:>7.0} s, {:>6} steps: {} detection {} PRR {} objects/veh/s {} transmit {}",
                    row.checkpoint,
                    row.episodes,
                    row.train_seconds,
                    row.steps,
                    row.episode,
                    show(f.detection_ratio),
                    show(f.packet_reception_ratio),
                    show(f.objects_per_vehicle_per_s),
                    show(f.transmit_share),
                ));
            }
        },
    )?;
    bar.finish_and_clear();
    eprintln!(
        "civs train: {} episodes, {} gradient steps, {} transitions in {:.0} s of training ({:.0} s wall with the held-out runs) on {}; wrote {}",
        progress.episodes_done,
        progress.steps,
        progress.transitions,
        progress.train_seconds,
        started.elapsed().as_secs_f64(),
        crate::console::machine_description(),
        args.out.display()
    );
    Ok(())
}

/// `civs verify`.
#[derive(Debug, Clone, clap::Args)]
pub struct VerifyArgs {
    /// A trained model's folder: `model.onnx` (float) and `model.blob` (int8 with its f32 section).
    #[arg(long, value_name = "DIR")]
    pub model: PathBuf,
    /// Simulated seconds per density of the recording (town02 at 50, 100, 150 and 200 vehicles;
    /// 2 s gives 10,000 states).
    #[arg(long, default_value_t = 2.0)]
    pub seconds: f64,
    /// Seed of the recording runs (one training never used).
    #[arg(long, default_value_t = 2001)]
    pub seed: u64,
    /// Also write the table as JSON here.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
}

/// Run `civs verify`: exit non-zero (an error) when a bound fails.
pub fn verify_command(args: &VerifyArgs) -> anyhow::Result<()> {
    use civs_model::env::Environment as _;
    let onnx = args.model.join("model.onnx");
    let blob_path = args.model.join("model.blob");
    let blob = civs_model::blob_file::read_blob_file(&blob_path).with_context(|| {
        format!(
            "cannot read {} (train first: civs train)",
            blob_path.display()
        )
    })?;
    let mut env = SimEnvironment {
        base: RunConfig::default(),
        reward: RewardConfig::default(),
    };
    let mut recorder = crate::env::RecordingAgent::new(&blob)?;
    for vehicles in [50, 100, 150, 200] {
        let episode = Episode {
            map: "town02".into(),
            vehicles,
            seed: args.seed,
            duration_s: args.seconds,
        };
        env.run_episode(&episode, &mut recorder, &mut |_, _| {})?;
    }
    let mut states = Vec::with_capacity(recorder.states.len());
    for s in &recorder.states {
        let mut t = [0.0f32; civs_firmware::config::INPUT_LEN];
        civs_model::train::replay::expand(s, &mut t)?;
        states.push(t);
    }
    let r = civs_model::verify::verify(&onnx, &blob, &states)?;
    // The int8 network as a quantised ONNX graph, run by tract: written beside the blob.
    let qonnx = args.model.join("model_int8.onnx");
    let graph = civs_model::qonnx::quantised_onnx(&blob)?;
    std::fs::write(&qonnx, &graph).with_context(|| format!("cannot write {}", qonnx.display()))?;
    let qr = civs_model::verify::verify_quantised(&blob, &states)?;
    let verdict = |ok: bool| if ok { "pass" } else { "FAIL" };
    println!("civs verify: {} states recorded on town02 at 50/100/150/200 vehicles (seed {}), tract-onnx {}", r.states, args.seed, r.tract);
    println!("| check | bound | measured | verdict |");
    println!("|---|---|---|---|");
    println!(
        "| f32 path vs tract, max abs(Q) error / max(1, abs(Q)) | <= {:e} | {:.3e} (max abs {:.3e}) | {} |",
        civs_model::verify::F32_BOUND,
        r.f32_max_rel_error,
        r.f32_max_abs_error,
        verdict(r.f32_max_rel_error <= civs_model::verify::F32_BOUND)
    );
    println!(
        "| f32 path decides as tract | (reported) | {:.4} | - |",
        r.f32_agreement
    );
    println!(
        "| int8 path decides as tract | >= {:.2} | {:.4} | {} |",
        civs_model::verify::MIN_AGREEMENT,
        r.int8_agreement,
        verdict(r.int8_agreement >= civs_model::verify::MIN_AGREEMENT)
    );
    println!(
        "| int8 Q error / Q range ({:.3}) | (reported) | max {:.4}, mean {:.5} | - |",
        r.q_range, r.int8_max_rel_error, r.int8_mean_rel_error
    );
    println!(
        "| tract's Transmit share | (reported) | {:.3} | - |",
        r.transmit_share
    );
    println!(
        "| quantised ONNX ({}) by tract: states with fc2's int32 accumulators equal to the firmware's | >= {:.1} % | {} of {} (max difference {} steps, {:.2e} of the Q range) | {} |",
        qonnx.display(),
        100.0 * civs_model::verify::MIN_EXACT,
        qr.raw_exact,
        qr.states,
        qr.raw_max_abs_diff,
        qr.q_max_rel_diff,
        verdict(qr.passes())
    );
    println!(
        "| quantised ONNX decides as the firmware's int8 path | (reported) | {:.4} | - |",
        qr.decision_agreement
    );
    if let Some(path) = &args.json {
        let both = serde_json::json!({ "float": &r, "quantised_onnx": &qr });
        std::fs::write(path, serde_json::to_string_pretty(&both)?)
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    anyhow::ensure!(r.passes() && qr.passes(), "a bound failed (table above)");
    Ok(())
}

/// `civs export-onnx`.
#[derive(Debug, Clone, clap::Args)]
pub struct ExportArgs {
    /// Float weights (`weights.bin` of a `civs train` checkpoint).
    #[arg(long, value_name = "FILE")]
    pub weights: PathBuf,
    /// Where to write the ONNX file.
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
}

/// Run `civs export-onnx`.
pub fn export_command(args: &ExportArgs) -> anyhow::Result<()> {
    let bytes = std::fs::read(&args.weights)
        .with_context(|| format!("cannot read {}", args.weights.display()))?;
    let model = FloatModel::from_weights_bytes(&bytes).with_context(|| {
        format!(
            "{} is not a weights file of civs train",
            args.weights.display()
        )
    })?;
    civs_model::train::export::export_weights_onnx(&model, &args.out)?;
    eprintln!("civs export-onnx: wrote {}", args.out.display());
    Ok(())
}
