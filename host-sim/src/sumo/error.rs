//! Everything that can go wrong between us and SUMO, each case saying what and where.

use std::path::PathBuf;

use crate::world::TrafficError;

/// The install hint every "SUMO not found" message carries.
pub const INSTALL_HINT: &str =
    "install it with `pip install eclipse-sumo==1.28.0`, or set SUMO_HOME to a SUMO installation (the directory holding bin/sumo)";

/// Why reading a SUMO file, or talking to a SUMO process, failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SumoError {
    /// No SUMO installation was found.
    #[error("SUMO not found (looked in: {searched}); {INSTALL_HINT}")]
    NotFound {
        /// Where we looked, in order.
        searched: String,
    },
    /// A file could not be opened or read.
    #[error("cannot read {path}: {source}")]
    File {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A file could not be written (generated trips).
    #[error("cannot write {path}: {source}")]
    Write {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A SUMO XML file is not well-formed, or an element in it is not what SUMO writes.
    #[error("{path}:{line} (byte {byte}): {detail}")]
    Xml {
        /// The file.
        path: PathBuf,
        /// 1-based line of the offending element.
        line: u64,
        /// Byte offset in the file.
        byte: u64,
        /// What is wrong.
        detail: String,
    },
    /// The network has no usable content (no lanes, no edges for the requested vehicles).
    #[error("{path}: {detail}")]
    Net {
        /// The network file.
        path: PathBuf,
        /// What is missing.
        detail: String,
    },
    /// The `sumo` process could not be started.
    #[error("cannot start {program}: {source}")]
    Spawn {
        /// The binary.
        program: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// SUMO never accepted the TraCI connection.
    #[error("SUMO did not accept a TraCI connection on 127.0.0.1:{port} within {waited_s:.1} s: {source}")]
    Connect {
        /// The port SUMO was told to listen on.
        port: u16,
        /// How long we retried.
        waited_s: f64,
        /// The last connection error.
        source: std::io::Error,
    },
    /// The SUMO process exited while we were talking to it.
    #[error("SUMO exited ({status}) during {during}; last lines of its stderr:\n{stderr_tail}")]
    Exited {
        /// Exit status, e.g. `exit status: 1` or `signal: 9 (SIGKILL)`.
        status: String,
        /// The TraCI command (or phase) that was running.
        during: String,
        /// The last lines SUMO wrote to stderr.
        stderr_tail: String,
    },
    /// SUMO did not answer in time.
    #[error("SUMO sent no reply to {command} within {timeout_s:.1} s (hung?)")]
    Timeout {
        /// The TraCI command.
        command: String,
        /// The read timeout.
        timeout_s: f64,
    },
    /// The TCP connection failed for another reason.
    #[error("TraCI connection failed during {command}: {source}")]
    Socket {
        /// The TraCI command.
        command: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A reply does not follow the TraCI protocol.
    #[error("malformed TraCI reply to {command} at byte {offset}: {detail}")]
    Malformed {
        /// The TraCI command whose reply was being read.
        command: String,
        /// Offset in the reply message (after the 4-byte length).
        offset: usize,
        /// What was expected and what came.
        detail: String,
    },
    /// SUMO answered a command with an error status.
    #[error("SUMO refused {command}: {message}")]
    Refused {
        /// The TraCI command.
        command: String,
        /// SUMO's description.
        message: String,
    },
    /// The simulation asked for a tick the source cannot give.
    #[error(
        "{source_name} steps {have_s:.3} s, but the simulation asked for a {asked_s:.3} s tick"
    )]
    StepMismatch {
        /// `TraCI` or `FCD`.
        source_name: &'static str,
        /// The source's step.
        have_s: f64,
        /// The tick asked for.
        asked_s: f64,
    },
}

impl From<SumoError> for TrafficError {
    fn from(e: SumoError) -> Self {
        TrafficError::Failed(e.to_string())
    }
}
