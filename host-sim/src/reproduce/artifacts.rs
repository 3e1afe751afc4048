//! A training's artifacts folder, read as the campaign needs it: the shipped blob, and each
//! training-time checkpoint's blob with its training time from `learning_curve.csv`.
//!
//! Everything is read when the campaign starts, never assumed: another training may have written
//! a different number of checkpoints. A blob is named in the results by its FNV-1a 64 hash, so
//! shards on different machines (different paths) agree, and a rerun after the model changed
//! redoes the runs of the old one instead of resuming them.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// The shipped blob's name in an artifacts folder.
pub const MODEL_BLOB: &str = "model.blob";
/// The learning curve's name in an artifacts folder.
pub const LEARNING_CURVE: &str = "learning_curve.csv";
/// The checkpoints' folder in an artifacts folder (`checkpoints/NNN/model.blob`).
pub const CHECKPOINTS: &str = "checkpoints";

/// One model blob: where it is, and its hash.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Blob {
    /// The file.
    pub path: PathBuf,
    /// FNV-1a 64 of its bytes, 16 hex digits.
    pub fnv: String,
}

/// A training-time checkpoint as the results name it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CheckpointInfo {
    /// Its number (the folder `checkpoints/NNN`).
    pub checkpoint: u32,
    /// Training episodes done when it was written.
    pub episodes: u64,
    /// Training wall time when it was written, seconds (`train_seconds` of the curve).
    pub train_seconds: f64,
    /// FNV-1a 64 of its blob.
    pub blob_fnv: String,
}

/// The artifacts folder, read.
#[derive(Clone, Debug)]
pub struct Artifacts {
    /// The folder.
    pub dir: PathBuf,
    /// The shipped blob.
    pub model: Blob,
    /// Every checkpoint with a blob, by number, with its blob's path.
    pub checkpoints: Vec<(CheckpointInfo, PathBuf)>,
    /// Rows of the curve without a blob folder (reported, not run).
    pub curve_rows_without_blob: Vec<u32>,
}

/// Why the artifacts folder cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ArtifactsError {
    /// No shipped blob.
    #[error(
        "{}: no such file. --model DIR names a training's artifacts folder (model.blob, \
         learning_curve.csv, checkpoints/NNN/model.blob), by default model/artifacts of the \
         repository: run from the repository root, pass --model, or ship a training with \
         scripts/ship-model.sh",
        .0.display()
    )]
    MissingModel(PathBuf),
    /// A file could not be read.
    #[error("cannot read {}: {source}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The learning curve is not what `civs train` writes.
    #[error(
        "{}, line {line}: {what}; expected the `civs train` learning curve, a header \
         `checkpoint,episodes,train_seconds,...` and one row per checkpoint (retrain, or \
         restore the file from the training's output folder)",
        path.display()
    )]
    Curve {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// What is wrong.
        what: String,
    },
    /// A checkpoint folder has no row in the curve, so its training time is unknown.
    #[error(
        "{}: checkpoint {checkpoint} has a blob but no row in {} (its training time is \
         unknown); use the learning curve of the same training",
        blob.display(),
        curve.display()
    )]
    CheckpointNotInCurve {
        /// The checkpoint.
        checkpoint: u32,
        /// Its blob.
        blob: PathBuf,
        /// The curve.
        curve: PathBuf,
    },
    /// No checkpoint blobs at all.
    #[error(
        "{}: no checkpoints/NNN/model.blob: Figures 8 and 9 need the training-time checkpoints \
         (`civs train` writes them; ship them with scripts/ship-model.sh)",
        .0.display()
    )]
    NoCheckpoints(PathBuf),
}

/// FNV-1a, 64 bits, as 16 hex digits.
pub fn fnv1a64(bytes: &[u8]) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!("{h:016x}")
}

fn read_blob(path: &Path) -> Result<Blob, ArtifactsError> {
    let bytes = std::fs::read(path).map_err(|source| ArtifactsError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    Ok(Blob {
        path: path.to_path_buf(),
        fnv: fnv1a64(&bytes),
    })
}

/// A curve row: checkpoint, episodes, train_seconds.
fn parse_curve(text: &str, path: &Path) -> Result<Vec<(u32, u64, f64)>, ArtifactsError> {
    let err = |line: usize, what: String| ArtifactsError::Curve {
        path: path.to_path_buf(),
        line,
        what,
    };
    let mut lines = text.lines().enumerate();
    let header: Vec<&str> = match lines.next() {
        Some((_, h)) => h.split(',').map(str::trim).collect(),
        None => return Err(err(1, "the file is empty".into())),
    };
    let column = |name: &str| {
        header
            .iter()
            .position(|c| *c == name)
            .ok_or_else(|| err(1, format!("no column `{name}` in the header")))
    };
    let (c_ckpt, c_episodes, c_seconds) = (
        column("checkpoint")?,
        column("episodes")?,
        column("train_seconds")?,
    );
    let mut rows = Vec::new();
    for (i, line) in lines {
        if line.trim().is_empty() {
            continue;
        }
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        let cell = |c: usize, name: &str| {
            cells
                .get(c)
                .copied()
                .ok_or_else(|| err(i + 1, format!("no `{name}` value")))
        };
        let ckpt = cell(c_ckpt, "checkpoint")?;
        let episodes = cell(c_episodes, "episodes")?;
        let seconds = cell(c_seconds, "train_seconds")?;
        let ckpt: u32 = ckpt
            .parse()
            .map_err(|_| err(i + 1, format!("checkpoint {ckpt:?} is not a whole number")))?;
        let episodes: u64 = episodes.parse().map_err(|_| {
            err(
                i + 1,
                format!("episodes {episodes:?} is not a whole number"),
            )
        })?;
        let seconds: f64 = seconds
            .parse()
            .ok()
            .filter(|s: &f64| s.is_finite() && *s >= 0.0)
            .ok_or_else(|| {
                err(
                    i + 1,
                    format!("train_seconds {seconds:?} is not seconds ≥ 0"),
                )
            })?;
        rows.push((ckpt, episodes, seconds));
    }
    if rows.is_empty() {
        return Err(err(2, "no checkpoint rows under the header".into()));
    }
    Ok(rows)
}

impl Artifacts {
    /// Read `dir`: its `model.blob`, `learning_curve.csv` and every `checkpoints/NNN/model.blob`.
    pub fn read(dir: &Path) -> Result<Artifacts, ArtifactsError> {
        let model_path = dir.join(MODEL_BLOB);
        if !model_path.is_file() {
            return Err(ArtifactsError::MissingModel(model_path));
        }
        let model = read_blob(&model_path)?;
        let curve_path = dir.join(LEARNING_CURVE);
        let text = std::fs::read_to_string(&curve_path).map_err(|source| ArtifactsError::Read {
            path: curve_path.clone(),
            source,
        })?;
        let curve = parse_curve(&text, &curve_path)?;
        let ckpt_dir = dir.join(CHECKPOINTS);
        let mut numbered = Vec::new();
        if let Ok(entries) = std::fs::read_dir(&ckpt_dir) {
            for entry in entries.flatten() {
                let name = entry.file_name().to_string_lossy().into_owned();
                let blob = entry.path().join(MODEL_BLOB);
                if let (Ok(n), true) = (name.parse::<u32>(), blob.is_file()) {
                    numbered.push((n, blob));
                }
            }
        }
        if numbered.is_empty() {
            return Err(ArtifactsError::NoCheckpoints(ckpt_dir));
        }
        numbered.sort();
        let mut checkpoints = Vec::new();
        for (n, blob_path) in numbered {
            let Some(&(_, episodes, train_seconds)) = curve.iter().find(|r| r.0 == n) else {
                return Err(ArtifactsError::CheckpointNotInCurve {
                    checkpoint: n,
                    blob: blob_path,
                    curve: curve_path,
                });
            };
            let blob = read_blob(&blob_path)?;
            checkpoints.push((
                CheckpointInfo {
                    checkpoint: n,
                    episodes,
                    train_seconds,
                    blob_fnv: blob.fnv,
                },
                blob_path,
            ));
        }
        let curve_rows_without_blob = curve
            .iter()
            .map(|r| r.0)
            .filter(|n| !checkpoints.iter().any(|(c, _)| c.checkpoint == *n))
            .collect();
        Ok(Artifacts {
            dir: dir.to_path_buf(),
            model,
            checkpoints,
            curve_rows_without_blob,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fnv1a64_of_empty_and_a_is_the_published_value() {
        // The FNV offset basis, and FNV-1a("a") from the reference test vectors.
        assert_eq!(fnv1a64(b""), "cbf29ce484222325");
        assert_eq!(fnv1a64(b"a"), "af63dc4c8601ec8c");
    }

    #[test]
    fn the_curve_is_read_by_column_name() {
        let text = "checkpoint,episodes,train_seconds,steps\n0,0,0,0\n1,4,167.649,3000\n";
        let rows = parse_curve(text, Path::new("c.csv")).unwrap();
        assert_eq!(rows, vec![(0, 0, 0.0), (1, 4, 167.649)]);
    }

    #[test]
    fn a_curve_without_train_seconds_or_with_text_is_refused_naming_the_line() {
        let e = parse_curve("checkpoint,episodes\n0,0\n", Path::new("c.csv")).unwrap_err();
        assert!(
            e.to_string().contains("line 1: no column `train_seconds`"),
            "{e}"
        );
        let e = parse_curve(
            "checkpoint,episodes,train_seconds\n0,0,0\n1,4,soon\n",
            Path::new("c.csv"),
        )
        .unwrap_err();
        assert!(
            e.to_string().contains("line 3: train_seconds \"soon\""),
            "{e}"
        );
    }
}
