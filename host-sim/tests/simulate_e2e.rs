//! `civs simulate` end to end through the binary on the built-in Town02: each protocol, the files
//! and keys it writes, byte-identical reruns, and a rerun from the written config.toml.

use std::path::Path;
use std::process::Command;

const KEYS: [&str; 13] = [
    "detection_ratio",
    "packet_reception_ratio",
    "objects_per_vehicle_per_s",
    "cpms_per_vehicle_per_s",
    "mean_cpm_bytes",
    "channel_load",
    "ear",
    "vehicles",
    "sim_seconds",
    "wall_seconds",
    "seed",
    "protocol",
    "map",
];

fn simulate(args: &[&str], out: &Path) {
    let output = Command::new(env!("CARGO_BIN_EXE_civs"))
        .arg("simulate")
        .args(args)
        .args(["--out", out.to_str().unwrap(), "--quiet"])
        .output()
        .expect("civs runs");
    assert!(
        output.status.success(),
        "civs simulate {args:?}: {}",
        String::from_utf8_lossy(&output.stderr)
    );
}

const SHORT: [&str; 8] = [
    "--map",
    "town02",
    "--vehicles",
    "20",
    "--duration",
    "5",
    "--seed",
    "3",
];

/// metrics.json without its `wall_seconds` line (the only key allowed to differ between reruns).
fn without_wall_seconds(dir: &Path) -> String {
    let text = std::fs::read_to_string(dir.join("metrics.json")).unwrap();
    let kept: Vec<&str> = text
        .lines()
        .filter(|l| !l.trim_start().starts_with("\"wall_seconds\""))
        .collect();
    assert_eq!(
        kept.len() + 1,
        text.lines().count(),
        "exactly one wall_seconds line"
    );
    kept.join("\n")
}

#[test]
fn each_protocol_runs_and_writes_its_files() {
    let dir = tempfile::tempdir().unwrap();
    let blob = dir.path().join("random.blob");
    std::fs::write(&blob, civs_model::random_blob(5, 16, false).unwrap()).unwrap();
    for protocol in ["periodic", "etsi", "etsi-lookahead", "etsi-dcc", "drl"] {
        let out = dir.path().join(protocol);
        let mut args = SHORT.to_vec();
        args.extend(["--protocol", protocol]);
        if protocol == "drl" {
            args.extend(["--model", blob.to_str().unwrap()]);
        }
        simulate(&args, &out);
        let json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap())
                .unwrap();
        for key in KEYS {
            assert!(
                json.get(key).is_some(),
                "{protocol}: metrics.json lacks {key}"
            );
        }
        assert_eq!(json["protocol"], protocol);
        assert_eq!(json["map"], "town02");
        assert_eq!(json["vehicles"], 20);
        assert_eq!(json["seed"], 3);
        assert_eq!(json["sim_seconds"], 5.0);
        assert_eq!(
            json["prr_by_distance"].as_array().unwrap().len(),
            6,
            "six 50 m bins to 300 m"
        );
        let cpms = json["cpms_per_vehicle_per_s"].as_f64().unwrap();
        assert!(
            (0.0..=10.0).contains(&cpms),
            "{protocol}: {cpms} CPMs/vehicle/s"
        );
        let csv = std::fs::read_to_string(out.join("ticks.csv")).unwrap();
        assert_eq!(csv.lines().count(), 51, "{protocol}: header + 50 ticks");
        let config = std::fs::read_to_string(out.join("config.toml")).unwrap();
        assert!(
            config.contains(&format!("protocol = \"{protocol}\"")),
            "{config}"
        );
    }
}

#[test]
fn same_command_same_seed_gives_identical_metrics_and_config_toml_reruns() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b, c) = (
        dir.path().join("a"),
        dir.path().join("b"),
        dir.path().join("c"),
    );
    let mut args = SHORT.to_vec();
    args.extend(["--protocol", "etsi"]);
    simulate(&args, &a);
    simulate(&args, &b);
    assert_eq!(without_wall_seconds(&a), without_wall_seconds(&b));
    assert_eq!(
        std::fs::read(a.join("ticks.csv")).unwrap(),
        std::fs::read(b.join("ticks.csv")).unwrap()
    );
    // The written configuration reproduces the run.
    simulate(&["--config", a.join("config.toml").to_str().unwrap()], &c);
    assert_eq!(without_wall_seconds(&a), without_wall_seconds(&c));
    // Another seed, another run.
    let d = dir.path().join("d");
    let mut other = args.clone();
    other[7] = "4";
    simulate(&other, &d);
    assert_ne!(without_wall_seconds(&a), without_wall_seconds(&d));
}
