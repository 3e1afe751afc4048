//! `cargo xtask test`: every check the README's test command promises, in order.

use std::path::Path;
use std::process::Command;

use anyhow::{bail, Result};

/// One step: a name for the report and the cargo arguments.
struct Step {
    name: &'static str,
    args: Vec<&'static str>,
}

/// Run fmt, clippy, the workspace tests (nextest when installed), the doc tests, then
/// `cargo xtask qemu`; every step runs, and the command fails naming each step that failed.
pub fn run(root: &Path) -> Result<()> {
    let tests = if crate::tools::on_path("cargo-nextest", "cargo-nextest").is_ok() {
        Step {
            name: "workspace tests (nextest)",
            args: vec!["nextest", "run", "--workspace", "--no-fail-fast"],
        }
    } else {
        Step {
            name: "workspace tests",
            args: vec!["test", "--workspace", "--no-fail-fast"],
        }
    };
    let steps = [
        Step {
            name: "cargo fmt --check",
            args: vec!["fmt", "--all", "--", "--check"],
        },
        Step {
            name: "clippy -D warnings",
            args: vec![
                "clippy",
                "--workspace",
                "--all-targets",
                "--",
                "-D",
                "warnings",
            ],
        },
        tests,
        Step {
            name: "doc tests",
            args: vec!["test", "--workspace", "--doc"],
        },
        Step {
            name: "cargo xtask qemu",
            args: vec!["xtask", "qemu"],
        },
    ];
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let mut failed = Vec::new();
    for step in &steps {
        println!("xtask test: {} ...", step.name);
        let status = Command::new(&cargo)
            .current_dir(root)
            .args(&step.args)
            .status();
        match status {
            Ok(status) if status.success() => println!("xtask test: {} passed", step.name),
            Ok(status) => {
                println!("xtask test: {} FAILED ({status})", step.name);
                failed.push(step.name);
            }
            Err(err) => {
                println!("xtask test: {} could not start: {err}", step.name);
                failed.push(step.name);
            }
        }
    }
    // The plain closing line CI reads: steps, not tests (each runner printed its own counts).
    println!(
        "steps: {} passed, {} failed",
        steps.len() - failed.len(),
        failed.len()
    );
    if !failed.is_empty() {
        bail!(
            "{} of {} steps failed: {}",
            failed.len(),
            steps.len(),
            failed.join(", ")
        );
    }
    println!("xtask test: all {} steps passed", steps.len());
    Ok(())
}
