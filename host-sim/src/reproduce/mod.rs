//! `civs reproduce`: the paper's evaluation regenerated end to end — the campaign of runs on
//! `town02` at every density and seed for every protocol and for the training-time checkpoints,
//! then Figures 7–9 and the extra figures, `results.json` / `results.csv` and `REPORT.md`.
//!
//! - [`campaign`]: the runs, their identities, the groups and shards;
//! - [`artifacts`]: the trained model's folder (blob, checkpoints, learning curve);
//! - [`execute`] and [`rundir`]: running them in parallel, each into its own folder, resumably;
//! - [`results`], [`stats`], [`figures`], [`report`]: from the runs to what is published.
//!
//! Running it on one machine, in shards, from a plan, on Slurm or GNU parallel:
//! `docs/reproduce.md`.

pub mod artifacts;
pub mod campaign;
pub mod execute;
pub mod figures;
pub mod report;
pub mod results;
pub mod rundir;
pub mod stats;

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Args;

use artifacts::Artifacts;
use campaign::{Campaign, RunSpec, Shard, Sizes};
use execute::Executor;
use results::Results;
use rundir::CompleteRun;

/// `civs reproduce`.
#[derive(Debug, Clone, Args)]
pub struct ReproduceArgs {
    /// The campaign's folder: `runs/<id>/` per run, campaign.json, and (when every run is there)
    /// the figures, results.json, results.csv and REPORT.md. Rerunning into it resumes.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// The trained model's artifacts folder: model.blob, learning_curve.csv and
    /// checkpoints/NNN/model.blob [default: model/artifacts].
    #[arg(long, value_name = "DIR")]
    pub model: Option<PathBuf>,
    /// Fewer seeds and shorter runs: 50 and 200 vehicles, 2 seeds, 10 s; checkpoints at 200
    /// vehicles, 1 seed (a few minutes on 2 cores).
    #[arg(long, conflicts_with = "sizes")]
    pub quick: bool,
    /// The campaign's sizes from a TOML file: densities, seeds, duration_s,
    /// checkpoint_densities, checkpoint_seeds, checkpoint_duration_s.
    #[arg(long, value_name = "FILE")]
    pub sizes: Option<PathBuf>,
    /// Write the campaign as one command line per run into FILE (runnable as is, e.g. by
    /// GNU parallel or a Slurm array) and stop. `random` lines are stage 2: they need drl's run.
    #[arg(long, value_name = "FILE")]
    pub plan: Option<PathBuf>,
    /// With --plan: only the lines of stage 1 (every run but `random`) or 2 (`random`).
    #[arg(long, requires = "plan", value_parser = clap::value_parser!(u8).range(1..=2))]
    pub stage: Option<u8>,
    /// Run the I-th of N slices of the campaign (1-based) into --out, and stop; merge the
    /// shards' folders with --merge.
    #[arg(long, value_name = "I/N", conflicts_with_all = ["plan", "merge", "only"])]
    pub shard: Option<Shard>,
    /// Run only these runs (comma-separated ids, as in a plan); a `random` run whose drl run is
    /// missing runs it first.
    #[arg(long, value_name = "RUN_ID", value_delimiter = ',', conflicts_with_all = ["plan", "merge"])]
    pub only: Vec<String>,
    /// Build the figures and the report into --out from these campaign folders (shards, or
    /// folders of --only runs), copying their runs into --out/runs.
    #[arg(long, value_name = "DIR", num_args = 1.., conflicts_with = "plan")]
    pub merge: Vec<PathBuf>,
    /// Runs at once [default: the cores available].
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Threads inside each run (sensing, channel, metrics) [default: 1].
    #[arg(long)]
    pub threads_per_run: Option<usize>,
    /// No progress bar and no per-run lines.
    #[arg(long)]
    pub quiet: bool,
}

/// The file in a campaign folder that says what campaign it is.
pub const CAMPAIGN_JSON: &str = "campaign.json";

fn sizes(args: &ReproduceArgs) -> anyhow::Result<Sizes> {
    let sizes = match (&args.sizes, args.quick) {
        (Some(path), _) => Sizes::from_file(path)?,
        (None, true) => Sizes::quick(),
        (None, false) => Sizes::full(),
    };
    sizes.validate()?;
    Ok(sizes)
}

fn artifacts(args: &ReproduceArgs) -> anyhow::Result<Artifacts> {
    let dir = args
        .model
        .clone()
        .unwrap_or_else(|| PathBuf::from("model/artifacts"));
    Ok(Artifacts::read(&dir)?)
}

/// Read `DIR/campaign.json`, if there is one.
fn read_campaign(dir: &Path) -> anyhow::Result<Option<Campaign>> {
    let path = dir.join(CAMPAIGN_JSON);
    if !path.exists() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("cannot read {}", path.display()))?;
    let campaign = serde_json::from_str(&text).with_context(|| {
        format!(
            "{} is not a civs reproduce campaign.json (remove it to start over)",
            path.display()
        )
    })?;
    Ok(Some(campaign))
}

/// Record `campaign` in `out`, or check that `out` holds the same campaign.
fn claim(out: &Path, campaign: &Campaign) -> anyhow::Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    if let Some(there) = read_campaign(out)? {
        if there != *campaign {
            let what = if there.sizes != campaign.sizes {
                "other sizes (--quick, --sizes)"
            } else {
                "another model or other checkpoints (--model)"
            };
            anyhow::bail!(
                "{} holds a campaign with {what}; use another --out, or remove {} to start over",
                out.display(),
                out.join(CAMPAIGN_JSON).display()
            );
        }
        return Ok(());
    }
    let text = serde_json::to_string_pretty(campaign)? + "\n";
    let tmp = out.join(format!(".{CAMPAIGN_JSON}.{}.tmp", std::process::id()));
    std::fs::write(&tmp, text).with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, out.join(CAMPAIGN_JSON))
        .with_context(|| format!("cannot write {}", out.join(CAMPAIGN_JSON).display()))
}

fn executor(args: &ReproduceArgs, artifacts: &Artifacts) -> Executor {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    Executor {
        out: args.out.clone(),
        jobs: args.jobs.unwrap_or(cores),
        threads_per_run: args.threads_per_run.unwrap_or(1),
        model: artifacts.model.path.clone(),
        model_fnv: artifacts.model.fnv.clone(),
        checkpoints: artifacts
            .checkpoints
            .iter()
            .map(|(c, p)| (c.checkpoint, p.clone()))
            .collect(),
        quiet: args.quiet,
    }
}

/// Run `civs reproduce`.
pub fn main(args: &ReproduceArgs) -> anyhow::Result<()> {
    run(args).map(|_| ())
}

/// Run `civs reproduce`; what happened to the runs (none simulated for `--plan` and `--merge`).
pub fn run(args: &ReproduceArgs) -> anyhow::Result<execute::Outcome> {
    let started = std::time::Instant::now();
    if !args.merge.is_empty() {
        merge(args, started)?;
        return Ok(execute::Outcome::default());
    }
    let artifacts = artifacts(args)?;
    for n in &artifacts.curve_rows_without_blob {
        eprintln!(
            "warning: {} lists checkpoint {n}, which has no {}/{n:03}/model.blob: not run",
            artifacts.dir.join(artifacts::LEARNING_CURVE).display(),
            artifacts.dir.join(artifacts::CHECKPOINTS).display()
        );
    }
    let campaign = Campaign::new(sizes(args)?, &artifacts);
    if let Some(plan) = &args.plan {
        write_plan(args, &campaign, plan)?;
        return Ok(execute::Outcome::default());
    }
    claim(&args.out, &campaign)?;
    let executor = executor(args, &artifacts);
    let (groups, how) = if let Some(shard) = args.shard {
        (
            campaign.shard(shard),
            format!("shard {}/{}", shard.index, shard.count),
        )
    } else if !args.only.is_empty() {
        (
            only_groups(&campaign, &args.only)?,
            format!("--only {}", args.only.join(",")),
        )
    } else {
        (
            campaign.groups(),
            "the whole campaign on one machine".to_string(),
        )
    };
    let outcome = executor.execute(groups)?;
    let wall = started.elapsed().as_secs_f64();
    write_timing(&args.out, &how, wall, &outcome, &executor)?;
    eprintln!(
        "civs reproduce: {} runs simulated, {} already complete, {} failed, in {wall:.0} s",
        outcome.ran.len(),
        outcome.skipped.len(),
        outcome.failed.len()
    );
    if !outcome.failed.is_empty() {
        let list: Vec<String> = outcome
            .failed
            .iter()
            .map(|(id, why)| format!("  {id}: {why}"))
            .collect();
        anyhow::bail!(
            "{} runs failed (the others are complete in {}; rerun the same command to retry only these):\n{}",
            outcome.failed.len(),
            rundir::runs_dir(&args.out).display(),
            list.join("\n")
        );
    }
    if args.shard.is_some() || !args.only.is_empty() {
        eprintln!(
            "civs reproduce: {how} complete in {}; build the figures with `civs reproduce --merge DIR... --out DIR`",
            args.out.display()
        );
        return Ok(outcome);
    }
    publish(&args.out, &campaign, how, wall)?;
    Ok(outcome)
}

/// The groups of `--only`: each run alone, a `random` run after its drl run.
fn only_groups(campaign: &Campaign, ids: &[String]) -> anyhow::Result<Vec<campaign::Group>> {
    let all = campaign.runs();
    let mut groups = Vec::new();
    for id in ids {
        let Some(spec) = all.iter().find(|r| &r.id == id) else {
            let examples: Vec<&str> = all.iter().take(3).map(|r| r.id.as_str()).collect();
            anyhow::bail!(
                "--only {id}: no such run in this campaign (ids look like {}; `civs reproduce --plan FILE` lists them all)",
                examples.join(", ")
            );
        };
        let mut runs = Vec::new();
        if let Some(source) = spec.share_source() {
            if let Some(drl) = all.iter().find(|r| r.id == source) {
                runs.push(drl.clone());
            }
        }
        runs.push(spec.clone());
        groups.push(campaign::Group { runs });
    }
    Ok(groups)
}

fn shell_quote(s: &str) -> String {
    if !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "/._-=,:+@".contains(c))
    {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', "'\\''"))
    }
}

fn absolute(p: &Path) -> PathBuf {
    std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf())
}

/// `--plan FILE`: one `civs reproduce --only ID` line per run, stage 1 first.
fn write_plan(args: &ReproduceArgs, campaign: &Campaign, plan: &Path) -> anyhow::Result<()> {
    let exe = std::env::current_exe().context("cannot find the civs executable's path")?;
    let mut common = vec![
        shell_quote(&exe.display().to_string()),
        "reproduce".into(),
        "--quiet".into(),
        "--out".into(),
        shell_quote(&absolute(&args.out).display().to_string()),
        "--model".into(),
        shell_quote(
            &absolute(
                args.model
                    .as_deref()
                    .unwrap_or(Path::new("model/artifacts")),
            )
            .display()
            .to_string(),
        ),
    ];
    if let Some(sizes) = &args.sizes {
        common.push("--sizes".into());
        common.push(shell_quote(&absolute(sizes).display().to_string()));
    } else if args.quick {
        common.push("--quick".into());
    }
    if let Some(t) = args.threads_per_run {
        common.push(format!("--threads-per-run={t}"));
    }
    let runs = campaign.runs();
    let (stage1, stage2): (Vec<&RunSpec>, Vec<&RunSpec>) =
        runs.iter().partition(|r| r.share_source().is_none());
    let mut text = String::new();
    for (stage, list) in [(1, stage1), (2, stage2)] {
        if args.stage.is_some_and(|s| s != stage) {
            continue;
        }
        for r in list {
            text.push_str(&format!("{} --jobs 1 --only {}\n", common.join(" "), r.id));
        }
    }
    std::fs::write(plan, &text).with_context(|| format!("cannot write {}", plan.display()))?;
    eprintln!(
        "civs reproduce: {} runs written to {} (stage 1: every run but random; stage 2: random, \
         after stage 1); then `civs reproduce --merge {} --out {}`",
        text.lines().count(),
        plan.display(),
        args.out.display(),
        args.out.display()
    );
    Ok(())
}

fn write_timing(
    out: &Path,
    how: &str,
    wall: f64,
    outcome: &execute::Outcome,
    executor: &Executor,
) -> anyhow::Result<()> {
    let timing = serde_json::json!({
        "how": how,
        "wall_seconds": wall,
        "machine": crate::console::machine_description(),
        "jobs": executor.jobs,
        "threads_per_run": executor.threads_per_run,
        "runs_simulated": outcome.ran.iter().map(|(id, w)| serde_json::json!({"id": id, "wall_seconds": w})).collect::<Vec<_>>(),
        "runs_skipped": outcome.skipped,
        "runs_failed": outcome.failed.iter().map(|(id, why)| serde_json::json!({"id": id, "error": why})).collect::<Vec<_>>(),
    });
    let path = out.join(format!("timing-{}.json", std::process::id()));
    std::fs::write(&path, serde_json::to_string_pretty(&timing)? + "\n")
        .with_context(|| format!("cannot write {}", path.display()))
}

/// Every run of `campaign`, complete in `runs_dir` of `out`; the missing ones as an error.
fn collect(out: &Path, campaign: &Campaign) -> anyhow::Result<Vec<CompleteRun>> {
    let runs = rundir::runs_dir(out);
    let mut complete = Vec::new();
    let mut missing = Vec::new();
    for spec in campaign.runs() {
        match rundir::read_complete(&runs, &spec) {
            Some(run) => complete.push(run),
            None => missing.push(spec.id),
        }
    }
    if !missing.is_empty() {
        anyhow::bail!(
            "{} of the campaign's runs are missing or incomplete in {}: {}; run them (rerun the \
             campaign, the shards that hold them, or `civs reproduce --out DIR --only ID,...`) \
             and merge again",
            missing.len(),
            runs.display(),
            missing.join(", ")
        );
    }
    Ok(complete)
}

/// Results, figures and the report into `out`.
fn publish(out: &Path, campaign: &Campaign, how: String, wall: f64) -> anyhow::Result<()> {
    let runs = collect(out, campaign)?;
    let results = Results::aggregate(campaign, &runs);
    results.write(out)?;
    let mut figures = Vec::new();
    for figure in figures::all(&results) {
        figure.save(out)?;
        figures.push((figure.stem.clone(), figure.title.clone()));
    }
    let timing = report::Timing {
        machine: crate::console::machine_description(),
        how,
        wall_seconds: wall,
        run_walls: runs
            .iter()
            .map(|r| {
                let s = &r.record.spec;
                (
                    s.protocol.name().to_string(),
                    s.vehicles,
                    s.checkpoint.is_some(),
                    r.metrics.wall_seconds,
                )
            })
            .collect(),
    };
    let md = report::render(&results, &figures, &timing);
    let path = out.join("REPORT.md");
    std::fs::write(&path, md).with_context(|| format!("cannot write {}", path.display()))?;
    eprintln!(
        "civs reproduce: {} runs; figures, results.json, results.csv and {} written",
        runs.len(),
        path.display()
    );
    Ok(())
}

/// `--merge DIR... --out DIR`.
fn merge(args: &ReproduceArgs, started: std::time::Instant) -> anyhow::Result<()> {
    let mut campaign: Option<(PathBuf, Campaign)> = None;
    for dir in &args.merge {
        let Some(c) = read_campaign(dir)? else {
            anyhow::bail!(
                "--merge {}: no {CAMPAIGN_JSON} there: not the --out folder of a civs reproduce shard or run",
                dir.display()
            );
        };
        match &campaign {
            None => campaign = Some((dir.clone(), c)),
            Some((first, seen)) if *seen != c => anyhow::bail!(
                "--merge: {} and {} are different campaigns (sizes, model or checkpoints differ): merge shards of one campaign",
                first.display(),
                dir.display()
            ),
            Some(_) => {}
        }
    }
    let Some((_, campaign)) = campaign else {
        anyhow::bail!("--merge needs at least one folder");
    };
    claim(&args.out, &campaign)?;
    let out_runs = rundir::runs_dir(&args.out);
    std::fs::create_dir_all(&out_runs)
        .with_context(|| format!("cannot create {}", out_runs.display()))?;
    for spec in campaign.runs() {
        if rundir::read_complete(&out_runs, &spec).is_some() {
            continue;
        }
        for dir in &args.merge {
            let from = rundir::runs_dir(dir);
            if rundir::read_complete(&from, &spec).is_some() {
                copy_run(&from, &out_runs, &spec)?;
                break;
            }
        }
    }
    let how = format!(
        "a merge of {}",
        args.merge
            .iter()
            .map(|d| format!("{} ({})", d.display(), invocations(d)))
            .collect::<Vec<_>>()
            .join(", ")
    );
    publish(&args.out, &campaign, how, started.elapsed().as_secs_f64())
}

/// What the `timing-*.json` files of a campaign folder say: each invocation and its wall time.
fn invocations(dir: &Path) -> String {
    let mut found = Vec::new();
    if let Ok(entries) = std::fs::read_dir(dir) {
        for entry in entries.flatten() {
            let name = entry.file_name().to_string_lossy().into_owned();
            if !(name.starts_with("timing-") && name.ends_with(".json")) {
                continue;
            }
            let json: Option<serde_json::Value> = std::fs::read_to_string(entry.path())
                .ok()
                .and_then(|t| serde_json::from_str(&t).ok());
            if let Some(j) = json {
                let ran = j["runs_simulated"].as_array().map_or(0, Vec::len);
                if ran > 0 {
                    found.push(format!(
                        "{}: {ran} runs in {:.0} s wall, {} jobs × {} threads",
                        j["how"].as_str().unwrap_or("?"),
                        j["wall_seconds"].as_f64().unwrap_or(f64::NAN),
                        j["jobs"],
                        j["threads_per_run"]
                    ));
                }
            }
        }
    }
    found.sort();
    if found.is_empty() {
        "no timing recorded".into()
    } else {
        found.join("; ")
    }
}

fn copy_run(from: &Path, to: &Path, spec: &RunSpec) -> anyhow::Result<()> {
    let tmp = rundir::temporary(to, &spec.id)
        .with_context(|| format!("cannot create a temporary folder in {}", to.display()))?;
    let src = from.join(&spec.id);
    let copied = (|| -> std::io::Result<()> {
        for entry in std::fs::read_dir(&src)? {
            let entry = entry?;
            if entry.file_type()?.is_file() {
                std::fs::copy(entry.path(), tmp.join(entry.file_name()))?;
            }
        }
        rundir::publish(to, &tmp, spec)
    })();
    if let Err(e) = copied {
        let _ = std::fs::remove_dir_all(&tmp);
        anyhow::bail!("cannot copy {} into {}: {e}", src.display(), to.display());
    }
    Ok(())
}
