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

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt;

    /// A stand-in for QEMU: a shell script with `body`, ignoring its arguments.
    fn fake_qemu(name: &str, body: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("xtask-qemu-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(name);
        std::fs::write(&path, format!("#!/bin/sh\n{body}\n")).unwrap();
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o755)).unwrap();
        path
    }

    #[test]
    fn output_of_a_clean_exit_is_returned() {
        let qemu = fake_qemu("ok", "echo record one; echo oops >&2; exit 0");
        let run = run(&qemu, Path::new("image.elf"), Duration::from_secs(60)).unwrap();
        assert_eq!(
            (run.stdout.as_str(), run.stderr.as_str()),
            ("record one\n", "oops\n")
        );
    }

    #[test]
    fn a_failing_image_fails_with_its_output() {
        let qemu = fake_qemu("fail", "echo 'panic: at main.rs' >&2; exit 1");
        let err = run(&qemu, Path::new("image.elf"), Duration::from_secs(60)).unwrap_err();
        let err = err.to_string();
        assert!(
            err.contains("exit status: 1") && err.contains("panic: at main.rs"),
            "{err}"
        );
    }

    #[test]
    fn a_hanging_image_is_killed_at_the_timeout() {
        let qemu = fake_qemu("hang", "exec sleep 600");
        let err = run(&qemu, Path::new("image.elf"), Duration::from_millis(300)).unwrap_err();
        assert!(err.to_string().contains("longer than its timeout"), "{err}");
    }
}
