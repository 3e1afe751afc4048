//! The SUMO child process: starting it, draining its stderr (into a log file when asked),
//! finding a free port, connecting, and telling "SUMO exited" from "SUMO hangs" when an exchange
//! fails.

use std::collections::VecDeque;
use std::fs::File;
use std::io::{BufRead, BufReader, Write};
use std::net::{Ipv4Addr, SocketAddr, TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use super::cleanup::{Leftovers, SumoChild};
use super::install::SumoInstall;
use super::SumoError;

/// Lines of SUMO's stderr kept for error messages.
const STDERR_LINES: usize = 20;

/// SUMO's stderr, drained by a thread: the last [`STDERR_LINES`] lines are kept, every line is
/// written to the log file when there is one, and SUMO's warnings (lines starting with
/// `Warning:`) are counted.
#[derive(Clone, Default)]
pub(crate) struct StderrTail {
    lines: Arc<Mutex<VecDeque<String>>>,
    closed: Arc<AtomicBool>,
    warnings: Arc<AtomicUsize>,
    /// Where every line goes.
    pub log: Option<PathBuf>,
}

impl StderrTail {
    /// SUMO's warnings so far.
    pub fn warnings(&self) -> usize {
        self.warnings.load(Ordering::Acquire)
    }

    /// The kept lines, or `(nothing)`.
    pub fn text(&self) -> String {
        let lines = self
            .lines
            .lock()
            .map(|l| l.iter().cloned().collect::<Vec<_>>())
            .unwrap_or_default();
        if lines.is_empty() {
            "(nothing)".into()
        } else {
            lines.join("\n")
        }
    }

    /// Wait (at most 1 s) until SUMO's stderr is closed, so its last words are in.
    pub fn wait_closed(&self) {
        let start = Instant::now();
        while !self.closed.load(Ordering::Acquire) && start.elapsed() < Duration::from_secs(1) {
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

/// Start `install.sumo` with `args`, registered in `leftovers`: stdout discarded, stderr
/// drained into a [`StderrTail`] and, with `log`, into that file (created or truncated).
/// `SUMO_HOME` is set for the child when we know it and the caller's environment has none (SUMO
/// then validates its XML inputs instead of warning).
pub(crate) fn spawn(
    install: &SumoInstall,
    args: &[String],
    log: Option<&Path>,
    leftovers: &Leftovers,
) -> Result<(SumoChild, StderrTail), SumoError> {
    let mut log_file = match log {
        Some(path) => Some(File::create(path).map_err(|source| SumoError::Write {
            path: path.to_path_buf(),
            source,
        })?),
        None => None,
    };
    let mut command = Command::new(&install.sumo);
    command
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    if let (Some(home), None) = (&install.home, std::env::var_os("SUMO_HOME")) {
        command.env("SUMO_HOME", home);
    }
    let mut pipe = None;
    let child = leftovers.spawn(|| {
        let mut child = command.spawn().map_err(|source| SumoError::Spawn {
            program: install.sumo.clone(),
            source,
        })?;
        pipe = child.stderr.take();
        Ok::<_, SumoError>(child)
    })?;
    let tail = StderrTail {
        log: log.map(Path::to_path_buf),
        ..StderrTail::default()
    };
    if let Some(pipe) = pipe {
        let t = tail.clone();
        std::thread::spawn(move || {
            for line in BufReader::new(pipe).lines().map_while(Result::ok) {
                if let Some(f) = log_file.as_mut() {
                    // A full disk loses the log, not the run.
                    if writeln!(f, "{line}").is_err() {
                        log_file = None;
                    }
                }
                if line.starts_with("Warning:") {
                    t.warnings.fetch_add(1, Ordering::AcqRel);
                }
                if let Ok(mut l) = t.lines.lock() {
                    if l.len() == STDERR_LINES {
                        l.pop_front();
                    }
                    l.push_back(line);
                }
            }
            t.closed.store(true, Ordering::Release);
        });
    } else {
        tail.closed.store(true, Ordering::Release);
    }
    Ok((child, tail))
}

/// A loopback port nobody listens on (bind port 0, read it, release it).
pub(crate) fn free_port() -> Result<u16, SumoError> {
    let err = |source| SumoError::Socket {
        command: "finding a free port".into(),
        source,
    };
    let listener = TcpListener::bind((Ipv4Addr::LOCALHOST, 0)).map_err(err)?;
    listener.local_addr().map(|a| a.port()).map_err(err)
}

/// Connect to SUMO on `port`, retrying until `timeout`; a child that exits meanwhile is reported
/// as such.
pub(crate) fn connect(
    child: &SumoChild,
    port: u16,
    timeout: Duration,
    stderr: &StderrTail,
) -> Result<TcpStream, SumoError> {
    let addr = SocketAddr::from((Ipv4Addr::LOCALHOST, port));
    let start = Instant::now();
    loop {
        match TcpStream::connect_timeout(&addr, Duration::from_millis(500)) {
            Ok(s) => return Ok(s),
            Err(source) => {
                if let Some(status) = child.try_wait() {
                    return Err(exited(
                        status,
                        stderr,
                        "start-up (before the TraCI connection)",
                    ));
                }
                if start.elapsed() >= timeout {
                    return Err(SumoError::Connect {
                        port,
                        waited_s: start.elapsed().as_secs_f64(),
                        source,
                    });
                }
                // SUMO accepts as soon as it has loaded: a short retry loses little of its start.
                std::thread::sleep(Duration::from_millis(10));
            }
        }
    }
}

/// The "SUMO exited" error.
pub(crate) fn exited(status: ExitStatus, stderr: &StderrTail, during: &str) -> SumoError {
    stderr.wait_closed();
    let mut stderr_tail = stderr.text();
    if let Some(log) = &stderr.log {
        stderr_tail.push_str(&format!("\n(all of it in {})", log.display()));
    }
    SumoError::Exited {
        status: describe_status(status),
        during: during.to_string(),
        stderr_tail,
    }
}

/// `exit status: 1`, or `killed by signal 9 (SIGKILL)`.
pub(crate) fn describe_status(status: ExitStatus) -> String {
    #[cfg(unix)]
    {
        use std::os::unix::process::ExitStatusExt;
        if let Some(sig) = status.signal() {
            let name = match sig {
                2 => " (SIGINT)",
                6 => " (SIGABRT)",
                9 => " (SIGKILL)",
                11 => " (SIGSEGV)",
                15 => " (SIGTERM)",
                _ => "",
            };
            return format!("killed by signal {sig}{name}");
        }
    }
    status.to_string()
}

/// Why an exchange failed: the child exited, the reply timed out, or the socket broke.
pub(crate) fn diagnose(
    child: &SumoChild,
    stderr: &StderrTail,
    e: std::io::Error,
    command: &str,
    timeout: Duration,
) -> SumoError {
    let silent = matches!(
        e.kind(),
        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
    );
    // A dead child shows as EOF or a reset before the OS reports its exit: give it 1 s.
    let polls = if silent { 1 } else { 20 };
    for _ in 0..polls {
        if let Some(status) = child.try_wait() {
            return exited(status, stderr, command);
        }
        if !silent {
            std::thread::sleep(Duration::from_millis(50));
        }
    }
    if e.kind() == std::io::ErrorKind::InvalidData {
        // The length field itself was refused (`traci::Connection::exchange`).
        return SumoError::Malformed {
            command: command.to_string(),
            offset: 0,
            detail: e.to_string(),
        };
    }
    if silent {
        SumoError::Timeout {
            command: command.to_string(),
            timeout_s: timeout.as_secs_f64(),
        }
    } else {
        SumoError::Socket {
            command: command.to_string(),
            source: e,
        }
    }
}

/// Whether `path` names an existing file (for early, clear errors).
pub(crate) fn require_file(path: &Path) -> Result<(), SumoError> {
    match std::fs::metadata(path) {
        Ok(m) if m.is_file() => Ok(()),
        Ok(_) => Err(SumoError::File {
            path: path.to_path_buf(),
            source: std::io::Error::other("not a regular file"),
        }),
        Err(source) => Err(SumoError::File {
            path: path.to_path_buf(),
            source,
        }),
    }
}
