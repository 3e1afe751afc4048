//! Running groups of runs: a pool of workers, each with its own rayon pool for the runs'
//! sensing and channel, one progress bar over all of them, each run written into a temporary
//! folder and renamed into place when complete, failures collected by name.

use std::collections::VecDeque;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use anyhow::Context;

use crate::config::RunConfig;
use crate::protocols::ProtocolKind;

use super::campaign::{Group, RunSpec, MAP};
use super::rundir::{self, RunRecord};

/// How to run: workers, threads per run, and the blobs by checkpoint.
#[derive(Clone, Debug)]
pub struct Executor {
    /// The campaign's output folder.
    pub out: PathBuf,
    /// Runs at once.
    pub jobs: usize,
    /// Rayon threads inside each run.
    pub threads_per_run: usize,
    /// The shipped blob.
    pub model: PathBuf,
    /// Its FNV-1a 64 hash (the identity of the `drl` runs `random` takes its share from).
    pub model_fnv: String,
    /// Each checkpoint's blob.
    pub checkpoints: Vec<(u32, PathBuf)>,
    /// No progress bar, no per-run lines.
    pub quiet: bool,
}

/// What happened to the runs.
#[derive(Clone, Debug, Default)]
pub struct Outcome {
    /// Runs simulated now, with their wall seconds.
    pub ran: Vec<(String, f64)>,
    /// Runs found complete and skipped.
    pub skipped: Vec<String>,
    /// Runs that failed, with why.
    pub failed: Vec<(String, String)>,
}

/// The configuration of run `spec`.
pub fn run_config(
    spec: &RunSpec,
    blob: Option<&Path>,
    share: Option<f64>,
) -> anyhow::Result<RunConfig> {
    let mut c = RunConfig {
        map: MAP.into(),
        vehicles: spec.vehicles,
        duration: spec.duration_s,
        protocol: spec.protocol,
        seed: spec.seed,
        ..RunConfig::default()
    };
    c.traffic_model.connected = spec.vehicles;
    if spec.protocol == ProtocolKind::Drl {
        c.model = blob.map(Path::to_path_buf);
    }
    if let Some(share) = share {
        c.random.transmit_share = share;
    }
    c.validate()
        .with_context(|| format!("run {}: the configuration is refused", spec.id))?;
    Ok(c)
}

/// An estimate of a run's cost, for scheduling the longest first: vehicle-seconds, `drl` ×4.
fn cost(spec: &RunSpec) -> f64 {
    let weight = if spec.protocol == ProtocolKind::Drl {
        4.0
    } else {
        1.0
    };
    weight * spec.vehicles as f64 * spec.duration_s
}

impl Executor {
    fn blob(&self, spec: &RunSpec) -> anyhow::Result<&Path> {
        match spec.checkpoint {
            None => Ok(&self.model),
            Some(c) => self
                .checkpoints
                .iter()
                .find(|(n, _)| *n == c)
                .map(|(_, p)| p.as_path())
                .with_context(|| format!("run {}: checkpoint {c} has no blob", spec.id)),
        }
    }

    /// Run every run of `groups` that is not complete in `DIR/runs`.
    pub fn execute(&self, mut groups: Vec<Group>) -> anyhow::Result<Outcome> {
        let runs = rundir::runs_dir(&self.out);
        std::fs::create_dir_all(&runs)
            .with_context(|| format!("cannot create {}", runs.display()))?;
        for id in rundir::remove_stale_temporaries(&runs) {
            if !self.quiet {
                eprintln!("civs reproduce: {id} was interrupted in an earlier invocation: its unfinished folder is removed and the run redone");
            }
        }
        // The longest groups first, so the last to finish is a short one.
        groups.sort_by(|a, b| {
            let ca: f64 = a.runs.iter().map(cost).sum();
            let cb: f64 = b.runs.iter().map(cost).sum();
            cb.total_cmp(&ca)
        });
        let todo_ticks: u64 = groups
            .iter()
            .flat_map(|g| &g.runs)
            .filter(|s| rundir::read_complete(&runs, s).is_none())
            .map(|s| (s.duration_s * 10.0 + 1e-6).floor() as u64)
            .sum();
        let bar = self.progress_bar(todo_ticks);
        let queue = Mutex::new(VecDeque::from(groups));
        let outcome = Mutex::new(Outcome::default());
        let jobs = self.jobs.max(1);
        std::thread::scope(|scope| {
            for worker in 0..jobs {
                let (queue, outcome, bar, runs) = (&queue, &outcome, &bar, &runs);
                scope.spawn(move || {
                    let pool = rayon::ThreadPoolBuilder::new()
                        .num_threads(self.threads_per_run.max(1))
                        .thread_name(move |i| format!("reproduce-{worker}-{i}"))
                        .build();
                    let pool = match pool {
                        Ok(p) => p,
                        Err(e) => {
                            lock(outcome).failed.push((
                                format!("worker {worker}"),
                                format!("cannot start its threads: {e}"),
                            ));
                            return;
                        }
                    };
                    loop {
                        let Some(group) = lock(queue).pop_front() else {
                            break;
                        };
                        self.run_group(&group, runs, &pool, bar, outcome);
                    }
                });
            }
        });
        bar.finish_and_clear();
        let outcome = outcome
            .into_inner()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        Ok(outcome)
    }

    fn run_group(
        &self,
        group: &Group,
        runs: &Path,
        pool: &rayon::ThreadPool,
        bar: &indicatif::ProgressBar,
        outcome: &Mutex<Outcome>,
    ) {
        for spec in &group.runs {
            let result = self.run_one(spec, runs, pool, bar);
            let mut o = lock(outcome);
            match result {
                Ok(None) => o.skipped.push(spec.id.clone()),
                Ok(Some(wall)) => {
                    self.say(bar, &format!("{}: done in {wall:.1} s", spec.id));
                    o.ran.push((spec.id.clone(), wall));
                }
                Err(e) => {
                    let message = crate::console::error_report(&e);
                    self.say(bar, &format!("{}: FAILED: {message}", spec.id));
                    o.failed.push((spec.id.clone(), message));
                }
            }
        }
    }

    fn say(&self, bar: &indicatif::ProgressBar, line: &str) {
        if self.quiet {
            return;
        }
        if bar.is_hidden() {
            eprintln!("civs reproduce: {line}");
        } else {
            bar.println(line);
        }
    }

    /// Run `spec` unless complete: `Ok(None)` when skipped, else its wall seconds.
    fn run_one(
        &self,
        spec: &RunSpec,
        runs: &Path,
        pool: &rayon::ThreadPool,
        bar: &indicatif::ProgressBar,
    ) -> anyhow::Result<Option<f64>> {
        let share = match spec.share_source() {
            None => None,
            Some(source) => Some(drl_share(runs, spec, &source, &self.model_fnv)?),
        };
        let record = RunRecord {
            spec: spec.clone(),
            transmit_share: share,
        };
        if let Some(done) = rundir::read_complete(runs, spec) {
            if done.record == record {
                return Ok(None);
            }
        }
        let blob = (spec.protocol == ProtocolKind::Drl)
            .then(|| self.blob(spec))
            .transpose()?;
        let config = run_config(spec, blob, share)?;
        let tmp = rundir::temporary(runs, &spec.id)
            .with_context(|| format!("cannot create a temporary folder in {}", runs.display()))?;
        let simulated = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            pool.install(|| crate::sim::run(&config, &mut |_, _| bar.inc(1)))
        }));
        let result = match simulated {
            Ok(Ok(result)) => result,
            Ok(Err(e)) => {
                let _ = std::fs::remove_dir_all(&tmp);
                return Err(anyhow::Error::new(e).context("the simulation failed"));
            }
            Err(_) => {
                let _ = std::fs::remove_dir_all(&tmp);
                anyhow::bail!(
                    "the simulation panicked (a bug: please report it with this run's id)"
                );
            }
        };
        let written = crate::sim::write_outputs(&tmp, &config, &result.rows, &result.report)
            .map_err(anyhow::Error::new)
            .and_then(|()| {
                let text = serde_json::to_string_pretty(&record)?;
                std::fs::write(tmp.join(rundir::RUN_JSON), text + "\n")?;
                rundir::publish(runs, &tmp, spec)?;
                Ok(())
            });
        if let Err(e) = written {
            let _ = std::fs::remove_dir_all(&tmp);
            return Err(e.context(format!("cannot write the run into {}", runs.display())));
        }
        Ok(Some(result.report.wall_seconds))
    }

    fn progress_bar(&self, ticks: u64) -> indicatif::ProgressBar {
        if self.quiet || !std::io::stderr().is_terminal() {
            return indicatif::ProgressBar::hidden();
        }
        let bar = indicatif::ProgressBar::new(ticks);
        if let Ok(style) = indicatif::ProgressStyle::with_template(
            "{elapsed_precise} [{bar:40}] {percent}% of the campaign's ticks (eta {eta})",
        ) {
            bar.set_style(style.progress_chars("=> "));
        }
        bar
    }
}

/// drl's measured Transmit share for the `random` run `spec`: that of `source`, the `drl` run
/// of the same density and seed with the shipped blob (hash `model_fnv`).
fn drl_share(runs: &Path, spec: &RunSpec, source: &str, model_fnv: &str) -> anyhow::Result<f64> {
    let drl = RunSpec {
        id: source.to_string(),
        protocol: ProtocolKind::Drl,
        checkpoint: None,
        model_fnv: Some(model_fnv.to_string()),
        ..spec.clone()
    };
    let Some(done) = rundir::read_complete(runs, &drl) else {
        anyhow::bail!(
            "random runs at drl's Transmit share, and {source} is not complete in {}: run it \
             first (it is stage 1 of a plan, and in the same group of a shard)",
            runs.display()
        );
    };
    done.metrics
        .transmit_share
        .with_context(|| format!("{source} has no transmit_share (no vehicle-tick was simulated)"))
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}
