//! `cargo xtask test`: every check the README's test command promises, in order.
//!
//! Every step runs even after a failure; the output of each is passed through as it comes and
//! scanned for the test runners' counts, so the command closes on one plain line with the total
//! of tests run — `tests: N passed, M failed` — followed only by the verdict.

use std::io::{BufRead, BufReader, Read, Write};
use std::path::Path;
use std::process::{Command, Stdio};

use anyhow::{Context, Result};

/// One step: a name for the report and the cargo arguments.
struct Step {
    name: &'static str,
    args: &'static [&'static str],
}

/// Passed and failed tests counted from runner output.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counts {
    /// Tests passed.
    pub passed: u64,
    /// Tests failed.
    pub failed: u64,
}

impl Counts {
    /// Add the counts one output line reports: a libtest `test result: ok. 3 passed; 1 failed; …`
    /// or a nextest `Summary [ 1.2s] 7 tests run: 6 passed, 1 failed, 0 skipped`.
    pub fn add_line(&mut self, line: &str) {
        let line = line.trim();
        let counted = if let Some(rest) = line.strip_prefix("test result:") {
            rest
        } else if let Some((_, rest)) = line.split_once(" tests run:") {
            if !line.starts_with("Summary") {
                return;
            }
            rest
        } else {
            return;
        };
        self.passed += number_before(counted, "passed");
        self.failed += number_before(counted, "failed");
    }
}

/// The number right before `word` (`"6 passed"` → 6), or 0.
fn number_before(text: &str, word: &str) -> u64 {
    let words: Vec<&str> = text
        .split(|c: char| c.is_whitespace() || c == ',' || c == ';')
        .collect();
    words
        .windows(2)
        .find(|w| w[1] == word)
        .and_then(|w| w[0].parse().ok())
        .unwrap_or(0)
}

const FMT: Step = Step {
    name: "cargo fmt --check",
    args: &["fmt", "--all", "--", "--check"],
};
/// `hil/m4` is outside the workspace, so `--all` does not reach it.
const FMT_M4: Step = Step {
    name: "cargo fmt --check (hil/m4)",
    args: &[
        "fmt",
        "--manifest-path",
        "hil/m4/Cargo.toml",
        "--",
        "--check",
    ],
};
const CLIPPY: Step = Step {
    name: "clippy -D warnings",
    args: &[
        "clippy",
        "--workspace",
        "--all-targets",
        "--",
        "-D",
        "warnings",
    ],
};
const NEXTEST: Step = Step {
    name: "workspace tests (nextest)",
    args: &["nextest", "run", "--workspace", "--no-fail-fast"],
};
const CARGO_TEST: Step = Step {
    name: "workspace tests",
    args: &["test", "--workspace", "--no-fail-fast"],
};
const DOC_TESTS: Step = Step {
    name: "doc tests",
    args: &["test", "--workspace", "--doc"],
};
const TRAIN_QUICK: Step = Step {
    name: "civs train --quick and civs verify (--features train)",
    args: &[
        "test",
        "-p",
        "civs-sim",
        "--features",
        "train",
        "--test",
        "train_quick",
    ],
};
const QEMU: Step = Step {
    name: "cargo xtask qemu",
    args: &["xtask", "qemu"],
};

/// Install what the tests need and the machine lacks (the cross toolchain and QEMU from apt as
/// root, SUMO from pip: [`crate::tools::provision`]), then run fmt (workspace and `hil/m4`),
/// clippy, the workspace tests (nextest when installed), the doc tests, then `cargo xtask qemu`.
/// `Ok(true)` when every step passed; the closing lines say which failed.
pub fn run(root: &Path) -> Result<bool> {
    // Whatever cannot be installed is said here; the steps that need it then fail by name.
    let provisioned = crate::tools::provision()?;
    let tests = if crate::tools::on_path("cargo-nextest", "cargo-nextest").is_ok() {
        NEXTEST
    } else {
        CARGO_TEST
    };
    let steps = [FMT, FMT_M4, CLIPPY, tests, DOC_TESTS, TRAIN_QUICK, QEMU];
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let mut failed = Vec::new();
    let mut counts = Counts::default();
    for step in &steps {
        println!("xtask test: {} ...", step.name);
        let mut command = Command::new(&cargo);
        command.current_dir(root).args(step.args);
        match run_counting(command, &mut counts) {
            Ok(true) => println!("xtask test: {} passed", step.name),
            Ok(false) => {
                println!("xtask test: {} FAILED", step.name);
                failed.push(step.name);
            }
            Err(err) => {
                println!("xtask test: {} could not run: {err:#}", step.name);
                failed.push(step.name);
            }
        }
    }
    if !provisioned {
        println!("xtask test: some tools could not be installed (see the first lines)");
    }
    if failed.is_empty() {
        println!("xtask test: all {} steps passed", steps.len());
    } else {
        println!(
            "xtask test: {} of {} steps FAILED: {}",
            failed.len(),
            steps.len(),
            failed.join(", ")
        );
    }
    println!("tests: {} passed, {} failed", counts.passed, counts.failed);
    Ok(failed.is_empty())
}

/// Run `command`, passing its stdout and stderr through line by line and counting tests.
fn run_counting(mut command: Command, counts: &mut Counts) -> Result<bool> {
    let mut child = command
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .with_context(|| format!("cannot start {command:?}"))?;
    let stdout = child.stdout.take().context("stdout was not captured")?;
    let stderr = child.stderr.take().context("stderr was not captured")?;
    let err_thread = std::thread::spawn(move || pass_through(stderr, std::io::stderr()));
    let mut out_counts = pass_through(stdout, std::io::stdout());
    let err_counts = err_thread.join().unwrap_or_default();
    out_counts.passed += err_counts.passed;
    out_counts.failed += err_counts.failed;
    counts.passed += out_counts.passed;
    counts.failed += out_counts.failed;
    let status = child
        .wait()
        .with_context(|| format!("cannot wait for {command:?}"))?;
    Ok(status.success())
}

/// Copy `from` to `to` line by line; the test counts seen on the way.
fn pass_through(from: impl Read, mut to: impl Write) -> Counts {
    let mut counts = Counts::default();
    for line in BufReader::new(from).lines().map_while(Result::ok) {
        counts.add_line(&line);
        let _ = writeln!(to, "{line}");
    }
    counts
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn libtest_and_nextest_summaries_are_counted() {
        let mut c = Counts::default();
        c.add_line("test result: ok. 13 passed; 0 failed; 0 ignored; 0 measured; 0 filtered out");
        c.add_line("test result: FAILED. 0 passed; 1 failed; 0 ignored; 0 measured");
        c.add_line("     Summary [  46.493s] 258 tests run: 256 passed, 2 failed, 0 skipped");
        assert_eq!(
            c,
            Counts {
                passed: 269,
                failed: 3
            }
        );
    }

    #[test]
    fn other_lines_count_nothing() {
        let mut c = Counts::default();
        c.add_line("test budget::tests::each_excess_is_named ... ok");
        c.add_line("        PASS [   0.011s] (252/258) xtask qemu_cmd::tests::x");
        c.add_line("Starting 258 tests across 40 binaries");
        c.add_line("tests: 5 passed, 0 failed");
        assert_eq!(c, Counts::default());
    }
}
