//! `cargo xtask reproduce [ARGS]` — the main job: builds `civs` in release and runs
//! `civs reproduce ARGS` from the workspace root (`--out runs/reproduce` unless ARGS name one).
//!
//! Everything else — the campaign, the shipped model (`model/artifacts`, or `--model DIR`),
//! `random` at drl's Transmit share, the figures and the report — is `civs reproduce`'s
//! (`host-sim/src/reproduce/`, `docs/reproduce.md`).

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{bail, Context, Result};

/// Build `civs` and run `civs reproduce` with `args`.
pub fn run(root: &Path, args: &[String]) -> Result<()> {
    eprintln!("reproduce: building civs (release)");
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
        .context("cannot run cargo build")?;
    if !status.success() {
        bail!("cargo build --release -p civs-sim --bin civs failed");
    }
    let target =
        std::env::var_os("CARGO_TARGET_DIR").map_or_else(|| root.join("target"), PathBuf::from);
    let civs = target.join("release/civs");
    let mut command = Command::new(&civs);
    command.current_dir(root).arg("reproduce").args(args);
    let asks_help = args.iter().any(|a| a == "-h" || a == "--help");
    if !asks_help && !args.iter().any(|a| a == "--out" || a.starts_with("--out=")) {
        command.args(["--out", "runs/reproduce"]);
    }
    let status = command
        .status()
        .with_context(|| format!("cannot run {}", civs.display()))?;
    if !status.success() {
        bail!("civs reproduce failed ({status}); its messages above say which runs and what to do");
    }
    Ok(())
}
