//! `cargo xtask` — build tooling for CIVS-OBU.
//!
//! - `cargo xtask qemu`: the firmware on an emulated Cortex-M4F, checked bit for bit against the
//!   host build on the same inputs, with its footprint held against `hil/m4/budget.toml`;
//! - `cargo xtask test`: the README's test command (fmt, clippy, tests, doc tests, then `qemu`).

mod budget;
mod elf_size;
mod image;
mod qemu;
mod test_cmd;
mod tools;

use std::path::{Path, PathBuf};
use std::process::ExitCode;

const USAGE: &str = "usage: cargo xtask <command>\n\n\
  qemu   build the Cortex-M4F image, run it on QEMU mps2-an386, compare it with the host build\n\
  test   fmt --check, clippy -D warnings, workspace tests, doc tests, then qemu";

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let root = workspace_root();
    let result = match args.first().map(String::as_str) {
        Some("qemu") if args.len() == 1 => qemu_cmd(&root),
        Some("test") if args.len() == 1 => test_cmd::run(&root),
        Some("help" | "-h" | "--help") => {
            println!("{USAGE}");
            return ExitCode::SUCCESS;
        }
        _ => {
            eprintln!("{USAGE}");
            return ExitCode::from(2);
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("xtask: error: {err:#}");
            ExitCode::FAILURE
        }
    }
}

/// The workspace root: the parent of this crate's manifest directory.
fn workspace_root() -> PathBuf {
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR"));
    manifest.parent().unwrap_or(manifest).to_path_buf()
}

fn qemu_cmd(root: &Path) -> anyhow::Result<()> {
    let tools = tools::cross_tools()?;
    let target_dir = root.join("target/cortex-m");
    let assets = target_dir.join("assets");
    std::fs::create_dir_all(&assets)?;
    let elf = image::build(root, &tools, &assets, &target_dir)?;
    let run = qemu::run(&tools.qemu, &elf, std::time::Duration::from_secs(120))?;
    print!("{}", run.stdout);
    eprint!("{}", run.stderr);
    let footprint = elf_size::footprint(&elf)?;
    println!(
        "flash {} B, static RAM {} B",
        footprint.flash, footprint.ram
    );
    Ok(())
}
