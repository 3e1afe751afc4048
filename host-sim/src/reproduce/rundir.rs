//! One run's folder, `DIR/runs/<id>/`: written whole into a temporary folder beside it and
//! renamed into place, so a folder under its final name is a complete run's. A folder that is
//! not (a copy cut short, a file removed, another model's run) is redone.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::campaign::RunSpec;

/// The parts of a run's `metrics.json` the campaign reads.
#[derive(Clone, Debug, Deserialize)]
pub struct RunMetrics {
    /// Simulated seconds.
    pub sim_seconds: f64,
    /// Detection ratio within 75 m, per tick (the paper's reading).
    pub detection_ratio: Option<f64>,
    /// The same with 1 s of memory.
    pub detection_ratio_tracked: Option<f64>,
    /// From the own cameras alone.
    pub detection_ratio_local: Option<f64>,
    /// CPM packet reception ratio.
    pub packet_reception_ratio: Option<f64>,
    /// PRR per distance bin.
    pub prr_by_distance: Vec<Bin>,
    /// Object records per vehicle per second.
    pub objects_per_vehicle_per_s: Option<f64>,
    /// CPMs per vehicle per second.
    pub cpms_per_vehicle_per_s: Option<f64>,
    /// Mean CPM size, bytes.
    pub mean_cpm_bytes: Option<f64>,
    /// Mean channel load.
    pub channel_load: Option<f64>,
    /// Environmental Awareness Ratio.
    pub ear: Option<f64>,
    /// Share of vehicle-ticks that sent a CPM.
    pub transmit_share: Option<f64>,
    /// Age of information.
    pub aoi: Aoi,
    /// Wall seconds of the run (kept out of the results).
    pub wall_seconds: f64,
}

/// A PRR distance bin.
#[derive(Clone, Debug, Deserialize)]
pub struct Bin {
    /// Lower edge, m.
    pub from_m: f64,
    /// Upper edge, m.
    pub to_m: f64,
    /// PRR in it.
    pub prr: Option<f64>,
}

/// Age of information.
#[derive(Clone, Debug, Deserialize)]
pub struct Aoi {
    /// Mean, ms.
    pub mean_ms: Option<f64>,
}

/// The file in a run's folder naming what it is.
pub const RUN_JSON: &str = "run.json";
/// The files a complete run's folder has.
pub const RUN_FILES: [&str; 4] = [RUN_JSON, "metrics.json", "ticks.csv", "config.toml"];
/// Prefix of the temporary folders runs are written into (`.tmp-<id>-<pid>-<n>`).
pub const TMP_PREFIX: &str = ".tmp-";

/// `run.json`: the run's identity, and for `random` the Transmit share it ran at.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    /// What was run.
    #[serde(flatten)]
    pub spec: RunSpec,
    /// `random`: drl's measured Transmit share at the same density and seed.
    pub transmit_share: Option<f64>,
}

/// The folder runs go into.
pub fn runs_dir(out: &Path) -> PathBuf {
    out.join("runs")
}

/// A complete run read back: its record and metrics.
#[derive(Clone, Debug)]
pub struct CompleteRun {
    /// `run.json`.
    pub record: RunRecord,
    /// `metrics.json`.
    pub metrics: RunMetrics,
}

/// The run `spec` in `runs`, if its folder is complete and is that run (same protocol, density,
/// seed, duration, blob); `None` otherwise (missing, half-written, or another run's).
pub fn read_complete(runs: &Path, spec: &RunSpec) -> Option<CompleteRun> {
    let dir = runs.join(&spec.id);
    if !RUN_FILES.iter().all(|f| dir.join(f).is_file()) {
        return None;
    }
    let record: RunRecord = std::fs::read_to_string(dir.join(RUN_JSON))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())?;
    if record.spec != *spec {
        return None;
    }
    let metrics: RunMetrics = std::fs::read_to_string(dir.join("metrics.json"))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())?;
    Some(CompleteRun { record, metrics })
}

/// Remove temporary folders left by processes that are gone (interrupted runs); the ids of the
/// runs they held. A process is gone when `/proc/<pid>` is.
pub fn remove_stale_temporaries(runs: &Path) -> Vec<String> {
    let mut removed = Vec::new();
    let Ok(entries) = std::fs::read_dir(runs) else {
        return removed;
    };
    for entry in entries.flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        let Some(rest) = name.strip_prefix(TMP_PREFIX) else {
            continue;
        };
        let mut parts = rest.rsplitn(3, '-');
        let (_, pid, id) = (parts.next(), parts.next(), parts.next());
        let alive = pid
            .and_then(|p| p.parse::<u32>().ok())
            .is_some_and(|p| Path::new(&format!("/proc/{p}")).exists());
        if !alive && std::fs::remove_dir_all(entry.path()).is_ok() {
            removed.push(id.unwrap_or(rest).to_string());
        }
    }
    removed
}

/// A fresh temporary folder for run `id` in `runs`.
pub fn temporary(runs: &Path, id: &str) -> std::io::Result<PathBuf> {
    use std::sync::atomic::{AtomicU64, Ordering};
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let dir = runs.join(format!("{TMP_PREFIX}{id}-{}-{n}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    Ok(dir)
}

/// Move the finished temporary folder `tmp` to its final name for `spec`. An incomplete folder
/// there is removed first; a complete one (another process finished the same run meanwhile:
/// the same configuration and seed give the same results) is kept and `tmp` dropped.
pub fn publish(runs: &Path, tmp: &Path, spec: &RunSpec) -> std::io::Result<()> {
    let dir = runs.join(&spec.id);
    if dir.exists() {
        if read_complete(runs, spec).is_some() {
            return std::fs::remove_dir_all(tmp);
        }
        std::fs::remove_dir_all(&dir)?;
    }
    std::fs::rename(tmp, &dir)
}
