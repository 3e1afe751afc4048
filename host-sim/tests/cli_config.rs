//! `civs` argument and configuration errors, `--help`, failed runs, and `civs plot`, through the
//! binary.

mod common;

use std::path::Path;
use std::process::Command;

use civs_sim::config::RunConfig;
use civs_sim::protocols::ProtocolKind;

fn civs(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_civs"))
        .args(args)
        .output()
        .expect("civs runs");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn simulate_with_config(text: &str) -> String {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("run.toml");
    std::fs::write(&config, text).unwrap();
    let out = dir.path().join("out");
    let (ok, _, stderr) = civs(&[
        "simulate",
        "--config",
        config.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!ok, "a bad configuration must fail");
    assert!(!out.join("metrics.json").exists());
    stderr
}

#[test]
fn an_unknown_key_is_named_with_the_allowed_keys() {
    let stderr = simulate_with_config("vehicle = 20\n");
    assert!(stderr.contains("unknown field `vehicle`"), "{stderr}");
    assert!(
        stderr.contains("`vehicles`"),
        "lists the allowed keys: {stderr}"
    );
    assert!(stderr.contains("run.toml"), "names the file: {stderr}");
}

#[test]
fn an_unknown_key_in_a_section_is_named() {
    let stderr = simulate_with_config("[etsi]\nperiod_ms = 100\n");
    assert!(stderr.contains("unknown field `period_ms`"), "{stderr}");
    assert!(stderr.contains("generation_period_ms"), "{stderr}");
}

#[test]
fn obu_sizes_and_thresholds_out_of_range_name_their_key() {
    let stderr = simulate_with_config("[obu]\npsi_thresholds = [0.5, 0.4, 0.6, 0.7]\n");
    assert!(stderr.contains("obu.psi_thresholds"), "{stderr}");
    assert!(stderr.contains("rising strictly within (0, 1)"), "{stderr}");
    let stderr = simulate_with_config("[obu]\nbsm_bytes = 0\n");
    assert!(
        stderr.contains("obu.bsm_bytes = 0: allowed 1..=65535 bytes"),
        "{stderr}"
    );
    let stderr = simulate_with_config("[obu]\nbsm_byte = 300\n");
    assert!(stderr.contains("unknown field `bsm_byte`"), "{stderr}");
}

#[test]
fn a_bad_protocol_lists_the_protocols() {
    let stderr = simulate_with_config("protocol = \"fast\"\n");
    assert!(stderr.contains("fast"), "{stderr}");
    for allowed in ["periodic", "etsi", "etsi-lookahead", "etsi-dcc", "drl"] {
        assert!(stderr.contains(allowed), "{allowed} missing: {stderr}");
    }
}

#[test]
fn out_of_range_values_name_key_and_range() {
    let stderr = simulate_with_config("[etsi]\ngeneration_period_ms = 50\n");
    assert!(
        stderr.contains("etsi.generation_period_ms = 50"),
        "{stderr}"
    );
    assert!(stderr.contains("100..=1000"), "{stderr}");
    let stderr = simulate_with_config("vehicles = 0\n");
    assert!(
        stderr.contains("vehicles = 0: allowed 1..=1000"),
        "{stderr}"
    );
    let stderr = simulate_with_config("[channel]\nrange_m = -3.0\n");
    assert!(stderr.contains("channel.range_m"), "{stderr}");
}

#[test]
fn a_bad_map_flag_lists_the_maps_and_flags_override_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("run.toml");
    // The file's map is fine; the flag overrides it with a bad one.
    std::fs::write(&config, "map = \"town01\"\n").unwrap();
    let (ok, _, stderr) = civs(&[
        "simulate",
        "--config",
        config.to_str().unwrap(),
        "--map",
        "town03",
        "--out",
        dir.path().join("o").to_str().unwrap(),
    ]);
    assert!(!ok);
    assert!(
        stderr.contains("map = town03: allowed town01, town02"),
        "{stderr}"
    );
    let (ok, _, stderr) = civs(&["simulate", "--protocol", "fast", "--out", "x"]);
    assert!(!ok);
    assert!(
        stderr.contains("possible values: periodic, etsi, etsi-lookahead, etsi-dcc, drl"),
        "{stderr}"
    );
}

#[test]
fn help_explains_every_key_with_units_and_defaults() {
    let (ok, stdout, _) = civs(&["simulate", "--help"]);
    assert!(ok);
    for needle in [
        "--map",
        "town02",
        "--vehicles",
        "[default: 200]",
        "--duration",
        "seconds",
        "--protocol",
        "--seed",
        "--traffic",
        "--net",
        "--additional",
        "--routes",
        "--fcd",
        "--model",
        "--config",
        "--out",
        "--quiet",
    ] {
        assert!(stdout.contains(needle), "--help lacks {needle}:\n{stdout}");
    }
}

#[test]
fn a_failed_run_leaves_no_metrics_json_not_even_an_old_one() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("metrics.json"), "{\"stale\": true}").unwrap();
    let (ok, _, stderr) = civs(&[
        "simulate",
        "--traffic",
        "fcd",
        "--net",
        dir.path().join("missing.net.xml").to_str().unwrap(),
        "--fcd",
        dir.path().join("missing.fcd.xml").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(!ok);
    assert!(stderr.contains("missing.net.xml"), "{stderr}");
    assert!(
        !out.join("metrics.json").exists(),
        "the stale metrics.json must go"
    );
}

fn write_run(dir: &Path, protocol: ProtocolKind) {
    let config = RunConfig {
        vehicles: 6,
        duration: 2.0,
        protocol,
        ..RunConfig::default()
    };
    let map = common::open_map();
    let traffic = Box::new(common::RoadTraffic::new(6, 0, 1000));
    let r = civs_sim::sim::run_in_world(&config, &map, traffic, &mut |_, _| {}).unwrap();
    civs_sim::sim::write_outputs(dir, &config, &r.rows, &r.report).unwrap();
}

#[test]
fn plot_draws_runs_side_by_side_as_svg_and_png() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("periodic"), dir.path().join("etsi"));
    write_run(&a, ProtocolKind::Periodic);
    write_run(&b, ProtocolKind::Etsi);
    let svg = dir.path().join("runs.svg");
    let (ok, _, stderr) = civs(&[
        "plot",
        a.to_str().unwrap(),
        b.to_str().unwrap(),
        "--out",
        svg.to_str().unwrap(),
    ]);
    assert!(ok, "{stderr}");
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(text.starts_with("<svg"), "{}", &text[..text.len().min(80)]);
    for label in [
        "detection ratio",
        "packet reception ratio vs distance",
        "periodic",
        "etsi",
    ] {
        assert!(text.contains(label), "the chart lacks {label}");
    }
    let png = dir.path().join("runs.png");
    let (ok, _, stderr) = civs(&["plot", a.to_str().unwrap(), "--out", png.to_str().unwrap()]);
    assert!(ok, "{stderr}");
    assert_eq!(&std::fs::read(&png).unwrap()[..4], b"\x89PNG");
    let (ok, _, stderr) = civs(&[
        "plot",
        a.to_str().unwrap(),
        "--out",
        dir.path().join("x.pdf").to_str().unwrap(),
    ]);
    assert!(!ok);
    assert!(stderr.contains(".svg or .png"), "{stderr}");
}

#[test]
fn prr_bins_are_bounded_by_the_range_and_their_number() {
    let stderr = simulate_with_config("[metrics]\nprr_range_m = 1e9\n");
    assert!(stderr.contains("metrics.prr_range_m"), "{stderr}");
    assert!(
        stderr.contains("at most channel.range_m = 300 m"),
        "{stderr}"
    );
    let stderr = simulate_with_config("[metrics]\nprr_bin_m = 0.0001\n");
    assert!(stderr.contains("metrics.prr_bin_m"), "{stderr}");
    assert!(stderr.contains("at most 1000 bins"), "{stderr}");
}

#[test]
fn civs_defaults_prints_every_key_as_a_config_that_reads_back_as_the_defaults() {
    let (ok, stdout, stderr) = civs(&["defaults"]);
    assert!(ok, "{stderr}");
    for section in [
        "[traffic_model]",
        "[sensors.detection]",
        "[channel]",
        "[etsi]",
        "[metrics]",
    ] {
        assert!(stdout.contains(section), "{section} missing:\n{stdout}");
    }
    let read = RunConfig::from_toml(&stdout, Path::new("defaults.toml")).expect("reads back");
    assert_eq!(
        read.to_toml().unwrap(),
        RunConfig::default().to_toml().unwrap()
    );
}

#[test]
fn an_etsi_object_age_of_zero_is_refused_with_its_key() {
    let stderr = simulate_with_config("[etsi]\nmax_object_age_ms = 0\n");
    assert!(stderr.contains("etsi.max_object_age_ms"), "{stderr}");
    assert!(
        stderr.contains("a multiple of 100, at least 100"),
        "{stderr}"
    );
}

#[test]
fn a_reader_that_stops_early_ends_the_output_without_a_panic() {
    // `civs defaults | head -0`: the reading end is closed before civs writes anything, so every
    // write fails with a broken pipe.
    let (reader, writer) = std::io::pipe().expect("a pipe");
    drop(reader);
    let out = Command::new(env!("CARGO_BIN_EXE_civs"))
        .arg("defaults")
        .stdout(writer)
        .output()
        .expect("civs runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{:?}: {stderr}", out.status);
    assert!(!stderr.contains("panicked"), "{stderr}");
}

#[test]
fn bench_sim_refuses_the_sumo_only_flags_without_sumo_traffic() {
    // Checked before anything runs: no simulation starts.
    let (ok, _, stderr) = civs(&[
        "bench",
        "sim",
        "--save-routes",
        "/tmp/never-written.rou.xml",
    ]);
    assert!(!ok);
    assert!(
        stderr.contains("--save-routes needs --traffic sumo"),
        "{stderr}"
    );
    assert!(!Path::new("/tmp/never-written.rou.xml").exists());
    let (ok, _, stderr) = civs(&["bench", "sim", "--rounds", "3"]);
    assert!(!ok);
    assert!(stderr.contains("--rounds needs --traffic sumo"), "{stderr}");
    let (ok, _, stderr) = civs(&["bench", "sim", "--rounds", "0"]);
    assert!(!ok);
    assert!(stderr.contains("--rounds"), "{stderr}");
}
