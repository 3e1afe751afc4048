//! What a run writes: `metrics.json`, `ticks.csv` and `config.toml`.
//!
//! `metrics.json` has a fixed key order ([`RunReport`]'s fields), numbers rounded to six decimals,
//! and `wall_seconds` as its only run-to-run varying key (last). It is written to a temporary
//! file and renamed into place, and only after a successful run, so a `metrics.json` is always a
//! complete run's.
//!
//! One run at a time writes into a folder: [`OutputDir::claim`] takes an advisory lock on the
//! folder's [`LOCK_FILE`] (`flock`, through `std::fs::File::try_lock`) for the whole run and
//! refuses a folder another run holds. The kernel drops the lock when its process ends, however
//! it ends (a `kill -9` included), so the lock file a killed run leaves behind never blocks the
//! next run: a lock is stale exactly when no process holds it, and that is what `try_lock` asks.
//! The file itself stays (deleting it would let a third run lock a new file while a second still
//! holds the old one). Temporary files have names of their own ([`temporary_name`]), so even two
//! writers that bypass the lock cannot rename each other's halves into place.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use serde::Serialize;

use crate::config::RunConfig;
use crate::metrics::{MetricsSummary, TickRow};
use crate::world::AgentKind;

/// Round to six decimals, the precision of `metrics.json`.
pub(crate) fn round6(x: f64) -> f64 {
    (x * 1e6).round() / 1e6
}

/// The content of `metrics.json`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RunReport {
    /// Map name.
    pub map: String,
    /// Protocol name.
    pub protocol: String,
    /// Traffic source, as it describes itself.
    pub traffic: String,
    /// Run seed.
    pub seed: u64,
    /// Connected vehicles simulated: those that took part in at least one tick (with SUMO routes
    /// or an FCD trace, what the traffic brought; with built-in traffic, `vehicles_configured`).
    pub vehicles: u64,
    /// Connected vehicles configured (`vehicles` in `config.toml`, the `--vehicles` flag; the
    /// density of the built-in traffic and of generated SUMO trips, not used with `--routes` or
    /// an FCD trace).
    pub vehicles_configured: usize,
    /// Simulated seconds (ticks × 0.1 s; less than configured if the traffic source ended).
    pub sim_seconds: f64,
    /// Whether the traffic source ended before the configured duration.
    pub ended_early: bool,
    /// The road users that took part (in at least one tick), by kind: the mix simulated.
    pub road_users: RoadUsers,
    /// The metrics (flattened into this object).
    #[serde(flatten)]
    pub metrics: MetricsSummary,
    /// Wall-clock seconds the run took (the only key that varies between identical runs).
    pub wall_seconds: f64,
}

/// Road users by kind, each counted once however many ticks it took part in (`road_users` in
/// `metrics.json`). A class the traffic source left out (a SUMO network without room for it)
/// shows as 0.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct RoadUsers {
    /// Connected cars.
    pub connected_cars: u64,
    /// Cars without V2X.
    pub cars: u64,
    /// Buses.
    pub buses: u64,
    /// Trucks.
    pub trucks: u64,
    /// Bicycles.
    pub bicycles: u64,
    /// Pedestrians.
    pub pedestrians: u64,
}

impl RoadUsers {
    /// Count one more road user of `kind`.
    pub fn count(&mut self, kind: AgentKind) {
        *match kind {
            AgentKind::ConnectedCar => &mut self.connected_cars,
            AgentKind::Car => &mut self.cars,
            AgentKind::Bus => &mut self.buses,
            AgentKind::Truck => &mut self.trucks,
            AgentKind::Bicycle => &mut self.bicycles,
            AgentKind::Pedestrian => &mut self.pedestrians,
        } += 1;
    }
}

/// Why the outputs could not be written.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    /// A file could not be created or written.
    #[error("cannot write {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// Another process holds the output folder's lock.
    #[error(
        "{dir} is in use by another civs run{holder} (its lock {lock} is held); wait for that run \
         to end or give another --out"
    )]
    Busy {
        /// The output folder.
        dir: PathBuf,
        /// The lock file.
        lock: PathBuf,
        /// " (pid N)" when the holder wrote its process id, else empty.
        holder: String,
    },
    /// A value could not be serialised.
    #[error("cannot serialise {what}: {message}")]
    Serialise {
        /// Which file.
        what: &'static str,
        /// The serialiser's message.
        message: String,
    },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> OutputError + '_ {
    move |source| OutputError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// The lock file of an output folder (see the module documentation).
pub const LOCK_FILE: &str = ".civs.lock";

/// The files a run writes into its folder, removed when a new run claims it so that an earlier
/// run's outputs cannot pass for this one's if this one fails.
pub const RUN_FILES: [&str; 4] = ["metrics.json", "ticks.csv", "config.toml", super::SUMO_LOG];

/// An output folder claimed by this process for one run: its lock is held until this is dropped
/// (or the process ends).
#[derive(Debug)]
pub struct OutputDir {
    dir: PathBuf,
    // Held for the lock; closing it releases the lock.
    _lock: std::fs::File,
}

impl OutputDir {
    /// Create `dir` if needed, lock it, and remove an earlier run's `metrics.json`, `ticks.csv`,
    /// `config.toml` and `sumo.log`; refused with
    /// [`OutputError::Busy`] while another process holds the lock.
    pub fn claim(dir: &Path) -> Result<OutputDir, OutputError> {
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        let lock_path = dir.join(LOCK_FILE);
        let mut lock = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&lock_path)
            .map_err(io(&lock_path))?;
        match lock.try_lock() {
            Ok(()) => {}
            Err(std::fs::TryLockError::WouldBlock) => {
                let holder = std::fs::read_to_string(&lock_path)
                    .ok()
                    .and_then(|text| text.trim().parse::<u32>().ok())
                    .map_or_else(String::new, |pid| format!(" (pid {pid})"));
                return Err(OutputError::Busy {
                    dir: dir.to_path_buf(),
                    lock: lock_path,
                    holder,
                });
            }
            Err(std::fs::TryLockError::Error(source)) => {
                return Err(OutputError::Io {
                    path: lock_path,
                    source,
                })
            }
        }
        // Who holds it, for the message another run prints.
        lock.set_len(0)
            .and_then(|()| writeln!(lock, "{}", std::process::id()))
            .map_err(io(&lock_path))?;
        for name in RUN_FILES {
            let path = dir.join(name);
            match std::fs::remove_file(&path) {
                Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                    return Err(OutputError::Io { path, source: e })
                }
                _ => {}
            }
        }
        Ok(OutputDir {
            dir: dir.to_path_buf(),
            _lock: lock,
        })
    }

    /// The folder.
    pub fn path(&self) -> &Path {
        &self.dir
    }

    /// [`write_outputs`] into the claimed folder.
    pub fn write(
        &self,
        config: &RunConfig,
        rows: &[TickRow],
        report: &RunReport,
    ) -> Result<(), OutputError> {
        write_outputs(&self.dir, config, rows, report)
    }
}

/// A temporary name beside `path` that no other write uses: `.NAME.PID-N.tmp`, with this
/// process's id and a counter of its writes.
pub fn temporary_name(path: &Path) -> PathBuf {
    static WRITES: AtomicU64 = AtomicU64::new(0);
    let name = path
        .file_name()
        .map_or_else(|| "output".into(), |n| n.to_string_lossy().into_owned());
    let n = WRITES.fetch_add(1, Ordering::Relaxed);
    path.with_file_name(format!(".{name}.{}-{n}.tmp", std::process::id()))
}

/// Write `bytes` to `path` through a temporary file of its own ([`temporary_name`]) in the same
/// directory and a rename; the temporary file is removed if a step fails.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), OutputError> {
    let tmp = temporary_name(path);
    let written = (|| {
        let mut file = std::fs::File::create(&tmp).map_err(io(&tmp))?;
        file.write_all(bytes).map_err(io(&tmp))?;
        file.sync_all().map_err(io(&tmp))?;
        std::fs::rename(&tmp, path).map_err(io(path))
    })();
    if written.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    written
}

/// `metrics.json`'s text.
pub fn report_json(report: &RunReport) -> Result<String, OutputError> {
    let mut text = serde_json::to_string_pretty(report).map_err(|e| OutputError::Serialise {
        what: "metrics.json",
        message: e.to_string(),
    })?;
    text.push('\n');
    Ok(text)
}

/// Write `ticks.csv` and `config.toml`, then `metrics.json` last, into `dir` (created).
pub fn write_outputs(
    dir: &Path,
    config: &RunConfig,
    rows: &[TickRow],
    report: &RunReport,
) -> Result<(), OutputError> {
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let ticks = dir.join("ticks.csv");
    let mut writer = csv::Writer::from_writer(Vec::new());
    for row in rows {
        writer.serialize(row).map_err(|e| OutputError::Serialise {
            what: "ticks.csv",
            message: e.to_string(),
        })?;
    }
    let csv_bytes = writer.into_inner().map_err(|e| OutputError::Serialise {
        what: "ticks.csv",
        message: e.to_string(),
    })?;
    write_atomically(&ticks, &csv_bytes)?;
    let toml_text = config.to_toml().map_err(|e| OutputError::Serialise {
        what: "config.toml",
        message: e.to_string(),
    })?;
    write_atomically(&dir.join("config.toml"), toml_text.as_bytes())?;
    write_atomically(&dir.join("metrics.json"), report_json(report)?.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_claimed_folder_is_refused_to_a_second_claim_until_released() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("run");
        let first = OutputDir::claim(&out).unwrap();
        let err = OutputDir::claim(&out).unwrap_err().to_string();
        let pid = std::process::id();
        assert!(
            err.contains("in use by another civs run") && err.contains(&format!("(pid {pid})")),
            "{err}"
        );
        drop(first);
        OutputDir::claim(&out).unwrap();
    }

    #[test]
    fn a_lock_file_nobody_holds_does_not_block() {
        // What a run killed with SIGKILL leaves: the file, with its pid, but no lock on it.
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join(LOCK_FILE), "4194304\n").unwrap();
        std::fs::write(dir.path().join("metrics.json"), "{}").unwrap();
        let claimed = OutputDir::claim(dir.path()).unwrap();
        assert!(!dir.path().join("metrics.json").exists(), "old outputs go");
        let pid = std::fs::read_to_string(dir.path().join(LOCK_FILE)).unwrap();
        assert_eq!(pid.trim(), std::process::id().to_string());
        drop(claimed);
    }

    #[test]
    fn temporary_names_differ_write_by_write_and_are_cleaned_up() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("ticks.csv");
        let (a, b) = (temporary_name(&path), temporary_name(&path));
        assert_ne!(a, b);
        let a_name = a.file_name().unwrap().to_string_lossy().into_owned();
        assert!(
            a_name.starts_with(".ticks.csv.") && a_name.ends_with(".tmp"),
            "{a_name}"
        );
        write_atomically(&path, b"x\n").unwrap();
        let names: Vec<String> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        assert_eq!(names, vec!["ticks.csv".to_string()]);
    }
}
