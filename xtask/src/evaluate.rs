//! `cargo xtask evaluate` — the main job: the paper's evaluation grid on the simulator.
//!
//! Builds `civs` in release, runs `civs simulate` for every protocol and density of the paper's
//! test setting (Map 2 = `town02`, {50, 100, 150, 200} connected vehicles, 160 s, seed 1), charts
//! each density with `civs plot`, and writes `summary.csv`, `summary.json` and `SUMMARY.md` (with
//! the machine it ran on) into the output directory (default `runs/evaluate`).
//!
//! The `drl` protocol runs the shipped trained model (`model/artifacts/model.blob`, or `--model
//! FILE`); beside it `random` transmits at drl's measured Transmit share of the same density (the
//! reference a learned policy must beat), and `novelty` is the 2 m hand rule. Several seeds
//! (`--seeds`) are averaged; each run's figures stay in its folder.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{bail, Context, Result};

/// What to run.
struct Plan {
    out: PathBuf,
    densities: Vec<u32>,
    duration_s: u32,
    seeds: Vec<u64>,
    model: Option<PathBuf>,
}

const USAGE: &str =
    "usage: cargo xtask evaluate [--out DIR] [--quick] [--seeds N,N,..] [--duration S] [--model BLOB]\n\n\
  Runs civs simulate on town02 for every protocol (periodic, etsi, etsi-lookahead, drl with the\n\
  shipped model/artifacts/model.blob or --model, random at drl's Transmit share, novelty) at 50,\n\
  100, 150 and 200 connected vehicles for 160 s (--duration) and each seed (default 101; training\n\
  used town01 seeds 1-9 and town02 seed 1001), then writes plots and summary.csv / summary.json /\n\
  SUMMARY.md (means over the seeds) into DIR (default runs/evaluate).\n\
  --quick   50 and 100 vehicles for 20 s: a smoke run of the whole pipeline in about a minute";

fn parse(root: &Path, args: &[String]) -> Result<Plan> {
    let mut plan = Plan {
        out: root.join("runs/evaluate"),
        densities: vec![50, 100, 150, 200],
        duration_s: 160,
        seeds: vec![101],
        model: None,
    };
    let shipped = root.join("model/artifacts/model.blob");
    if shipped.is_file() {
        plan.model = Some(shipped);
    }
    let mut it = args.iter();
    while let Some(arg) = it.next() {
        let mut value = |name: &str| {
            it.next()
                .cloned()
                .with_context(|| format!("{name} needs a value\n\n{USAGE}"))
        };
        match arg.as_str() {
            "--out" => plan.out = PathBuf::from(value("--out")?),
            "--seeds" | "--seed" => {
                let v = value("--seeds")?;
                plan.seeds = v
                    .split(',')
                    .map(|s| s.trim().parse())
                    .collect::<Result<_, _>>()
                    .with_context(|| format!("--seeds {v}: not a list of unsigned integers"))?;
            }
            "--duration" => {
                let v = value("--duration")?;
                plan.duration_s = v
                    .parse()
                    .with_context(|| format!("--duration {v}: not whole seconds"))?;
            }
            "--model" => plan.model = Some(PathBuf::from(value("--model")?)),
            "--quick" => {
                plan.densities = vec![50, 100];
                plan.duration_s = 20;
            }
            "-h" | "--help" => {
                println!("{USAGE}");
                std::process::exit(0);
            }
            other => bail!("unknown argument {other:?}\n\n{USAGE}"),
        }
    }
    Ok(plan)
}

/// Run the evaluation.
pub fn run(root: &Path, args: &[String]) -> Result<()> {
    let plan = parse(root, args)?;
    if let Some(model) = &plan.model {
        if !model.is_file() {
            bail!("--model {}: no such file", model.display());
        }
    }
    eprintln!("evaluate: building civs (release)");
    let status = Command::new(env!("CARGO"))
        .current_dir(root)
        .args([
            "build",
            "--release",
            "--quiet",
            "-p",
            "civs-sim",
            "--bin",
            "civs",
        ])
        .status()
        .context("running cargo build")?;
    if !status.success() {
        bail!("cargo build --release -p civs-sim failed");
    }
    let target =
        std::env::var_os("CARGO_TARGET_DIR").map_or_else(|| root.join("target"), PathBuf::from);
    let civs = target.join("release/civs");
    std::fs::create_dir_all(&plan.out)
        .with_context(|| format!("creating {}", plan.out.display()))?;

    // drl first: random runs at its measured Transmit share.
    let mut protocols = Vec::new();
    if plan.model.is_some() {
        protocols.push("drl");
    }
    protocols.extend(["periodic", "etsi", "etsi-lookahead", "novelty"]);
    if plan.model.is_some() {
        protocols.push("random");
    }
    let mut rows = Vec::new();
    for &n in &plan.densities {
        let mut dirs = Vec::new();
        for &protocol in &protocols {
            let mut per_seed = Vec::new();
            for &seed in &plan.seeds {
                let dir = plan.out.join(format!("{protocol}-{n}-seed{seed}"));
                eprintln!(
                    "evaluate: town02, {n} vehicles, {protocol}, {} s, seed {seed}",
                    plan.duration_s
                );
                let mut cmd = Command::new(&civs);
                cmd.args([
                    "simulate",
                    "--quiet",
                    "--map",
                    "town02",
                    "--protocol",
                    protocol,
                ])
                .args(["--vehicles", &n.to_string()])
                .args(["--duration", &plan.duration_s.to_string()])
                .args(["--seed", &seed.to_string()])
                .arg("--out")
                .arg(&dir);
                if protocol == "drl" {
                    if let Some(model) = &plan.model {
                        cmd.arg("--model").arg(model);
                    }
                }
                if protocol == "random" {
                    // drl's share at this density and seed.
                    let drl = Row::read(&plan.out.join(format!("drl-{n}-seed{seed}")), "drl", n)?;
                    let share = drl.get("transmit_share").unwrap_or(1.0);
                    let config = plan.out.join(format!("random-{n}-seed{seed}.toml"));
                    std::fs::write(&config, format!("[random]\ntransmit_share = {share}\n"))
                        .with_context(|| format!("writing {}", config.display()))?;
                    cmd.arg("--config").arg(&config);
                }
                let status = cmd.status().context("running civs simulate")?;
                if !status.success() {
                    bail!("civs simulate failed for {protocol} at {n} vehicles, seed {seed} ({status})");
                }
                per_seed.push(Row::read(&dir, protocol, n)?);
                dirs.push(dir);
            }
            rows.push(Row::mean(&per_seed));
        }
        let chart = plan.out.join(format!("town02-{n}.svg"));
        let status = Command::new(&civs)
            .arg("plot")
            .arg("--out")
            .arg(&chart)
            .args(&dirs)
            .status()
            .context("running civs plot")?;
        if !status.success() {
            bail!("civs plot failed for {}", chart.display());
        }
    }
    write_summary(&plan, &rows)?;
    eprintln!("evaluate: wrote {}", plan.out.join("SUMMARY.md").display());
    Ok(())
}

/// The headline metrics of one run.
struct Row {
    protocol: String,
    vehicles: u32,
    values: Vec<(&'static str, f64)>,
}

const KEYS: [&str; 10] = [
    "detection_ratio",
    "detection_ratio_tracked",
    "transmit_share",
    "packet_reception_ratio",
    "objects_per_vehicle_per_s",
    "cpms_per_vehicle_per_s",
    "mean_cpm_bytes",
    "channel_load",
    "ear",
    "wall_seconds",
];

impl Row {
    fn read(dir: &Path, protocol: &str, vehicles: u32) -> Result<Row> {
        let path = dir.join("metrics.json");
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("reading {}", path.display()))?;
        let json: serde_json::Value =
            serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
        let mut values = Vec::new();
        for key in KEYS {
            let v = json
                .get(key)
                .and_then(serde_json::Value::as_f64)
                .with_context(|| format!("{}: no number at key {key}", path.display()))?;
            values.push((key, v));
        }
        Ok(Row {
            protocol: protocol.to_string(),
            vehicles,
            values,
        })
    }

    /// One value by key.
    fn get(&self, key: &str) -> Option<f64> {
        self.values.iter().find(|(k, _)| *k == key).map(|&(_, v)| v)
    }

    /// The mean over seeds of each value.
    fn mean(rows: &[Row]) -> Row {
        let n = rows.len().max(1) as f64;
        let values = KEYS
            .iter()
            .map(|&k| (k, rows.iter().filter_map(|r| r.get(k)).sum::<f64>() / n))
            .collect();
        Row {
            protocol: rows.first().map(|r| r.protocol.clone()).unwrap_or_default(),
            vehicles: rows.first().map_or(0, |r| r.vehicles),
            values,
        }
    }
}

/// CPU model and core count, from /proc/cpuinfo.
fn machine() -> String {
    let info = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let model = info
        .lines()
        .find_map(|l| {
            l.strip_prefix("model name")
                .map(|r| r.trim_start_matches([' ', '\t', ':']))
        })
        .unwrap_or("unknown CPU")
        .to_string();
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    format!("{model}, {cores} cores")
}

fn write_summary(plan: &Plan, rows: &[Row]) -> Result<()> {
    let mut csv = String::from("protocol,vehicles");
    for key in KEYS {
        let _ = write!(csv, ",{key}");
    }
    csv.push('\n');
    let mut md = format!(
        "# Evaluation on town02 (the paper's Map 2)\n\n{} s per run, mean over seeds {:?}, measured on {}.\n\
         Regenerate with `cargo xtask evaluate`.\n\n| protocol | vehicles |",
        plan.duration_s,
        plan.seeds,
        machine()
    );
    for key in KEYS {
        let _ = write!(md, " {key} |");
    }
    md.push_str("\n|---|---|");
    md.push_str(&"---|".repeat(KEYS.len()));
    md.push('\n');
    let mut json = Vec::new();
    for row in rows {
        let _ = write!(csv, "{},{}", row.protocol, row.vehicles);
        let _ = write!(md, "| {} | {} |", row.protocol, row.vehicles);
        let mut obj = serde_json::Map::new();
        obj.insert("protocol".into(), row.protocol.clone().into());
        obj.insert("vehicles".into(), row.vehicles.into());
        for (key, v) in &row.values {
            let _ = write!(csv, ",{v}");
            let _ = write!(md, " {v:.3} |");
            obj.insert((*key).into(), (*v).into());
        }
        csv.push('\n');
        md.push('\n');
        json.push(serde_json::Value::Object(obj));
    }
    // The learned policy's Transmit share per network-load level (is it more than thinning?).
    md.push_str("\nTransmit share by network-load level ψ (vehicle-ticks that sent a CPM; mean over seeds, empty where a level never occurred):\n\n| protocol | vehicles | ψ 1 | ψ 2 | ψ 3 | ψ 4 | ψ 5 |\n|---|---|---|---|---|---|---|\n");
    for row in rows
        .iter()
        .filter(|r| r.protocol == "drl" || r.protocol == "periodic")
    {
        let _ = write!(md, "| {} | {} |", row.protocol, row.vehicles);
        for level in 0..5 {
            let mut values = Vec::new();
            for &seed in &plan.seeds {
                let path = plan
                    .out
                    .join(format!("{}-{}-seed{seed}", row.protocol, row.vehicles))
                    .join("metrics.json");
                let json: serde_json::Value = std::fs::read_to_string(&path)
                    .ok()
                    .and_then(|t| serde_json::from_str(&t).ok())
                    .unwrap_or_default();
                if let Some(v) = json["transmit_share_by_psi"][level].as_f64() {
                    values.push(v);
                }
            }
            if values.is_empty() {
                md.push_str(" |");
            } else {
                let mean = values.iter().sum::<f64>() / values.len() as f64;
                let _ = write!(md, " {mean:.3} |");
            }
        }
        md.push('\n');
    }
    md.push_str("\nCharts: ");
    for n in &plan.densities {
        let _ = write!(md, "[{n} vehicles](town02-{n}.svg) ");
    }
    md.push('\n');
    let write = |name: &str, text: &str| {
        let path = plan.out.join(name);
        std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))
    };
    write("summary.csv", &csv)?;
    write("summary.json", &serde_json::to_string_pretty(&json)?)?;
    write("SUMMARY.md", &md)?;
    Ok(())
}
