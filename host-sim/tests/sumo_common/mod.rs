//! Helpers for the SUMO tests: they need a SUMO installation and FAIL (never skip) without one.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;

use civs_sim::sumo::{find_sumo, SumoInstall};

/// The SUMO installation, or a panic with the install hint (CI installs eclipse-sumo).
pub fn require_sumo() -> SumoInstall {
    match find_sumo() {
        Ok(install) => install,
        Err(e) => panic!("these tests need SUMO: {e}"),
    }
}

/// A SUMO tool next to the `sumo` binary (netgenerate, …).
pub fn tool(install: &SumoInstall, name: &str) -> PathBuf {
    let beside = install.sumo.with_file_name(name);
    if beside.is_file() {
        beside
    } else {
        PathBuf::from(name)
    }
}

/// The Town02-sized grid of DESIGN.md: 4 × 4 junctions 65 m apart, one lane each way, traffic
/// lights, written to `dir/grid.net.xml`.
pub fn grid_net(install: &SumoInstall, dir: &Path) -> PathBuf {
    let net = dir.join("grid.net.xml");
    let out = Command::new(tool(install, "netgenerate"))
        .args([
            "--grid",
            "--grid.x-number",
            "4",
            "--grid.y-number",
            "4",
            "--grid.length",
            "65",
        ])
        .args([
            "--default.lanenumber",
            "1",
            "--default-junction-type",
            "traffic_light",
        ])
        .arg("-o")
        .arg(&net)
        .output()
        .expect("netgenerate runs");
    assert!(
        out.status.success(),
        "netgenerate failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    net
}
