//! `cargo xtask` — build tooling for CIVS-OBU.
//!
//! - `cargo xtask qemu`: the firmware on an emulated Cortex-M4F, checked bit for bit against the
//!   host build on the same inputs, with its footprint held against `hil/m4/budget.toml`;
//! - `cargo xtask test`: the README's test command (fmt, clippy, tests, doc tests, then `qemu`);
//! - `cargo xtask reproduce`: the main job, `civs reproduce` (the paper's evaluation end to end)
//!   after a release build of `civs`.

mod assets;
mod budget;
mod compare;
mod elf_size;
mod image;
mod qemu;
mod qemu_cmd;
mod reproduce;
mod scene;
mod test_cmd;
mod tools;
mod tracker_check;

use std::path::{Path, PathBuf};
use std::process::ExitCode;

const USAGE: &str = "usage: cargo xtask <command>\n\n\
  qemu   build the Cortex-M4F image, run it on QEMU mps2-an386, compare it with the host build\n\
  test   fmt --check, clippy -D warnings, workspace tests, doc tests, then qemu\n\
  reproduce [--quick] [--out DIR] [--model DIR] [ARGS of civs reproduce]\n\
         build civs (release), run civs reproduce (default --out runs/reproduce): the paper's\n\
         evaluation on town02, Figures 7-9, results.json, REPORT.md (--help lists every option)";

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let root = workspace_root();
    let result = match args.first().map(String::as_str) {
        Some("qemu") if args.len() == 1 => qemu_cmd::run(&root),
        Some("test") if args.len() == 1 => match test_cmd::run(&root) {
            // The failed steps are named in the closing lines already.
            Ok(false) => return ExitCode::FAILURE,
            other => other.map(|_| ()),
        },
        Some("reproduce") => reproduce::run(&root, &args[1..]),
        Some("evaluate") => {
            eprintln!("xtask: `evaluate` is now `cargo xtask reproduce` (the same grid, with 5 seeds, confidence intervals, the checkpoints' Figures 8-9 and a report); `cargo xtask reproduce --quick` for a smoke run");
            return ExitCode::from(2);
        }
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
