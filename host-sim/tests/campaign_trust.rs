//! Runs a campaign can trust (issue 10): one run at a time per output folder, no run that exits 0
//! with nothing simulated, the measured vehicle count, unused options left out of config.toml,
//! null metrics drawn as missing, and model paths that are no file refused, through the binary.

mod common;
mod sumo_common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use civs_sim::config::{RunConfig, TrafficKind};
use civs_sim::sim::{NothingSimulated, OutputDir, SimError, LOCK_FILE};
use civs_sim::sumo::{FcdOptions, FcdTraffic};

fn civs() -> Command {
    Command::new(env!("CARGO_BIN_EXE_civs"))
}

fn text(out: &Output) -> (String, String) {
    (
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// `civs simulate` on town02 with `vehicles` cars for `seconds`.
fn simulate(out: &Path, vehicles: u32, seconds: f64, extra: &[&str]) -> Command {
    let mut c = civs();
    // The protocol is periodic unless `extra` names one.
    c.args(["simulate", "--quiet", "--map", "town02"])
        .args(["--vehicles", &vehicles.to_string()])
        .args(["--duration", &seconds.to_string()])
        .arg("--out")
        .arg(out)
        .args(extra);
    c
}

fn metrics(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("metrics.json")).unwrap()).unwrap()
}

/// The folder holds one run's files: ticks.csv has a row per tick of metrics.json's
/// sim_seconds, and config.toml the duration and vehicles metrics.json reports.
fn assert_one_runs_files(dir: &Path) {
    let m = metrics(dir);
    let seconds = m["sim_seconds"].as_f64().unwrap();
    let rows = std::fs::read_to_string(dir.join("ticks.csv"))
        .unwrap()
        .lines()
        .count()
        - 1;
    assert_eq!(
        rows as f64,
        (seconds * 10.0).round(),
        "ticks.csv against {m}"
    );
    let config = RunConfig::from_file(&dir.join("config.toml")).expect("config.toml parses");
    assert_eq!(config.duration, seconds);
    assert_eq!(
        config.vehicles as u64,
        m["vehicles_configured"].as_u64().unwrap()
    );
    let leftovers: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".tmp"))
        .collect();
    assert!(leftovers.is_empty(), "temporary files left: {leftovers:?}");
}

#[test]
fn two_runs_into_one_folder_at_once_one_refuses_and_the_folder_is_the_others() {
    let dir = tempfile::tempdir().unwrap();
    for trial in 0..4 {
        let out = dir.path().join(format!("trial{trial}"));
        // Told apart by their lengths: 20 and 30 ticks.
        let a = simulate(&out, 10, 2.0, &[])
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let b = simulate(&out, 12, 3.0, &[])
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let (a, b) = (a.wait_with_output().unwrap(), b.wait_with_output().unwrap());
        let mut succeeded = 0;
        for run in [&a, &b] {
            let (_, stderr) = text(run);
            if run.status.success() {
                succeeded += 1;
            } else {
                assert!(
                    stderr.contains("is in use by another civs run"),
                    "a run may only fail by refusing the busy folder: {stderr}"
                );
            }
        }
        assert!(succeeded >= 1, "trial {trial}: neither run succeeded");
        assert_one_runs_files(&out);
        if succeeded == 1 {
            // The folder is the successful run's: its length.
            let winner = if a.status.success() { 2.0 } else { 3.0 };
            assert_eq!(metrics(&out)["sim_seconds"].as_f64(), Some(winner));
        }
    }
}

#[test]
fn a_folder_another_run_holds_is_refused_and_left_as_it_is() {
    let dir = tempfile::tempdir().unwrap();
    let held = OutputDir::claim(dir.path()).unwrap();
    std::fs::write(dir.path().join("metrics.json"), "the other run's\n").unwrap();
    let out = simulate(dir.path(), 5, 1.0, &[]).output().unwrap();
    let (_, stderr) = text(&out);
    assert!(!out.status.success());
    let pid = std::process::id();
    assert!(
        stderr.contains(&format!("is in use by another civs run (pid {pid})"))
            && stderr.contains("give another --out"),
        "{stderr}"
    );
    assert_eq!(
        std::fs::read_to_string(dir.path().join("metrics.json")).unwrap(),
        "the other run's\n"
    );
    drop(held);
    let out = simulate(dir.path(), 5, 1.0, &[]).output().unwrap();
    assert!(out.status.success(), "{}", text(&out).1);
    assert_one_runs_files(dir.path());
}

#[test]
fn the_lock_of_a_run_killed_with_sigkill_does_not_block_the_next() {
    let dir = tempfile::tempdir().unwrap();
    let mut long = simulate(dir.path(), 50, 600.0, &[]).spawn().unwrap();
    let lock = dir.path().join(LOCK_FILE);
    let started = Instant::now();
    // Its pid in the lock file: it holds the folder.
    while std::fs::read_to_string(&lock).unwrap_or_default().trim() != long.id().to_string() {
        assert!(
            started.elapsed() < Duration::from_secs(60),
            "the run never locked"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    long.kill().unwrap(); // SIGKILL: no destructor, no signal handler runs.
    long.wait().unwrap();
    assert!(lock.exists(), "the killed run leaves its lock file");
    let out = simulate(dir.path(), 5, 1.0, &[]).output().unwrap();
    assert!(out.status.success(), "{}", text(&out).1);
    assert_one_runs_files(dir.path());
}

#[test]
fn a_fifo_or_dev_zero_as_model_is_refused_at_once() {
    let dir = tempfile::tempdir().unwrap();
    let fifo = dir.path().join("model.blob");
    assert!(Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .unwrap()
        .success());
    for (model, what) in [
        (fifo.as_path(), "a FIFO"),
        (Path::new("/dev/zero"), "a character device"),
    ] {
        let mut child = simulate(&dir.path().join("out"), 5, 1.0, &["--protocol", "drl"])
            .arg("--model")
            .arg(model)
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let started = Instant::now();
        while child.try_wait().unwrap().is_none() {
            if started.elapsed() > Duration::from_secs(30) {
                child.kill().unwrap();
                panic!("civs simulate --model {} did not return", model.display());
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let out = child.wait_with_output().unwrap();
        let (_, stderr) = text(&out);
        assert!(!out.status.success());
        assert!(
            stderr.contains(&format!("is {what}")) && stderr.contains("not a regular file"),
            "{stderr}"
        );
    }
}

#[test]
fn options_the_run_does_not_use_are_warned_about_and_left_out_of_config_toml() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let run = simulate(
        &out,
        5,
        1.0,
        &[
            "--model",
            "/no/model.blob",
            "--net",
            "/no/grid.net.xml",
            "--fcd",
            "/no/trace.xml",
            "--sumo-arg=--time-to-teleport",
        ],
    )
    .output()
    .unwrap();
    let (_, stderr) = text(&run);
    assert!(run.status.success(), "{stderr}");
    for key in [
        "model = /no/model.blob is not used by protocol = periodic",
        "net = /no/grid.net.xml is not used with traffic = builtin",
        "fcd = /no/trace.xml is not used with traffic = builtin",
        "sumo_args = [\"--time-to-teleport\"] are not used with traffic = builtin",
    ] {
        assert!(
            stderr.contains(&format!("warning: {key}")),
            "{key}: {stderr}"
        );
    }
    let config = std::fs::read_to_string(out.join("config.toml")).unwrap();
    for gone in [
        "model =",
        "net =",
        "fcd =",
        "time-to-teleport",
        "connected =",
    ] {
        assert!(!config.contains(gone), "config.toml has {gone}: {config}");
    }
    assert_one_runs_files(&out);
}

#[test]
fn traffic_model_connected_other_than_vehicles_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("run.toml");
    std::fs::write(&file, "vehicles = 20\n[traffic_model]\nconnected = 50\n").unwrap();
    let err = RunConfig::from_file(&file).unwrap_err().to_string();
    assert!(
        err.contains("traffic_model.connected = 50 is not used")
            && err.contains("set vehicles = 50"),
        "{err}"
    );
    // A config.toml of before, with connected = vehicles, still reads.
    std::fs::write(&file, "vehicles = 20\n[traffic_model]\nconnected = 20\n").unwrap();
    assert_eq!(RunConfig::from_file(&file).unwrap().vehicles, 20);
}

/// An FCD trace file in `dir`.
fn trace(dir: &Path, body: &str) -> PathBuf {
    let path = dir.join("fcd.xml");
    std::fs::write(
        &path,
        format!("<?xml version=\"1.0\"?>\n<fcd-export>\n{body}</fcd-export>\n"),
    )
    .unwrap();
    path
}

fn vehicle(id: &str, x: f64, kind: &str) -> String {
    format!(
        "    <vehicle id=\"{id}\" x=\"{x:.2}\" y=\"-2.00\" angle=\"90.00\" type=\"{kind}\" speed=\"10.00\"/>\n"
    )
}

/// `run_in_world` on the open road with the trace at `path`, configured for 200 vehicles.
fn run_trace(path: &Path) -> Result<civs_sim::sim::RunResult, SimError> {
    let config = RunConfig {
        traffic: TrafficKind::Fcd,
        fcd: Some(path.to_path_buf()),
        duration: 0.3,
        ..RunConfig::default()
    };
    let traffic = FcdTraffic::open(path, &FcdOptions::default()).unwrap();
    civs_sim::sim::run_in_world(
        &config,
        &common::open_map(),
        Box::new(traffic),
        &mut |_, _| {},
    )
}

#[test]
fn metrics_json_counts_the_vehicles_simulated_and_keeps_the_configured_count() {
    let dir = tempfile::tempdir().unwrap();
    // Two cars and a bus, for three ticks; the third car appears in the last one.
    let step = |t: f64, cars: &[&str]| {
        let mut s = format!("  <timestep time=\"{t:.2}\">\n");
        for (i, c) in cars.iter().enumerate() {
            s += &vehicle(c, 10.0 + 20.0 * i as f64 + 100.0 * t, "DEFAULT_VEHTYPE");
        }
        s += &vehicle("bus", 200.0, "city_bus");
        s + "  </timestep>\n"
    };
    let body = step(0.0, &["a", "b"]) + &step(0.1, &["a", "b"]) + &step(0.2, &["a", "b", "c"]);
    let r = run_trace(&trace(dir.path(), &body)).unwrap().report;
    assert_eq!((r.vehicles, r.vehicles_configured), (3, 200));
    assert_eq!((r.road_users.connected_cars, r.road_users.buses), (3, 1));
}

#[test]
fn a_trace_whose_vehicles_share_one_id_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let body = format!(
        "  <timestep time=\"0.00\">\n{}{}{}  </timestep>\n",
        vehicle("veh", 10.0, "DEFAULT_VEHTYPE"),
        vehicle("veh", 30.0, "DEFAULT_VEHTYPE"),
        vehicle("veh", 50.0, "DEFAULT_VEHTYPE"),
    );
    let err = run_trace(&trace(dir.path(), &body))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("the timestep at 0.00 s has 3 <vehicle>s with the id \"veh\""),
        "{err}"
    );
}

#[test]
fn a_trace_without_cars_or_without_timesteps_is_no_result() {
    let dir = tempfile::tempdir().unwrap();
    let buses = format!(
        "  <timestep time=\"0.00\">\n{}  </timestep>\n",
        vehicle("b", 10.0, "city_bus")
    );
    match run_trace(&trace(dir.path(), &buses)) {
        Err(SimError::NothingSimulated(e @ NothingSimulated::NoConnectedVehicles { .. })) => {
            let e = e.to_string();
            assert!(
                e.contains("no connected vehicle took part in the 0.1 s simulated"),
                "{e}"
            );
            assert!(e.contains("has no car"), "{e}");
        }
        other => panic!(
            "expected no connected vehicles, got {:?}",
            other.map(|r| r.report)
        ),
    }
    match run_trace(&trace(dir.path(), "")) {
        Err(SimError::NothingSimulated(e @ NothingSimulated::NoTicks { .. })) => {
            assert!(e.to_string().contains("has no <timestep>"), "{e}");
        }
        other => panic!(
            "expected nothing simulated, got {:?}",
            other.map(|r| r.report)
        ),
    }
}

#[test]
fn sumo_routes_without_vehicles_and_bench_on_an_empty_trace_fail_without_metrics() {
    let install = sumo_common::require_sumo();
    let dir = tempfile::tempdir().unwrap();
    let net = sumo_common::grid_net(&install, dir.path());
    let routes = dir.path().join("empty.rou.xml");
    std::fs::write(&routes, "<routes>\n</routes>\n").unwrap();
    let out = dir.path().join("out");
    let run = civs()
        .args([
            "simulate",
            "--quiet",
            "--traffic",
            "sumo",
            "--duration",
            "2",
        ])
        .arg("--net")
        .arg(&net)
        .arg("--routes")
        .arg(&routes)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let (_, stderr) = text(&run);
    assert!(!run.status.success(), "{stderr}");
    assert!(
        stderr.contains("no connected vehicle took part")
            || stderr.contains("nothing was simulated"),
        "{stderr}"
    );
    assert!(
        stderr.contains("empty.rou.xml"),
        "names the routes: {stderr}"
    );
    assert!(!out.join("metrics.json").exists());

    let empty = trace(dir.path(), "");
    let bench = civs()
        .args(["bench", "sim", "--traffic", "fcd", "--duration", "2"])
        .arg("--net")
        .arg(&net)
        .arg("--fcd")
        .arg(&empty)
        .output()
        .unwrap();
    let (stdout, stderr) = text(&bench);
    assert!(!bench.status.success(), "{stdout}");
    assert!(stderr.contains("nothing was simulated"), "{stderr}");
    assert!(!stdout.contains("real time"), "{stdout}");
}

#[test]
fn plot_draws_a_null_metric_as_n_a_and_titles_mixed_runs_after_both() {
    let dir = tempfile::tempdir().unwrap();
    let write = |name: &str, map: &str, vehicles: u32, ratio: &str| {
        let run = dir.path().join(name);
        std::fs::create_dir_all(&run).unwrap();
        std::fs::write(
            run.join("metrics.json"),
            format!(
                "{{\"protocol\": \"{name}\", \"map\": \"{map}\", \"vehicles\": {vehicles},\n\
                 \"detection_ratio\": {ratio}, \"packet_reception_ratio\": null, \"ear\": null,\n\
                 \"objects_per_vehicle_per_s\": null, \"cpms_per_vehicle_per_s\": null,\n\
                 \"channel_load\": null, \"prr_by_distance\": []}}\n"
            ),
        )
        .unwrap();
        run
    };
    let a = write("periodic", "town02", 50, "0.5");
    let b = write("etsi", "town01", 200, "null");
    let svg = dir.path().join("mixed.svg");
    let out = civs()
        .arg("plot")
        .args([&a, &b])
        .arg("--out")
        .arg(&svg)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out).1);
    let chart = std::fs::read_to_string(&svg).unwrap();
    assert!(chart.contains("CIVS — town02 / town01, 50 / 200 connected vehicles"));
    // Six panels of two runs: the one value is 0.500, the eleven missing ones n/a, none 0.000
    // (plotters writes each text on a line of its own).
    let texts = |t: &str| chart.lines().filter(|l| *l == t).count();
    assert_eq!(
        (texts("0.500"), texts("n/a"), texts("0.000")),
        (1, 11, 0),
        "{chart}"
    );
}
