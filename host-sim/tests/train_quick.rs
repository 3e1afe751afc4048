//! `civs train --quick` end to end, then `civs verify` on what it wrote (feature `train`).
#![cfg(feature = "train")]

use std::path::Path;
use std::process::Command;

fn civs() -> Command {
    Command::new(env!("CARGO_BIN_EXE_civs"))
}

fn repo() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("workspace root")
}

#[test]
fn quick_training_writes_checkpoints_a_curve_and_a_model_the_firmware_and_tract_agree_on() {
    let out = tempfile::tempdir().expect("temp dir");
    let config = repo().join("model/train.toml");
    let status = civs()
        .args(["train", "--quick", "--quiet", "--config"])
        .arg(&config)
        .arg("--out")
        .arg(out.path())
        .status()
        .expect("civs runs");
    assert!(status.success(), "civs train --quick failed");
    // [quick]: 1 density × 2 seeds, a checkpoint after each episode, plus checkpoint 0.
    let curve = std::fs::read_to_string(out.path().join("learning_curve.csv")).expect("curve");
    let rows: Vec<&str> = curve.lines().skip(1).collect();
    assert_eq!(rows.len(), 3, "{curve}");
    for (i, row) in rows.iter().enumerate() {
        assert!(row.starts_with(&format!("{i},")), "{row}");
        // The validation episode of `[held_out]` (town01, seed 1001) at `[quick]`'s density.
        assert!(row.contains("town01/50/seed 1001"), "{row}");
    }
    for k in 0..3 {
        let blob = std::fs::read(out.path().join(format!("checkpoints/{k:03}/model.blob")))
            .expect("checkpoint blob");
        civs_firmware::qnet::Plan::from_blob(&blob).expect("the firmware loads the checkpoint");
        let weights = std::fs::read(out.path().join(format!("checkpoints/{k:03}/weights.bin")))
            .expect("checkpoint weights");
        let model = civs_model::FloatModel::from_weights_bytes(&weights).expect("weights file");
        assert_eq!(model.layers.len(), 5, "conv1-3, fc1, fc2");
    }
    // 2 episodes × 6 s × 50 vehicles = 6,000 transitions seen.
    let state =
        std::fs::read_to_string(out.path().join("checkpoints/latest/state.json")).expect("state");
    let state: serde_json::Value = serde_json::from_str(&state).expect("json");
    assert_eq!(state["episodes_done"], 2);
    assert_eq!(state["transitions"], 6000);
    assert!(
        state["steps"].as_u64().expect("steps") > 0,
        "gradient steps were taken"
    );

    // The shipped blob is a function of the weights and the calibration states written beside it
    // (what `civs-model quantize` does): requantised, the same bytes.
    let weights = std::fs::read(out.path().join("weights.bin")).expect("weights");
    let model = civs_model::FloatModel::from_weights_bytes(&weights).expect("weights file");
    let raw = std::fs::read(out.path().join("calibration.states")).expect("states");
    assert_eq!(raw.len() % 160, 0);
    let states: Vec<[f32; civs_firmware::config::INPUT_LEN]> = raw
        .chunks_exact(160)
        .map(|c| {
            let mut s = [0u8; 160];
            s.copy_from_slice(c);
            let mut t = [0.0f32; civs_firmware::config::INPUT_LEN];
            civs_firmware::window::StateWindow::from_compact(&s)
                .expect("the firmware's encoding")
                .write_input(&mut t);
            t
        })
        .collect();
    let blob = civs_model::quantize(&model, &states)
        .expect("quantise")
        .to_blob(true)
        .expect("blob");
    assert_eq!(
        blob,
        std::fs::read(out.path().join("model.blob")).expect("model.blob")
    );
    // The quantised ONNX check sees a wrong graph: another network's integers differ.
    let other = civs_model::random_blob(7, 100, false).expect("random blob");
    let graph = civs_model::qonnx::quantised_onnx(&other).expect("graph");
    let wrong = civs_model::verify::compare_quantised(&graph, &blob, &states).expect("tract");
    assert!(wrong.raw_exact < states.len(), "{wrong:?}");
    let graph = civs_model::qonnx::quantised_onnx(&blob).expect("graph");
    let right = civs_model::verify::compare_quantised(&graph, &blob, &states).expect("tract");
    assert!(right.passes(), "{right:?}");

    // Resuming a finished run trains nothing more and keeps its results.
    let status = civs()
        .args(["train", "--quick", "--quiet", "--resume", "--config"])
        .arg(&config)
        .arg("--out")
        .arg(out.path())
        .status()
        .expect("civs runs");
    assert!(status.success());
    let again = std::fs::read_to_string(out.path().join("learning_curve.csv")).expect("curve");
    assert_eq!(again, curve);

    // The float ONNX, the firmware's f32 path and its int8 path agree within the bounds.
    let json = out.path().join("verify.json");
    let status = civs()
        .args(["verify", "--seconds", "0.5", "--model"])
        .arg(out.path())
        .arg("--json")
        .arg(&json)
        .status()
        .expect("civs runs");
    assert!(status.success(), "civs verify failed on the quick model");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).expect("report")).expect("json");
    // 0.5 s = 5 ticks at 50 + 100 + 150 + 200 vehicles.
    assert_eq!(report["float"]["states"], 2500);
    // tract, running the int8 network as a quantised ONNX graph, computes the firmware's
    // integers on at least 99.5 % of them (the file is written beside the blob).
    let least = (civs_model::verify::MIN_EXACT * 2500.0).ceil() as u64;
    let exact = report["quantised_onnx"]["raw_exact"]
        .as_u64()
        .expect("count");
    assert!(exact >= least, "{exact} of 2500");
    assert!(out.path().join("model_int8.onnx").is_file());
}

#[test]
fn a_corrupt_weights_checkpoint_is_refused_with_its_path() {
    let out = tempfile::tempdir().expect("temp dir");
    let latest = out.path().join("checkpoints/latest");
    std::fs::create_dir_all(&latest).expect("dir");
    std::fs::write(latest.join("state.json"), r#"{"episodes_done":1,"checkpoints":2,"steps":1,"transitions":1,"train_seconds":1.0,"loss":0.0,"reward":0.0,"transmit_share":0.5}"#).expect("state");
    std::fs::write(latest.join("weights.bin"), b"CIVSWT01\x05\x00").expect("weights");
    let config = repo().join("model/train.toml");
    // The run folder's train.toml must match: write the quick one first by a refused resume.
    let text = std::fs::read_to_string(&config).expect("config");
    let quick: civs_sim::train_cmd::TrainFile = toml::from_str(&text).expect("toml");
    std::fs::write(
        out.path().join("train.toml"),
        toml::to_string_pretty(&quick.quick()).expect("toml"),
    )
    .expect("write");
    let output = civs()
        .args(["train", "--quick", "--quiet", "--resume", "--config"])
        .arg(&config)
        .arg("--out")
        .arg(out.path())
        .output()
        .expect("civs runs");
    assert!(!output.status.success());
    let err = String::from_utf8_lossy(&output.stderr);
    assert!(
        err.contains("weights.bin") && err.contains("truncated"),
        "{err}"
    );
}
