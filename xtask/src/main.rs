//! `cargo xtask` — build tooling for CIVS-OBU.
//!
//! - `cargo xtask qemu`: the firmware on an emulated Cortex-M4F, checked bit for bit against the
//!   host build on the same inputs, with its footprint held against `hil/m4/budget.toml`;
//! - `cargo xtask test`: the README's test command (fmt, clippy, tests, doc tests, then `qemu`).

mod assets;
mod budget;
mod compare;
mod elf_size;
mod image;
mod qemu;
mod scene;
mod test_cmd;
mod tools;

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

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

/// How long the image may run on QEMU (it needs about a second).
const QEMU_TIMEOUT: Duration = Duration::from_secs(120);

fn qemu_cmd(root: &Path) -> anyhow::Result<()> {
    let tools = tools::cross_tools()?;
    let target_dir = root.join("target/cortex-m");
    let assets_dir = target_dir.join("assets");
    let assets = assets::generate(&assets_dir)?;
    println!(
        "xtask qemu: random blob (seed {}, {} B, with f32 section), script of {} ticks ({} B)",
        assets::BLOB_SEED,
        assets.blob.len(),
        scene::TICKS,
        assets.script.len()
    );
    let elf = image::build(root, &tools, &assets_dir, &target_dir)?;
    let run = qemu::run(&tools.qemu, &elf, QEMU_TIMEOUT)?;
    print!("{}", run.stdout);
    eprint!("{}", run.stderr);

    let image_records = compare::parse_records(&run.stdout, "image output")?;
    let host_records = compare::host_records(&assets.blob, &assets.script)?;
    let agreement = compare::compare(&image_records, &host_records)?;
    let states = compare::field(&run.stdout, "end ", "states")?;
    if states != image_records.len() as u64 {
        anyhow::bail!(
            "the image says it decided {states} states but printed {}",
            image_records.len()
        );
    }
    let transmits = image_records
        .iter()
        .filter(|r| r.verdict == civs_replay::record::Verdict::Transmit)
        .count();
    let forward_i8: Vec<u64> = image_records.iter().map(|r| r.cost.forward_i8).collect();
    let per_pass = forward_i8.iter().sum::<u64>() / forward_i8.len() as u64;
    let (lo, hi) = (forward_i8.iter().min(), forward_i8.iter().max());
    if per_pass == 0 {
        anyhow::bail!(
            "the image measured 0 instructions per int8 forward pass: SysTick is not counting"
        );
    }
    let stack = compare::field(&run.stdout, "stack ", "high_water")?;
    let footprint = elf_size::footprint(&elf)?;
    let budget_path = root.join("hil/m4/budget.toml");
    let budget = budget::load(&budget_path)?;
    let measured = budget::Measured {
        flash: footprint.flash,
        ram: footprint.ram,
        stack,
    };
    budget::check(&budget, &measured, &budget_path)?;
    println!(
        "xtask qemu: int8 forward pass {}..{} instructions over the states; f32 Q bit-identical on \
         {}/{} states (max |diff| {:e}); {transmits} Transmit, {} Discard",
        lo.copied().unwrap_or(0),
        hi.copied().unwrap_or(0),
        agreement.f32_identical,
        agreement.states,
        agreement.f32_max_abs_diff,
        agreement.states - transmits,
    );
    println!(
        "qemu summary: {} states checked, decisions and int8 Q bit-identical: match; {per_pass} \
         instructions (emulated core) per int8 forward pass; flash {} B (text+rodata), static RAM \
         {} B (data+bss), stack high-water {stack} B (painted); within budget",
        agreement.states, footprint.flash, footprint.ram
    );
    Ok(())
}
