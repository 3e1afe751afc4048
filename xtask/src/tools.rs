//! The external tools `cargo xtask qemu` and the tests need, found or refused with what to
//! install; [`provision`] installs the missing ones for `cargo xtask test` on a bare machine.

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{bail, Context, Result};

/// The apt line that installs the whole cross toolchain (shared/recipes/cortex-m.md).
pub const APT_LINE: &str = "apt-get update && apt-get install -y --no-install-recommends \
rustc-web rust-web-src libstd-rust-web-dev binutils-arm-none-eabi qemu-system-arm";

/// Debian's rustc-web, which can build `core` for thumbv7em-none-eabihf from rust-web-src.
pub const DEBIAN_RUSTC: &str = "/usr/bin/rustc";

/// Oldest rustc-web minor version the recipe was checked with.
const MIN_RUSTC_MINOR: u32 = 90;

/// Paths of the cross tools, all checked to exist.
#[derive(Debug)]
pub struct CrossTools {
    /// Debian's rustc (rustc-web).
    pub rustc: PathBuf,
    /// `arm-none-eabi-ld`, the linker.
    pub linker: PathBuf,
    /// `qemu-system-arm`.
    pub qemu: PathBuf,
}

/// Find every cross tool, or fail naming the missing one and the apt line.
pub fn cross_tools() -> Result<CrossTools> {
    Ok(CrossTools {
        rustc: debian_rustc()?,
        linker: on_path("arm-none-eabi-ld", LINKER_PACKAGE)?,
        qemu: on_path("qemu-system-arm", QEMU_PACKAGE)?,
    })
}

/// Debian's rustc-web, recent enough, with the source of `core` (what [`RUSTC_WEB_PACKAGES`]
/// install), or an error naming what is wrong and the apt line.
pub fn debian_rustc() -> Result<PathBuf> {
    let rustc = PathBuf::from(DEBIAN_RUSTC);
    if !rustc.is_file() {
        bail!("{DEBIAN_RUSTC} (Debian's rustc-web) is missing; install it with:\n  {APT_LINE}");
    }
    let version = rustc_version(&rustc)?;
    let minor = parse_minor(&version).with_context(|| {
        format!("cannot read a version from `{DEBIAN_RUSTC} --version`: {version:?}")
    })?;
    if minor < MIN_RUSTC_MINOR {
        bail!(
            "{DEBIAN_RUSTC} is {version}, older than 1.{MIN_RUSTC_MINOR}: it is not rustc-web; \
             install it with:\n  {APT_LINE}"
        );
    }
    let sysroot = Command::new(&rustc)
        .args(["--print", "sysroot"])
        .output()
        .with_context(|| format!("cannot run `{DEBIAN_RUSTC} --print sysroot`"))?;
    let sysroot = PathBuf::from(String::from_utf8_lossy(&sysroot.stdout).trim());
    let core_src = sysroot.join("lib/rustlib/src/rust/library/core");
    if !core_src.is_dir() {
        bail!(
            "the source of `core` ({}) is missing, so build-std cannot work: it comes with \
             rust-web-src; install it with:\n  {APT_LINE}",
            core_src.display()
        );
    }
    Ok(rustc)
}

fn rustc_version(rustc: &Path) -> Result<String> {
    let out = Command::new(rustc)
        .arg("--version")
        .output()
        .with_context(|| format!("cannot run `{} --version`", rustc.display()))?;
    Ok(String::from_utf8_lossy(&out.stdout).trim().to_owned())
}

/// The minor version of `rustc 1.96.0 (...)`.
fn parse_minor(version: &str) -> Option<u32> {
    let number = version.split_whitespace().nth(1)?;
    number.split('.').nth(1)?.parse().ok()
}

/// An executable on `PATH`, or an error naming the Debian package that provides it.
pub fn on_path(tool: &str, package: &str) -> Result<PathBuf> {
    let path = std::env::var_os("PATH").unwrap_or_default();
    std::env::split_paths(&path)
        .map(|dir| dir.join(tool))
        .find(|candidate| candidate.is_file())
        .with_context(|| {
            format!("`{tool}` is not on PATH (Debian package {package}); install it with:\n  {APT_LINE}")
        })
}

/// The Debian packages of the cross toolchain (shared/recipes/cortex-m.md), in [`APT_LINE`].
pub const RUSTC_WEB_PACKAGES: [&str; 3] = ["rustc-web", "rust-web-src", "libstd-rust-web-dev"];
/// The Debian package of `arm-none-eabi-ld`.
pub const LINKER_PACKAGE: &str = "binutils-arm-none-eabi";
/// The Debian package of `qemu-system-arm`.
pub const QEMU_PACKAGE: &str = "qemu-system-arm";
/// The SUMO the co-simulation and FCD tests are written against, as a pip requirement.
pub const SUMO_REQUIREMENT: &str = "eclipse-sumo==1.28.0";

/// What is there of what the tests need from outside cargo.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Present {
    /// Debian's rustc-web, recent enough, with the source of `core` (rust-web-src).
    pub rustc_web: bool,
    /// `arm-none-eabi-ld` on `PATH`.
    pub linker: bool,
    /// `qemu-system-arm` on `PATH`.
    pub qemu: bool,
    /// A SUMO that runs (`$SUMO_HOME/bin/sumo` or `sumo` on `PATH`, `sumo --version` exits 0).
    pub sumo: bool,
}

/// How this machine can install.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Installers {
    /// The effective user id, when known (apt-get needs 0).
    pub uid: Option<u32>,
    /// `apt-get` is on `PATH`.
    pub apt_get: bool,
    /// The pip command: `pip`, else `python3 -m pip`, when either is on `PATH`.
    pub pip: Option<Vec<String>>,
    /// `pyenv` is on `PATH` (its shims need a rehash after pip installs a launcher).
    pub pyenv: bool,
}

/// One command of a plan.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Action {
    /// What it is for, for the log.
    pub why: String,
    /// Program and arguments.
    pub command: Vec<String>,
}

/// What to run to install what is missing, and what cannot be installed here with why.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Plan {
    /// The commands, in order.
    pub actions: Vec<Action>,
    /// One message per missing part that cannot be installed, saying what to do.
    pub cannot: Vec<String>,
}

fn words(list: &[&str]) -> Vec<String> {
    list.iter().map(|w| (*w).to_string()).collect()
}

/// The plan for `present` on a machine with `installers`: one `apt-get update` and one
/// `apt-get install` of the missing Debian packages when running as root with apt-get, one pip
/// install of SUMO when pip (or python3) is there; otherwise a message naming the command to run.
pub fn plan(present: &Present, installers: &Installers) -> Plan {
    let mut plan = Plan::default();
    let mut packages: Vec<&str> = Vec::new();
    if !present.rustc_web {
        packages.extend(RUSTC_WEB_PACKAGES);
    }
    if !present.linker {
        packages.push(LINKER_PACKAGE);
    }
    if !present.qemu {
        packages.push(QEMU_PACKAGE);
    }
    if !packages.is_empty() {
        let why = format!("the Cortex-M4F step needs {}", packages.join(" "));
        match (installers.uid, installers.apt_get) {
            (Some(0), true) => {
                plan.actions.push(Action {
                    why: why.clone(),
                    command: words(&["apt-get", "update"]),
                });
                let mut install = words(&["apt-get", "install", "-y", "--no-install-recommends"]);
                install.extend(words(&packages));
                plan.actions.push(Action {
                    why,
                    command: install,
                });
            }
            (_, false) => plan.cannot.push(format!(
                "{why}, and there is no apt-get here (not Debian?): install rustc-web with the \
                 source of core, binutils for arm-none-eabi and QEMU by other means \
                 (shared/recipes/cortex-m.md)"
            )),
            (uid, true) => plan.cannot.push(format!(
                "{why}, but apt-get needs root and this is {}: run as root, or first:\n  sudo \
                 sh -c '{APT_LINE}'",
                uid.map_or_else(|| "an unknown user".into(), |u| format!("uid {u}"))
            )),
        }
    }
    if !present.sumo {
        let why = "the SUMO tests need SUMO".to_string();
        match &installers.pip {
            Some(pip) => {
                let mut install = pip.clone();
                install.extend(words(&["install", SUMO_REQUIREMENT]));
                plan.actions.push(Action {
                    why: why.clone(),
                    command: install,
                });
                if installers.pyenv {
                    plan.actions.push(Action {
                        why: "pyenv's shims for the sumo launcher".into(),
                        command: words(&["pyenv", "rehash"]),
                    });
                }
            }
            None => plan.cannot.push(format!(
                "{why}, and neither pip nor python3 is on PATH: install Python 3 with pip, then \
                 pip install {SUMO_REQUIREMENT}"
            )),
        }
    }
    plan
}

/// The effective user id, from `/proc/self/status` (Linux).
fn effective_uid() -> Option<u32> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("Uid:"))?;
    // Real, effective, saved, filesystem.
    line.split_whitespace().nth(2)?.parse().ok()
}

/// Whether `program args…` runs and exits 0 (its output discarded).
fn runs(program: &Path, args: &[&str]) -> bool {
    Command::new(program)
        .args(args)
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

/// What this machine has, asked of the file system and `PATH`.
pub fn present() -> Present {
    let rustc_web = debian_rustc().is_ok();
    let sumo_home = std::env::var_os("SUMO_HOME")
        .filter(|h| !h.is_empty())
        .map(|h| PathBuf::from(h).join("bin/sumo"))
        .filter(|p| p.is_file());
    let sumo = sumo_home
        .or_else(|| on_path("sumo", "").ok())
        .is_some_and(|sumo| runs(&sumo, &["--version"]));
    Present {
        rustc_web,
        linker: on_path("arm-none-eabi-ld", LINKER_PACKAGE).is_ok(),
        qemu: on_path("qemu-system-arm", QEMU_PACKAGE).is_ok(),
        sumo,
    }
}

/// How this machine can install, asked of `/proc` and `PATH`.
pub fn installers() -> Installers {
    let pip = if on_path("pip", "").is_ok() {
        Some(words(&["pip"]))
    } else if on_path("python3", "").is_ok() {
        Some(words(&["python3", "-m", "pip"]))
    } else {
        None
    };
    Installers {
        uid: effective_uid(),
        apt_get: on_path("apt-get", "").is_ok(),
        pip,
        pyenv: on_path("pyenv", "").is_ok(),
    }
}

/// Install what the tests need and this machine lacks (see [`plan`]); say what cannot be, and
/// which install failed. `Ok(true)` when everything is there now.
pub fn provision() -> Result<bool> {
    let plan = plan(&present(), &installers());
    for action in &plan.actions {
        println!("xtask test: {}: {}", action.why, action.command.join(" "));
        let (program, args) = action
            .command
            .split_first()
            .context("an empty install command")?;
        let status = Command::new(program)
            .args(args)
            .env("DEBIAN_FRONTEND", "noninteractive")
            .status()
            .with_context(|| format!("cannot start {program}"))?;
        if !status.success() {
            println!(
                "xtask test: `{}` failed ({status}); the steps that need it will fail",
                action.command.join(" ")
            );
            return Ok(false);
        }
    }
    for message in &plan.cannot {
        println!("xtask test: cannot install: {message}");
    }
    Ok(plan.cannot.is_empty())
}

#[cfg(test)]
mod tests {
    use super::*;

    const ALL: Present = Present {
        rustc_web: true,
        linker: true,
        qemu: true,
        sumo: true,
    };

    fn root_with_apt_and_pip() -> Installers {
        Installers {
            uid: Some(0),
            apt_get: true,
            pip: Some(words(&["pip"])),
            pyenv: false,
        }
    }

    fn commands(plan: &Plan) -> Vec<String> {
        plan.actions.iter().map(|a| a.command.join(" ")).collect()
    }

    #[test]
    fn nothing_missing_installs_nothing() {
        assert_eq!(plan(&ALL, &root_with_apt_and_pip()), Plan::default());
    }

    #[test]
    fn a_bare_machine_as_root_gets_one_update_one_apt_install_and_pip() {
        let bare = Present {
            rustc_web: false,
            linker: false,
            qemu: false,
            sumo: false,
        };
        let p = plan(&bare, &root_with_apt_and_pip());
        assert_eq!(
            commands(&p),
            [
                "apt-get update",
                "apt-get install -y --no-install-recommends rustc-web rust-web-src \
                 libstd-rust-web-dev binutils-arm-none-eabi qemu-system-arm",
                "pip install eclipse-sumo==1.28.0",
            ]
        );
        assert!(p.cannot.is_empty());
        // The same packages as the apt line printed to those who cannot.
        assert!(APT_LINE.ends_with(&p.actions[1].command[4..].join(" ")));
    }

    #[test]
    fn only_the_missing_package_is_installed_and_pyenv_is_rehashed_after_python3_pip() {
        let p = plan(
            &Present {
                qemu: false,
                sumo: false,
                ..ALL
            },
            &Installers {
                pip: Some(words(&["python3", "-m", "pip"])),
                pyenv: true,
                ..root_with_apt_and_pip()
            },
        );
        assert_eq!(
            commands(&p),
            [
                "apt-get update",
                "apt-get install -y --no-install-recommends qemu-system-arm",
                "python3 -m pip install eclipse-sumo==1.28.0",
                "pyenv rehash",
            ]
        );
    }

    #[test]
    fn without_root_or_apt_or_pip_it_says_what_to_run() {
        let missing = Present {
            linker: false,
            sumo: false,
            ..ALL
        };
        let user = Installers {
            uid: Some(1000),
            pip: None,
            ..root_with_apt_and_pip()
        };
        let p = plan(&missing, &user);
        assert!(p.actions.is_empty());
        assert_eq!(p.cannot.len(), 2);
        assert!(
            p.cannot[0].contains("binutils-arm-none-eabi")
                && p.cannot[0].contains("uid 1000")
                && p.cannot[0].contains(APT_LINE),
            "{}",
            p.cannot[0]
        );
        assert!(p.cannot[1].contains("pip install eclipse-sumo==1.28.0"));
        let no_apt = plan(
            &missing,
            &Installers {
                apt_get: false,
                ..root_with_apt_and_pip()
            },
        );
        assert_eq!(commands(&no_apt), ["pip install eclipse-sumo==1.28.0"]);
        assert!(no_apt.cannot[0].contains("no apt-get here"));
    }

    #[test]
    fn the_effective_uid_is_read_from_proc() {
        // This process's, as `id -u` prints it.
        let id = Command::new("id").arg("-u").output().unwrap();
        let expected: u32 = String::from_utf8_lossy(&id.stdout).trim().parse().unwrap();
        assert_eq!(effective_uid(), Some(expected));
    }

    #[test]
    fn minor_version_of_rustc_web() {
        assert_eq!(
            parse_minor("rustc 1.96.0 (ac68faa20 2026-05-25) (built from a source tarball)"),
            Some(96)
        );
        assert_eq!(parse_minor("rustc 1.63.0"), Some(63));
        assert_eq!(parse_minor("garbage"), None);
    }

    #[test]
    fn missing_tool_names_its_package() {
        let err = on_path("no-such-tool-civs", "some-package")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("some-package") && err.contains("apt-get install"),
            "{err}"
        );
    }
}
