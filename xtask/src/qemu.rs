//! Running the image on QEMU `mps2-an386` (Cortex-M4F) with semihosting, under a timeout.

use std::io::Read;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};

/// `-icount shift`: each instruction advances virtual time by 2^3 ns, so one SysTick tick
/// (25 MHz) is 5 instructions (the image calibrates this itself and prints it).
pub const ICOUNT_SHIFT: u32 = 3;

/// What the image printed and how it ended.
#[derive(Debug)]
pub struct Run {
    /// Semihosting stdout.
    pub stdout: String,
    /// Semihosting stderr (panic messages).
    pub stderr: String,
}

/// Run `elf`; fail on a non-zero exit or when it runs longer than `timeout`.
pub fn run(qemu: &Path, elf: &Path, timeout: Duration) -> Result<Run> {
    let mut child = Command::new(qemu)
        .args(["-cpu", "cortex-m4", "-machine", "mps2-an386", "-nographic"])
        .args(["-semihosting-config", "enable=on,target=native"])
        .args(["-icount", &format!("shift={ICOUNT_SHIFT}")])
        .arg("-kernel")
        .arg(elf)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .with_context(|| format!("cannot start {}", qemu.display()))?;
    // Drain both pipes on threads so a chatty image cannot block on a full pipe.
    let mut stdout_pipe = child
        .stdout
        .take()
        .context("QEMU stdout was not captured")?;
    let mut stderr_pipe = child
        .stderr
        .take()
        .context("QEMU stderr was not captured")?;
    let out_thread = std::thread::spawn(move || {
        let mut s = String::new();
        stdout_pipe.read_to_string(&mut s).map(|_| s)
    });
    let err_thread = std::thread::spawn(move || {
        let mut s = String::new();
        stderr_pipe.read_to_string(&mut s).map(|_| s)
    });
    let deadline = Instant::now() + timeout;
    let status = loop {
        if let Some(status) = child.try_wait().context("cannot wait for QEMU")? {
            break status;
        }
        if Instant::now() >= deadline {
            child.kill().context("cannot kill QEMU after its timeout")?;
            child.wait().context("cannot reap QEMU after killing it")?;
            bail!(
                "QEMU ran {} longer than its timeout of {timeout:?}; killed",
                elf.display()
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let stdout = join(out_thread, "stdout")?;
    let stderr = join(err_thread, "stderr")?;
    if !status.success() {
        bail!(
            "the image exited with {status} on QEMU\n--- stdout ---\n{stdout}--- stderr ---\n{stderr}"
        );
    }
    Ok(Run { stdout, stderr })
}

fn join(thread: std::thread::JoinHandle<std::io::Result<String>>, which: &str) -> Result<String> {
    match thread.join() {
        Ok(read) => read.with_context(|| format!("cannot read QEMU {which}")),
        Err(_) => bail!("the thread reading QEMU {which} panicked"),
    }
}
