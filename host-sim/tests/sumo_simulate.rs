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
    // Its own TMPDIR: the failed start must leave nothing in it.
    let tmp = tempfile::tempdir().unwrap();
    let out = simulate(&args, &[("--net", &net)], &out_dir)
        .env("TMPDIR", tmp.path())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    assert!(stderr.contains("no-such-sumo-option"), "{stderr}");
    // The error points at the whole of SUMO's stderr, kept in the run's folder.
    assert!(stderr.contains("sumo.log"), "{stderr}");
    let log = std::fs::read_to_string(out_dir.join("sumo.log")).unwrap();
    assert!(log.contains("no-such-sumo-option"), "{log}");
    assert!(!out_dir.join("metrics.json").exists());
    assert_no_leftovers(tmp.path());
}

/// Nothing of a SUMO run is left in `tmp`.
fn assert_no_leftovers(tmp: &Path) {
    let left: Vec<_> = std::fs::read_dir(tmp)
        .unwrap()
        .flatten()
        .map(|e| e.file_name())
        .collect();
    assert!(left.is_empty(), "left behind in TMPDIR: {left:?}");
}

/// `netgenerate`'s Town02-sized grid on which no lane admits pedestrians, as converted town
/// maps often are.
fn grid_without_sidewalks(install: &civs_sim::sumo::SumoInstall, dir: &Path) -> std::path::PathBuf {
    let net = dir.join("nowalk.net.xml");
    let out = Command::new(sumo_common::tool(install, "netgenerate"))
        .args(["--grid", "--grid.number", "4", "--grid.length", "65"])
        .args([
            "--default.lanenumber",
            "1",
            "--default.disallow",
            "pedestrian",
        ])
        .arg("-o")
        .arg(&net)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    net
}

#[test]
fn a_class_the_network_cannot_hold_is_left_out_with_one_warning() {
    let install = sumo_common::require_sumo();
    let dir = tempfile::tempdir().unwrap();
    let net = grid_without_sidewalks(&install, dir.path());
    let out_dir = dir.path().join("run");
    // The default mix: 0.25 pedestrians per connected car.
    let args = ["--traffic", "sumo", "--vehicles", "40", "--duration", "5"];
    let out = simulate(&args, &[("--net", &net)], &out_dir)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_success(&out, "a run on a network without sidewalks");
    let warnings: Vec<&str> = stderr
        .lines()
        .filter(|l| l.starts_with("warning:"))
        .collect();
    assert_eq!(warnings.len(), 1, "{stderr}");
    for part in [
        net.display().to_string().as_str(),
        "vClass `pedestrian`",
        "the 10 pedestrians of `traffic_model.pedestrian_share` = 0.25 are left out",
    ] {
        assert!(warnings[0].contains(part), "`{part}` missing: {stderr}");
    }
    assert!(
        !stderr.contains("civs-trips"),
        "a temporary file is named: {stderr}"
    );
    // metrics.json records the mix that was simulated.
    let m = metrics(&out_dir);
    let users = &m["road_users"];
    assert_eq!(users["pedestrians"], 0, "{m}");
    assert_eq!(users["cars"], 0, "{m}");
    assert!(users["connected_cars"].as_u64().unwrap() > 30, "{m}");
    assert!(users["bicycles"].as_u64().unwrap() > 0, "{m}");
    // SUMO's own messages are in the run's folder, and their count was printed.
    assert!(out_dir.join("sumo.log").is_file());
    assert!(stderr.contains("SUMO wrote "), "{stderr}");
}

#[test]
fn without_room_for_connected_cars_the_error_names_the_network() {
    let install = sumo_common::require_sumo();
    let dir = tempfile::tempdir().unwrap();
    // Only pedestrians may use the lanes.
    let net = dir.path().join("walk.net.xml");
    let out = Command::new(sumo_common::tool(&install, "netgenerate"))
        .args(["--grid", "--grid.number", "3", "--grid.length", "50"])
        .args(["--default.allow", "pedestrian", "-o"])
        .arg(&net)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let out_dir = dir.path().join("run");
    let args = ["--traffic", "sumo", "--vehicles", "5", "--duration", "1"];
    let out = simulate(&args, &[("--net", &net)], &out_dir)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    assert!(
        stderr.contains(&format!(
            "{}: fewer than two edges admit vClass `passenger`, so the 5 connected cars of `vehicles` have nowhere to drive",
            net.display()
        )),
        "{stderr}"
    );
    assert!(!stderr.contains("civs-trips"), "{stderr}");
}

#[test]
fn sumo_warnings_are_kept_in_sumo_log_and_counted() {
    let install = sumo_common::require_sumo();
    let dir = tempfile::tempdir().unwrap();
    let net = sumo_common::grid_net(&install, dir.path());
    // A departure speed above the lane's: SUMO warns that it raises the car's speed factor.
    let routes = dir.path().join("r.rou.xml");
    std::fs::write(
        &routes,
        "<routes>\n    <trip id=\"a\" depart=\"0\" from=\"A0B0\" to=\"B0C0\"/>\n    <trip id=\"b\" depart=\"0\" from=\"A0B0\" to=\"B0C0\" departSpeed=\"30\"/>\n</routes>\n",
    )
    .unwrap();
    let out_dir = dir.path().join("run");
    let args = ["--traffic", "sumo", "--vehicles", "2", "--duration", "2"];
    let out = simulate(&args, &[("--net", &net), ("--routes", &routes)], &out_dir)
        .output()
        .unwrap();
    assert_success(&out, "a run with a warning");
    let stderr = String::from_utf8_lossy(&out.stderr);
    let log = std::fs::read_to_string(out_dir.join("sumo.log")).unwrap();
    let n = log.lines().filter(|l| l.starts_with("Warning:")).count();
    assert!(n >= 1 && log.contains("departure speed"), "{log}");
    let count = if n == 1 {
        "1 warning".to_string()
    } else {
        format!("{n} warnings")
    };
    let sumo_log = out_dir.join("sumo.log");
    assert!(
        stderr.contains(&format!("SUMO wrote {count} ({})", sumo_log.display())),
        "{stderr}"
    );
}

#[test]
fn a_gzipped_network_runs_like_the_plain_one() {
    use std::io::Write;
    let install = sumo_common::require_sumo();
    let dir = tempfile::tempdir().unwrap();
    let net = sumo_common::grid_net(&install, dir.path());
    let gz = dir.path().join("grid.net.xml.gz");
    let mut enc = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
    enc.write_all(&std::fs::read(&net).unwrap()).unwrap();
    std::fs::write(&gz, enc.finish().unwrap()).unwrap();
    let args = [
        "--traffic",
        "sumo",
        "--vehicles",
        "10",
        "--duration",
        "3",
        "--seed",
        "4",
    ];
    let (plain, packed) = (dir.path().join("plain"), dir.path().join("packed"));
    for (n, out_dir) in [(&net, &plain), (&gz, &packed)] {
        let out = simulate(&args, &[("--net", n)], out_dir).output().unwrap();
        assert_success(&out, "civs simulate --traffic sumo");
    }
    let (mut a, mut b) = (metrics(&plain), metrics(&packed));
    for m in [&mut a, &mut b] {
        m.as_object_mut().unwrap().remove("wall_seconds");
    }
    assert_eq!(a, b);
}

/// Start a long SUMO run with its own TMPDIR, send civs `signal` once SUMO runs, and check that
/// civs ends by that signal with SUMO reaped and no temporary file left.
fn interrupted_run_cleans_up(signal: &str, number: i32) {
    use std::os::unix::process::ExitStatusExt;
    let install = sumo_common::require_sumo();
    let dir = tempfile::tempdir().unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let net = sumo_common::grid_net(&install, dir.path());
    let out_dir = dir.path().join("run");
    let args = [
        "--traffic",
        "sumo",
        "--vehicles",
        "10",
        "--duration",
        "3600",
    ];
    let child = simulate(&args, &[("--net", &net)], &out_dir)
        .env("TMPDIR", tmp.path())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let sumo = sumo_child_of(child.id()).expect("civs starts sumo as its child");
    std::thread::sleep(std::time::Duration::from_millis(500));
    let trips: Vec<_> = std::fs::read_dir(tmp.path()).unwrap().flatten().collect();
    assert_eq!(trips.len(), 1, "the run's generated trips are in TMPDIR");
    assert!(Command::new("kill")
        .args([&format!("-{signal}"), &child.id().to_string()])
        .status()
        .unwrap()
        .success());
    let out = child.wait_with_output().unwrap();
    assert_eq!(
        out.status.signal(),
        Some(number),
        "civs ends by SIG{signal}: {:?}, {}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    // civs reaped SUMO before it ended: no process, not even a zombie, with that pid.
    assert!(
        !Path::new(&format!("/proc/{sumo}")).exists(),
        "SUMO (pid {sumo}) outlived civs"
    );
    assert_no_leftovers(tmp.path());
    assert!(!out_dir.join("metrics.json").exists());
}

#[test]
fn sigterm_kills_and_reaps_sumo_and_removes_the_generated_trips() {
    interrupted_run_cleans_up("TERM", 15);
}

#[test]
fn sigint_kills_and_reaps_sumo_and_removes_the_generated_trips() {
    interrupted_run_cleans_up("INT", 2);
}

#[test]
fn bench_sim_times_sumo_alone_and_the_co_simulation_on_the_same_routes() {
    let install = sumo_common::require_sumo();
    let dir = tempfile::tempdir().unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let net = sumo_common::grid_net(&install, dir.path());
    let saved = dir.path().join("saved.rou.xml");
    let out = Command::new(env!("CARGO_BIN_EXE_civs"))
        .args([
            "bench",
            "sim",
            "--traffic",
            "sumo",
            "--vehicles",
            "10",
            "--duration",
            "3",
        ])
        .arg("--net")
        .arg(&net)
        .arg("--save-routes")
        .arg(&saved)
        .env("TMPDIR", tmp.path())
        .output()
        .unwrap();
    assert_success(&out, "civs bench sim --traffic sumo");
    let text = String::from_utf8_lossy(&out.stdout);
    let seconds = |label: &str| -> f64 {
        let line = text
            .lines()
            .find(|l| l.starts_with(label))
            .unwrap_or_else(|| panic!("no `{label}` in {text}"));
        line[label.len()..]
            .split_whitespace()
            .next()
            .unwrap()
            .trim_end_matches('×')
            .parse()
            .unwrap_or_else(|_| panic!("{line}"))
    };
    let (alone, traci, together, ratio) = (
        seconds("SUMO alone:"),
        seconds("SUMO over TraCI:"),
        seconds("co-simulation:"),
        seconds("ratio:"),
    );
    assert!(alone > 0.0 && traci > 0.0 && together > 0.0, "{text}");
    assert!(
        (ratio - together / alone).abs() < 0.02 * ratio + 0.01,
        "{text}"
    );
    // The second ratio is against SUMO over TraCI.
    let second: f64 = text
        .lines()
        .find(|l| l.starts_with("ratio:"))
        .and_then(|l| l.split(", ").nth(1))
        .and_then(|r| r.split('×').next())
        .and_then(|r| r.parse().ok())
        .unwrap_or_else(|| panic!("no second ratio in {text}"));
    assert!(
        (second - together / traci).abs() < 0.02 * second + 0.01,
        "{text}"
    );
    // SUMO's own CPU time in each, from the children this process reaped: each SUMO did some
    // (a SUMO not yet reaped when its phase is read would show 0).
    let cpu = |label: &str| -> f64 {
        let line = text
            .lines()
            .find(|l| l.starts_with("SUMO's own CPU:"))
            .unwrap_or_else(|| panic!("no SUMO CPU line in {text}"));
        let at = line
            .find(label)
            .unwrap_or_else(|| panic!("no `{label}` in {line}"));
        line[at + label.len()..]
            .split_whitespace()
            .next()
            .and_then(|x| x.parse().ok())
            .unwrap_or_else(|| panic!("{line}"))
    };
    for label in ["alone", "over TraCI", "in the co-simulation"] {
        assert!(cpu(label) > 0.0, "{label}: {text}");
    }
    // SUMO alone ran on the generated trips, written to a temporary file, since removed.
    assert!(
        text.contains("civs-trips.rou.xml") && text.contains("--end 3"),
        "{text}"
    );
    assert_no_leftovers(tmp.path());
    // --save-routes kept a copy of those trips: the ten connected cars asked for.
    let routes = std::fs::read_to_string(&saved).unwrap();
    assert_eq!(
        routes.matches("<trip id=\"connected").count(),
        10,
        "{routes}"
    );
}

#[test]
fn bench_sim_refuses_save_routes_when_the_config_brings_its_own_routes() {
    let install = sumo_common::require_sumo();
    let dir = tempfile::tempdir().unwrap();
    let net = sumo_common::grid_net(&install, dir.path());
    let config = dir.path().join("run.toml");
    let routes = dir.path().join("mine.rou.xml");
    std::fs::write(&routes, "<routes/>\n").unwrap();
    std::fs::write(
        &config,
        format!("routes = {:?}\n", routes.display().to_string()),
    )
    .unwrap();
    let saved = dir.path().join("saved.rou.xml");
    let out = Command::new(env!("CARGO_BIN_EXE_civs"))
        .args(["bench", "sim", "--traffic", "sumo", "--duration", "1"])
        .arg("--net")
        .arg(&net)
        .arg("--config")
        .arg(&config)
        .arg("--save-routes")
        .arg(&saved)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    assert!(
        stderr.contains("--save-routes writes generated routes") && stderr.contains("mine.rou.xml"),
        "{stderr}"
    );
    assert!(!saved.exists());
}
