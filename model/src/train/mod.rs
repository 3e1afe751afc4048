//! Training the paper's DQN on the simulated world (`civs train`), with checkpoints at regular
//! steps of training time, a learning curve measured on held-out runs, and resumption.
//!
//! Folder layout of a training run (`--out DIR`):
//! - `learning_curve.csv` / `.json`: one row per checkpoint and held-out episode — training wall
//!   time, gradient steps, transitions, ε, and the held-out run's detection ratio, PRR, objects
//!   per vehicle per second and Transmit share, with the checkpoint's int8 blob in the firmware;
//! - `checkpoints/NNN/model.blob` (int8, for the figures against training time),
//!   `checkpoints/NNN/weights.bin` and `calibration.states` (any checkpoint can be shipped), and
//!   `checkpoints/NNN/state.json`; `checkpoints/latest/weights.bin` + `state.json`: what a
//!   resume starts from (written to a temporary name and renamed, so an interruption leaves the
//!   last checkpoint whole);
//! - `weights.bin` and `model.blob` (with its f32 section) of the final network.

pub mod agent;
pub mod config;
pub mod export;
pub mod net;
pub mod replay;

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use civs_firmware::config::INPUT_LEN;
use civs_firmware::window::CompactState;
use serde::{Deserialize, Serialize};

pub use agent::{DqnAgent, Stats};
pub use config::DqnConfig;

use crate::env::{Environment, Episode, EpisodeFigures};
use crate::network::FloatModel;

/// What to train on and when to checkpoint.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainPlan {
    /// The training episodes, in the order they run.
    pub episodes: Vec<Episode>,
    /// Held-out episodes run with each checkpoint's blob.
    pub held_out: Vec<Episode>,
    /// A checkpoint after every this many training episodes (and after the last).
    pub checkpoint_every_episodes: usize,
    /// States from the replay buffer the int8 quantisation is calibrated on.
    pub calibration_states: usize,
}

/// Where a run stands: what `state.json` holds.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Progress {
    /// Training episodes finished.
    pub episodes_done: usize,
    /// Checkpoints written.
    pub checkpoints: usize,
    /// Gradient steps.
    pub steps: u64,
    /// Transitions seen.
    pub transitions: u64,
    /// Training wall time so far, seconds (held-out evaluations excluded).
    pub train_seconds: f64,
    /// Running mean loss, reward and Transmit share when written.
    pub loss: f64,
    /// Running mean reward per vehicle-tick.
    pub reward: f64,
    /// Running Transmit share.
    pub transmit_share: f64,
}

/// One row of the learning curve.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CurveRow {
    /// Checkpoint index (0 = the initial, untrained network).
    pub checkpoint: usize,
    /// Training episodes done.
    pub episodes: usize,
    /// Training wall time, seconds.
    pub train_seconds: f64,
    /// Gradient steps.
    pub steps: u64,
    /// Transitions seen.
    pub transitions: u64,
    /// ε at the checkpoint.
    pub epsilon: f64,
    /// The held-out episode.
    pub episode: String,
    /// Its figures with the checkpoint's int8 blob.
    #[serde(flatten)]
    pub figures: EpisodeFigures,
}

/// What the caller sees while training runs.
pub enum Event<'a> {
    /// A tick of a training episode finished.
    Tick {
        /// Episode index in the plan.
        episode: usize,
        /// Its label.
        label: &'a str,
        /// Tick and ticks of the episode.
        tick: u32,
        /// Ticks of the episode.
        ticks: u32,
        /// The learner's figures.
        stats: Stats,
        /// ε.
        epsilon: f64,
    },
    /// A checkpoint was evaluated.
    Checkpoint(&'a CurveRow),
}

/// Train from scratch (`initial`: seeded weights) or resume from `out`'s last checkpoint.
pub fn train(
    env: &mut dyn Environment,
    dqn: &DqnConfig,
    plan: &TrainPlan,
    out: &Path,
    initial: &FloatModel,
    resume: bool,
    on_event: &mut dyn FnMut(Event<'_>),
) -> anyhow::Result<Progress> {
    std::fs::create_dir_all(out.join("checkpoints"))
        .with_context(|| format!("cannot create {}", out.display()))?;
    let latest = out.join("checkpoints").join("latest");
    let (mut progress, start_model, mut curve, saved_states) = if resume {
        let state = std::fs::read_to_string(latest.join("state.json")).with_context(|| {
            format!(
                "no checkpoint to resume in {} (train without --resume first)",
                latest.display()
            )
        })?;
        let progress: Progress = serde_json::from_str(&state)
            .with_context(|| format!("{}/state.json is not a training state", latest.display()))?;
        let bytes = std::fs::read(latest.join("weights.bin"))
            .with_context(|| format!("cannot read {}/weights.bin", latest.display()))?;
        let model = FloatModel::from_weights_bytes(&bytes)
            .with_context(|| format!("{}/weights.bin", latest.display()))?;
        let curve = read_curve(out)?;
        // The replay buffer is not kept: the calibration states of the checkpoint stand in.
        // (Checkpoints of an older trainer have none.)
        let path = latest.join("calibration.states");
        let states = match std::fs::read(&path) {
            Ok(bytes) => crate::state::compact_states(&bytes)
                .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?,
            Err(_) => Vec::new(),
        };
        (progress, model, curve, states)
    } else {
        (Progress::default(), initial.clone(), Vec::new(), Vec::new())
    };
    let resumed = Stats {
        steps: progress.steps,
        transitions: progress.transitions,
        loss: progress.loss,
        reward: progress.reward,
        transmit_share: progress.transmit_share,
    };
    let mut agent = DqnAgent::new(dqn.clone(), &start_model, resumed)?;
    if !resume {
        // Checkpoint 0: the untrained network, calibrated on random valid states (no replay yet).
        checkpoint(env, &agent, plan, out, &progress, &mut curve, on_event)?;
        progress.checkpoints = 1;
    }
    let every = plan.checkpoint_every_episodes.max(1);
    for (index, episode) in plan
        .episodes
        .iter()
        .enumerate()
        .skip(progress.episodes_done)
    {
        let label = episode.label();
        let started = Instant::now();
        let shared = agent.shared_stats();
        env.run_episode(episode, &mut agent, &mut |tick, ticks| {
            let stats = *shared.lock().unwrap_or_else(|p| p.into_inner());
            on_event(Event::Tick {
                episode: index,
                label: &label,
                tick,
                ticks,
                stats,
                epsilon: dqn.epsilon(stats.transitions),
            })
        })
        .with_context(|| format!("training episode {label}"))?;
        if let Some(e) = agent.error() {
            anyhow::bail!("training stopped in episode {label}: {e}");
        }
        progress.train_seconds += started.elapsed().as_secs_f64();
        progress.episodes_done = index + 1;
        let s = agent.stats();
        (progress.steps, progress.transitions) = (s.steps, s.transitions);
        (progress.loss, progress.reward, progress.transmit_share) =
            (s.loss, s.reward, s.transmit_share);
        if progress.episodes_done % every == 0 || progress.episodes_done == plan.episodes.len() {
            checkpoint(env, &agent, plan, out, &progress, &mut curve, on_event)?;
            progress.checkpoints += 1;
            save_latest(&latest, &agent.float_model(), &progress)?;
            let states = compact_calibration(&agent, &saved_states, plan.calibration_states);
            write_atomic(&latest.join("calibration.states"), &states.concat())?;
        }
    }
    let model = agent.float_model();
    write_atomic(&out.join("weights.bin"), &model.to_weights_bytes())?;
    let compact = compact_calibration(&agent, &saved_states, plan.calibration_states);
    let states = expand_all(&compact)?;
    let blob = crate::quantize(&model, &states)?.to_blob(true)?;
    write_atomic(&out.join("model.blob"), &blob)?;
    export::export_onnx(&agent.network(), &out.join("model.onnx"))?;
    write_atomic(&out.join("calibration.states"), &compact.concat())?;
    Ok(progress)
}

/// The calibration states, compact: spread over the replay buffer, or (after a resume, with the
/// buffer still empty) those of the last checkpoint.
fn compact_calibration(
    agent: &DqnAgent,
    saved: &[CompactState],
    count: usize,
) -> Vec<CompactState> {
    let fresh = agent.replay().spread_states(count);
    if fresh.is_empty() {
        saved.to_vec()
    } else {
        fresh
    }
}

/// Compact states expanded by the firmware; random valid states when there are none (the
/// untrained checkpoint 0, before any transition).
fn expand_all(compact: &[CompactState]) -> anyhow::Result<Vec<[f32; INPUT_LEN]>> {
    if compact.is_empty() {
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0x5EED);
        return Ok(crate::state::random_states(&mut rng, 64));
    }
    compact
        .iter()
        .map(|c| {
            let mut t = [0.0f32; INPUT_LEN];
            replay::expand(c, &mut t)?;
            Ok(t)
        })
        .collect()
}

/// Quantise the online network, write its blob, evaluate it on the held-out episodes.
fn checkpoint(
    env: &mut dyn Environment,
    agent: &DqnAgent,
    plan: &TrainPlan,
    out: &Path,
    progress: &Progress,
    curve: &mut Vec<CurveRow>,
    on_event: &mut dyn FnMut(Event<'_>),
) -> anyhow::Result<()> {
    let index = progress.checkpoints;
    let dir = out.join("checkpoints").join(format!("{index:03}"));
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let compact = agent.replay().spread_states(plan.calibration_states);
    let states = expand_all(&compact)?;
    let model = agent.float_model();
    let blob = crate::quantize(&model, &states)?.to_blob(false)?;
    write_atomic(&dir.join("model.blob"), &blob)?;
    // Each checkpoint whole: a later one may be worse on held-out runs, and any can be shipped
    // (`civs-model quantize --weights … --states …` gives its blob with the f32 section).
    write_atomic(&dir.join("weights.bin"), &model.to_weights_bytes())?;
    write_atomic(&dir.join("calibration.states"), &compact.concat())?;
    write_atomic(
        &dir.join("state.json"),
        serde_json::to_string_pretty(progress)?.as_bytes(),
    )?;
    for episode in &plan.held_out {
        let figures = env
            .evaluate(episode, &blob, &mut |_, _| {})
            .with_context(|| format!("held-out run {} of checkpoint {index}", episode.label()))?;
        let row = CurveRow {
            checkpoint: index,
            episodes: progress.episodes_done,
            train_seconds: (progress.train_seconds * 1000.0).round() / 1000.0,
            steps: progress.steps,
            transitions: progress.transitions,
            epsilon: agent.epsilon(),
            episode: episode.label(),
            figures,
        };
        on_event(Event::Checkpoint(&row));
        curve.push(row);
    }
    write_curve(out, curve)
}

/// `latest/`: weights and state, each replaced atomically.
fn save_latest(latest: &Path, model: &FloatModel, progress: &Progress) -> anyhow::Result<()> {
    std::fs::create_dir_all(latest)
        .with_context(|| format!("cannot create {}", latest.display()))?;
    write_atomic(&latest.join("weights.bin"), &model.to_weights_bytes())?;
    write_atomic(
        &latest.join("state.json"),
        serde_json::to_string_pretty(progress)?.as_bytes(),
    )
}

/// Write `bytes` to `path` through a temporary file in the same folder and a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    let tmp: PathBuf = path.with_extension(format!("tmp{}", std::process::id()));
    std::fs::write(&tmp, bytes).with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("cannot rename into {}", path.display()))
}

fn read_curve(out: &Path) -> anyhow::Result<Vec<CurveRow>> {
    let path = out.join("learning_curve.json");
    match std::fs::read_to_string(&path) {
        Ok(text) => {
            serde_json::from_str(&text).with_context(|| format!("{} is damaged", path.display()))
        }
        Err(_) => Ok(Vec::new()),
    }
}

fn write_curve(out: &Path, curve: &[CurveRow]) -> anyhow::Result<()> {
    write_atomic(
        &out.join("learning_curve.json"),
        serde_json::to_string_pretty(curve)?.as_bytes(),
    )?;
    let mut csv = String::from(
        "checkpoint,episodes,train_seconds,steps,transitions,epsilon,episode,ticks,detection_ratio,detection_ratio_tracked,packet_reception_ratio,objects_per_vehicle_per_s,transmit_share\n",
    );
    let opt = |v: Option<f64>| v.map(|x| x.to_string()).unwrap_or_default();
    for r in curve {
        let f = &r.figures;
        csv.push_str(&format!(
            "{},{},{},{},{},{:.4},{},{},{},{},{},{},{}\n",
            r.checkpoint,
            r.episodes,
            r.train_seconds,
            r.steps,
            r.transitions,
            r.epsilon,
            r.episode,
            f.ticks,
            opt(f.detection_ratio),
            opt(f.detection_ratio_tracked),
            opt(f.packet_reception_ratio),
            opt(f.objects_per_vehicle_per_s),
            opt(f.transmit_share),
        ));
    }
    write_atomic(&out.join("learning_curve.csv"), csv.as_bytes())
}
