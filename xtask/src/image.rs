//! Cross-building the Cortex-M4F image with Debian's rustc-web (shared/recipes/cortex-m.md).

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{bail, Context, Result};

use crate::tools::CrossTools;

/// The image's target triple.
pub const TARGET: &str = "thumbv7em-none-eabihf";

/// The environment variable through which the image's build script finds its assets.
pub const ASSETS_ENV: &str = "CIVS_M4_ASSETS";

/// Build `hil/m4` in release mode with its assets; returns the ELF path.
///
/// Not `--locked`: `hil/m4/Cargo.lock` is committed, but a dependency the firmware gains later
/// must not break the run (every version is pinned with `=` anyway).
pub fn build(root: &Path, tools: &CrossTools, assets: &Path, target_dir: &Path) -> Result<PathBuf> {
    let manifest = root.join("hil/m4/Cargo.toml");
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let status = Command::new(&cargo)
        .current_dir(root.join("hil/m4"))
        .args(["build", "--release", "--target", TARGET, "--manifest-path"])
        .arg(&manifest)
        .arg("--target-dir")
        .arg(target_dir)
        .args([
            "-Zbuild-std=core,compiler_builtins",
            "-Zbuild-std-features=compiler-builtins-mem",
        ])
        .env("RUSTC", &tools.rustc)
        .env("RUSTC_BOOTSTRAP", "1")
        .env("CARGO_TARGET_THUMBV7EM_NONE_EABIHF_LINKER", &tools.linker)
        // Tuned for the core the image runs on: its scheduling model keeps the int8 kernels'
        // loops free of register spills (docs/kernels.md).
        .env(
            "RUSTFLAGS",
            "-C link-arg=-Tlink.x -C linker-flavor=ld -C target-cpu=cortex-m4",
        )
        .env_remove("RUSTC_WRAPPER")
        .env_remove("RUSTC_WORKSPACE_WRAPPER")
        .env_remove("CARGO_ENCODED_RUSTFLAGS")
        .env(ASSETS_ENV, assets)
        .status()
        .with_context(|| format!("cannot run {cargo:?} to build {}", manifest.display()))?;
    if !status.success() {
        bail!(
            "building the Cortex-M4F image ({}) failed: {status}",
            manifest.display()
        );
    }
    let elf = target_dir.join(TARGET).join("release/civs-m4");
    if !elf.is_file() {
        bail!("the image build succeeded but {} is missing", elf.display());
    }
    Ok(elf)
}
