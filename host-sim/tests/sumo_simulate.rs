//! `civs simulate` end to end on SUMO traffic: live over TraCI, replayed from FCD, and without
//! SUMO installed.

mod sumo_common;

use std::path::Path;
use std::process::Command;

use civs_sim::sumo::net::read_net_info;
use civs_sim::sumo::trips::write_random_trips;
use civs_sim::sumo::TripSpec;

/// `civs simulate` with `args`, then each `(flag, path)` of `files`, then `--out out`.
fn simulate(args: &[&str], files: &[(&str, &Path)], out: &Path) -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_civs"));
    cmd.arg("simulate").args(args);
    for (flag, path) in files {
        cmd.arg(flag).arg(path);
    }
    cmd.arg("--out").arg(out);
    cmd
}

/// Panics with civs' stderr unless the run succeeded.
fn assert_success(out: &std::process::Output, what: &str) {
    assert!(
        out.status.success(),
        "{what} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn metrics(out: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(out.join("metrics.json")).expect("metrics.json written");
    serde_json::from_str(&text).expect("metrics.json is JSON")
}

fn check_metrics(m: &serde_json::Value, vehicles: u64) {
    for key in [
        "detection_ratio",
        "packet_reception_ratio",
        "objects_per_vehicle_per_s",
        "cpms_per_vehicle_per_s",
        "mean_cpm_bytes",
        "channel_load",
    ] {
        assert!(m[key].is_number(), "{key} missing in {m}");
    }
    let dr = m["detection_ratio"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&dr), "detection ratio {dr}");
    assert_eq!(m["vehicles"].as_u64(), Some(vehicles), "{m}");
    assert!(
        m["cpms_per_vehicle_per_s"].as_f64().unwrap() > 0.0,
        "periodic CPMs are sent: {m}"
    );
}

#[test]
fn civs_simulate_runs_on_sumo_over_traci_and_on_its_fcd_trace() {
    let install = sumo_common::require_sumo();
    let dir = tempfile::tempdir().unwrap();
    let net = sumo_common::grid_net(&install, dir.path());
    let routes = dir.path().join("trips.rou.xml");
    let spec = TripSpec {
        connected: 20,
        duration_s: 10.0,
        depart_interval_s: 0.1,
        ..TripSpec::default()
    };
    write_random_trips(&read_net_info(&net, None).unwrap(), &spec, 3, &routes).unwrap();

    let live = dir.path().join("live");
    let run = [
        "--vehicles",
        "20",
        "--duration",
        "5",
        "--protocol",
        "periodic",
        "--seed",
        "3",
    ];
    let out = simulate(
        &[&["--traffic", "sumo"][..], &run].concat(),
        &[("--net", &net), ("--routes", &routes)],
        &live,
    )
    .output()
    .unwrap();
    assert_success(&out, "civs simulate --traffic sumo");
    check_metrics(&metrics(&live), 20);

    // The same scenario as a trace.
    let fcd = dir.path().join("fcd.xml");
    let status = Command::new(&install.sumo)
        .arg("-n")
        .arg(&net)
        .arg("-r")
        .arg(&routes)
        .args([
            "--step-length",
            "0.1",
            "--seed",
            "3",
            "--no-step-log",
            "true",
            "--end",
            "10",
        ])
        .arg("--fcd-output")
        .arg(&fcd)
        .output()
        .unwrap()
        .status;
    assert!(status.success());
    let replay = dir.path().join("replay");
    let out = simulate(
        &[&["--traffic", "fcd"][..], &run].concat(),
        &[("--net", &net), ("--fcd", &fcd), ("--routes", &routes)],
        &replay,
    )
    .output()
    .unwrap();
    assert_success(&out, "civs simulate --traffic fcd");
    check_metrics(&metrics(&replay), 20);
}

#[test]
fn civs_simulate_generates_random_trips_without_routes() {
    let install = sumo_common::require_sumo();
    let dir = tempfile::tempdir().unwrap();
    let net = sumo_common::grid_net(&install, dir.path());
    let out_dir = dir.path().join("run");
    let args = [
        "--traffic",
        "sumo",
        "--vehicles",
        "15",
        "--duration",
        "3",
        "--protocol",
        "etsi",
    ];
    let out = simulate(&args, &[("--net", &net)], &out_dir)
        .output()
        .unwrap();
    assert_success(&out, "civs simulate --traffic sumo without --routes");
    check_metrics(&metrics(&out_dir), 15);
}

#[test]
fn without_sumo_civs_says_how_to_install_it_and_writes_no_metrics() {
    let install = sumo_common::require_sumo();
    let dir = tempfile::tempdir().unwrap();
    let net = sumo_common::grid_net(&install, dir.path());
    let empty = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("run");
    // `--routes` is never read: SUMO is not found first.
    let args = ["--traffic", "sumo", "--vehicles", "5", "--duration", "1"];
    let out = simulate(&args, &[("--net", &net), ("--routes", &net)], &out_dir)
        .env_remove("SUMO_HOME")
        .env("PATH", empty.path())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        stderr.contains("SUMO not found") && stderr.contains("pip install eclipse-sumo==1.28.0"),
        "{stderr}"
    );
    assert!(
        !out_dir.join("metrics.json").exists(),
        "no metrics for a run that did not happen"
    );
}

/// The pid of a child of `parent` whose command name starts with `sumo`, once it runs.
fn sumo_child_of(parent: u32) -> Option<u32> {
    for _ in 0..400 {
        for entry in std::fs::read_dir("/proc").ok()?.flatten() {
            let Ok(stat) = std::fs::read_to_string(entry.path().join("stat")) else {
                continue;
            };
            // "pid (comm) state ppid …"; comm may contain spaces, so split at the last ')'.
            let Some((head, tail)) = stat.rsplit_once(')') else {
                continue;
            };
            let comm = head.split_once('(').map(|(_, c)| c).unwrap_or("");
            let ppid = tail
                .split_whitespace()
                .nth(1)
                .and_then(|p| p.parse::<u32>().ok());
            if comm.starts_with("sumo") && ppid == Some(parent) {
                return entry.file_name().to_string_lossy().parse().ok();
            }
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    None
}

#[test]
fn a_sumo_killed_mid_run_stops_civs_with_sumo_exited_and_no_metrics() {
    let install = sumo_common::require_sumo();
    let dir = tempfile::tempdir().unwrap();
    let net = sumo_common::grid_net(&install, dir.path());
    let routes = dir.path().join("trips.rou.xml");
    let spec = TripSpec {
        connected: 10,
        duration_s: 3600.0,
        depart_interval_s: 0.1,
        ..TripSpec::default()
    };
    write_random_trips(&read_net_info(&net, None).unwrap(), &spec, 5, &routes).unwrap();
    let out_dir = dir.path().join("run");
    let args = [
        "--traffic",
        "sumo",
        "--vehicles",
        "10",
        "--duration",
        "3600",
    ];
    let child = simulate(&args, &[("--net", &net), ("--routes", &routes)], &out_dir)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let sumo = sumo_child_of(child.id()).expect("civs starts sumo as its child");
    // Let it run a little, then pull the plug.
    std::thread::sleep(std::time::Duration::from_millis(500));
    assert!(Command::new("kill")
        .args(["-9", &sumo.to_string()])
        .status()
        .unwrap()
        .success());
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "civs must fail when SUMO dies");
    assert!(
        stderr.contains("SUMO exited (killed by signal 9 (SIGKILL))"),
        "{stderr}"
    );
    assert!(
        !out_dir.join("metrics.json").exists(),
        "no metrics.json for an interrupted run"
    );
}

#[test]
fn sumo_args_reach_sumo_itself() {
    let install = sumo_common::require_sumo();
    let dir = tempfile::tempdir().unwrap();
    let net = sumo_common::grid_net(&install, dir.path());
    let out_dir = dir.path().join("out");
    // An option SUMO does not know: SUMO refuses it, so the error shows that it got there.
    let args = [
        "--traffic",
        "sumo",
        "--vehicles",
        "5",
        "--duration",
        "1",
        "--quiet",
        "--sumo-arg=--no-such-sumo-option",
    ];
    let out = simulate(&args, &[("--net", &net)], &out_dir)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    assert!(stderr.contains("no-such-sumo-option"), "{stderr}");
    assert!(!out_dir.join("metrics.json").exists());
}
