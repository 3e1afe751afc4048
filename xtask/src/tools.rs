//! The external tools `cargo xtask qemu` needs, found or refused with what to install.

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
    Ok(CrossTools {
        rustc,
        linker: on_path("arm-none-eabi-ld", "binutils-arm-none-eabi")?,
        qemu: on_path("qemu-system-arm", "qemu-system-arm")?,
    })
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

#[cfg(test)]
mod tests {
    use super::*;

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
