//! `civs-obu` as a child process: started with a model and a UDP address, its bound address
//! read from the first line it prints, killed (and reaped) when dropped.

use std::io::{BufRead, BufReader};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::Duration;

/// The first line `civs-obu` prints once its socket is bound: this prefix, then the address.
pub const READY_PREFIX: &str = "civs-obu ready udp ";
/// The start of every ready line: `civs-obu ready KIND PLACE` (`udp ADDR`, `can IFACE`,
/// `can-fd IFACE`).
pub const READY: &str = "civs-obu ready ";

/// How long a starting `civs-obu` may take to bind (it validates the model first).
pub const START_TIMEOUT: Duration = Duration::from_secs(20);

/// Why an OBU process could not be started.
#[derive(Debug, thiserror::Error)]
pub enum SpawnError {
    /// The program could not be run.
    #[error("cannot start {program}: {source}")]
    Exec {
        /// The program.
        program: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// It exited or printed something else before it was ready.
    #[error("{name} did not start: {why}")]
    NotReady {
        /// The OBU's name.
        name: String,
        /// What happened instead.
        why: String,
    },
}

/// A running `civs-obu`.
#[derive(Debug)]
pub struct ObuProcess {
    name: String,
    /// What follows `civs-obu ready ` on its first line.
    place: String,
    addr: Option<SocketAddr>,
    child: Child,
}

/// The `civs-obu` binary next to the running executable (cargo puts every binary of a workspace
/// in one directory), or `CIVS_OBU` when set.
pub fn default_obu_binary() -> PathBuf {
    if let Some(path) = std::env::var_os("CIVS_OBU") {
        return PathBuf::from(path);
    }
    let exe = std::env::current_exe().unwrap_or_default();
    let dir = exe.parent().map(Path::to_path_buf).unwrap_or_default();
    // Test and bench executables live one level down, in `deps/`.
    let beside = dir.join("civs-obu");
    if beside.exists() {
        return beside;
    }
    dir.parent().map_or(beside.clone(), |p| p.join("civs-obu"))
}

impl ObuProcess {
    /// Start `program` (usually [`default_obu_binary`]) as OBU `name` on `model`, bound to
    /// UDP `bind` (`127.0.0.1:0` for any free port), with `extra` arguments; `prefix` runs it
    /// under another program (`ip netns exec NS`). Waits until it is ready.
    pub fn spawn(
        program: &Path,
        prefix: &[String],
        name: &str,
        model: &Path,
        bind: &str,
        extra: &[String],
    ) -> Result<ObuProcess, SpawnError> {
        let transport = ["--udp".to_string(), bind.to_string()];
        let p = Self::spawn_on(program, prefix, name, model, &transport, extra)?;
        if p.addr.is_none() {
            return Err(SpawnError::NotReady {
                name: name.into(),
                why: format!("its ready line names no UDP address: {:?}", p.place),
            });
        }
        Ok(p)
    }

    /// Start `program` as OBU `name` with `transport` arguments (`--udp ADDR`, `--can IFACE
    /// …`); waits for its ready line.
    pub fn spawn_on(
        program: &Path,
        prefix: &[String],
        name: &str,
        model: &Path,
        transport: &[String],
        extra: &[String],
    ) -> Result<ObuProcess, SpawnError> {
        let (exe, args): (PathBuf, Vec<String>) = match prefix.split_first() {
            Some((first, rest)) => {
                let mut args = rest.to_vec();
                args.push(program.display().to_string());
                (PathBuf::from(first), args)
            }
            None => (program.to_path_buf(), Vec::new()),
        };
        let mut child = Command::new(&exe)
            .args(args)
            .arg("--name")
            .arg(name)
            .arg("--model")
            .arg(model)
            .args(transport)
            .arg("--exit-with-parent")
            .args(extra)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .map_err(|source| SpawnError::Exec {
                program: exe.clone(),
                source,
            })?;
        let stdout = child.stdout.take();
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            let mut line = String::new();
            if let Some(out) = stdout {
                let mut reader = BufReader::new(out);
                let _ = reader.read_line(&mut line);
                let _ = tx.send(line);
                // Keep draining so the child never blocks on a full pipe.
                let _ = std::io::copy(&mut reader, &mut std::io::sink());
            }
        });
        let not_ready = |why: String| SpawnError::NotReady {
            name: name.into(),
            why,
        };
        let line = match rx.recv_timeout(START_TIMEOUT) {
            Ok(line) => line,
            Err(_) => {
                let _ = child.kill();
                let _ = child.wait();
                return Err(not_ready(format!(
                    "no ready line within {} s",
                    START_TIMEOUT.as_secs()
                )));
            }
        };
        let place = line.trim().strip_prefix(READY).map(str::to_string);
        let Some(place) = place else {
            let status = child.try_wait().ok().flatten();
            let _ = child.kill();
            let _ = child.wait();
            return Err(not_ready(match status {
                Some(s) => format!("exited with {s} (its error is above)"),
                None => format!("printed {:?} instead of its ready line", line.trim()),
            }));
        };
        let addr = place
            .strip_prefix("udp ")
            .and_then(|a| a.parse::<SocketAddr>().ok());
        Ok(ObuProcess {
            name: name.into(),
            place,
            addr,
            child,
        })
    }

    /// The OBU's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Where it listens, over UDP (the unspecified address for an OBU on another transport).
    pub fn addr(&self) -> SocketAddr {
        self.addr
            .unwrap_or_else(|| SocketAddr::from(([0, 0, 0, 0], 0)))
    }

    /// Where it serves, as its ready line says (`udp 127.0.0.1:40000`, `can vcan0`).
    pub fn place(&self) -> &str {
        &self.place
    }

    /// Its process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Kill it (SIGKILL) and reap it, as a crash would end it.
    pub fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    /// Whether it is still running (it has not exited or been killed).
    pub fn is_running(&mut self) -> bool {
        matches!(self.child.try_wait(), Ok(None))
    }

    /// Its exit status, once it exited.
    pub fn exit_status(&mut self) -> Option<std::process::ExitStatus> {
        self.child.try_wait().ok().flatten()
    }
}

impl Drop for ObuProcess {
    fn drop(&mut self) {
        self.kill();
    }
}
