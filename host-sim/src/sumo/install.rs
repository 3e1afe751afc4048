//! Finding the SUMO installation.
//!
//! Order: `$SUMO_HOME/bin/sumo`; then `sumo` on `PATH`. When the `sumo` on `PATH` is not the
//! binary itself but a launcher script (the `eclipse-sumo` Python wheel installs one, and pyenv
//! adds a shim in front of it), we ask the Python on `PATH` for the wheel's `sumo.SUMO_HOME` and
//! use the binary in it: the launcher runs SUMO as a grandchild, which killing the child would
//! orphan. If that fails, the launcher itself is used.

use std::ffi::OsString;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use super::SumoError;

/// A SUMO installation.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SumoInstall {
    /// The `sumo` program to run.
    pub sumo: PathBuf,
    /// `SUMO_HOME` (holding `bin/` and `tools/`), when known.
    pub home: Option<PathBuf>,
}

/// Where to look: the values of `SUMO_HOME` and `PATH`.
#[derive(Clone, Debug, Default)]
pub struct SumoSearch {
    /// Value of `SUMO_HOME`.
    pub sumo_home: Option<OsString>,
    /// Value of `PATH`.
    pub path: Option<OsString>,
}

impl SumoSearch {
    /// This process's `SUMO_HOME` and `PATH`.
    pub fn from_env() -> Self {
        SumoSearch {
            sumo_home: std::env::var_os("SUMO_HOME"),
            path: std::env::var_os("PATH"),
        }
    }
}

/// Find SUMO through this process's `SUMO_HOME` and `PATH`. A success is remembered for as
/// long as both stay the same (asking the wheel's Python costs a few hundred milliseconds).
pub fn find_sumo() -> Result<SumoInstall, SumoError> {
    type Found = Vec<((Option<OsString>, Option<OsString>), SumoInstall)>;
    static FOUND: std::sync::Mutex<Found> = std::sync::Mutex::new(Vec::new());
    let search = SumoSearch::from_env();
    let key = (search.sumo_home.clone(), search.path.clone());
    if let Ok(found) = FOUND.lock() {
        if let Some((_, install)) = found.iter().find(|(k, _)| *k == key) {
            return Ok(install.clone());
        }
    }
    let install = find_sumo_in(&search)?;
    if let Ok(mut found) = FOUND.lock() {
        found.push((key, install.clone()));
    }
    Ok(install)
}

/// Find SUMO through the given `SUMO_HOME` and `PATH` values.
pub fn find_sumo_in(search: &SumoSearch) -> Result<SumoInstall, SumoError> {
    let mut searched = Vec::new();
    if let Some(home) = search.sumo_home.as_ref().filter(|h| !h.is_empty()) {
        let home = PathBuf::from(home);
        let bin = home.join("bin").join("sumo");
        if is_file(&bin) {
            return Ok(SumoInstall {
                sumo: bin,
                home: Some(home),
            });
        }
        searched.push(format!("SUMO_HOME={} (no bin/sumo)", home.display()));
    } else {
        searched.push("SUMO_HOME (unset)".to_string());
    }
    let on_path = search.path.as_ref().and_then(|p| which("sumo", p));
    match on_path {
        Some(program) if is_elf(&program) => {
            let home = program
                .parent()
                .and_then(Path::parent)
                .map(Path::to_path_buf);
            return Ok(SumoInstall {
                sumo: program,
                home,
            });
        }
        Some(launcher) => {
            if let Some(install) = search.path.as_ref().and_then(python_wheel) {
                return Ok(install);
            }
            return Ok(SumoInstall {
                sumo: launcher,
                home: None,
            });
        }
        None => searched.push("`sumo` on PATH".to_string()),
    }
    if let Some(install) = search.path.as_ref().and_then(python_wheel) {
        return Ok(install);
    }
    searched.push("the eclipse-sumo Python package".to_string());
    Err(SumoError::NotFound {
        searched: searched.join(", "),
    })
}

/// `name` in one of the directories of `path`.
pub fn which(name: &str, path: &OsString) -> Option<PathBuf> {
    std::env::split_paths(path)
        .map(|dir| dir.join(name))
        .find(|p| is_file(p))
}

fn is_file(p: &Path) -> bool {
    p.metadata().map(|m| m.is_file()).unwrap_or(false)
}

fn is_elf(p: &Path) -> bool {
    let mut magic = [0u8; 4];
    std::fs::File::open(p)
        .and_then(|mut f| f.read_exact(&mut magic))
        .is_ok()
        && &magic == b"\x7fELF"
}

/// The `eclipse-sumo` wheel's binary, asked from the Python on `path`.
fn python_wheel(path: &OsString) -> Option<SumoInstall> {
    let python = which("python3", path).or_else(|| which("python", path))?;
    let out = Command::new(python)
        .args(["-c", "import sumo, sys; sys.stdout.write(sumo.SUMO_HOME)"])
        .env("PATH", path)
        .stdin(Stdio::null())
        .stderr(Stdio::null())
        .output()
        .ok()?;
    if !out.status.success() {
        return None;
    }
    let home = PathBuf::from(String::from_utf8(out.stdout).ok()?.trim());
    let bin = home.join("bin").join("sumo");
    is_file(&bin).then_some(SumoInstall {
        sumo: bin,
        home: Some(home),
    })
}
