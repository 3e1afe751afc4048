//! `civs reproduce` on a tiny campaign (town02, 4 and 8 vehicles, 2 seeds, 0.5 s runs, two
//! checkpoints of random weights): shards merged equal the whole, a rerun resumes, a folder left
//! half-written is redone, errors name what is missing.

use std::path::{Path, PathBuf};

use civs_sim::reproduce::{self, ReproduceArgs};

/// An artifacts folder of random-weight blobs: model.blob, checkpoints 000 and 001, the curve.
fn artifacts(dir: &Path) -> PathBuf {
    let a = dir.join("artifacts");
    for (sub, seed) in [("", 5), ("checkpoints/000", 6), ("checkpoints/001", 7)] {
        let d = a.join(sub);
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(
            d.join("model.blob"),
            civs_model::random_blob(seed, 16, false).unwrap(),
        )
        .unwrap();
    }
    std::fs::write(
        a.join("learning_curve.csv"),
        "checkpoint,episodes,train_seconds,steps\n0,0,0,0\n1,4,120.5,3000\n",
    )
    .unwrap();
    a
}

fn sizes(dir: &Path, densities: &str) -> PathBuf {
    let path = dir.join("sizes.toml");
    std::fs::write(
        &path,
        format!(
            "densities = [{densities}]\nseeds = [101, 102]\nduration_s = 0.5\n\
             checkpoint_densities = [8]\ncheckpoint_seeds = [101]\ncheckpoint_duration_s = 0.3\n"
        ),
    )
    .unwrap();
    path
}

fn args(out: &Path, model: &Path, sizes: &Path) -> ReproduceArgs {
    ReproduceArgs {
        out: out.to_path_buf(),
        model: Some(model.to_path_buf()),
        quick: false,
        sizes: Some(sizes.to_path_buf()),
        plan: None,
        stage: None,
        shard: None,
        only: Vec::new(),
        merge: Vec::new(),
        jobs: Some(2),
        threads_per_run: Some(1),
        quiet: true,
    }
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn two_shards_merged_give_the_same_results_json_as_the_whole_campaign() {
    let tmp = tempfile::tempdir().unwrap();
    let model = artifacts(tmp.path());
    let sizes = sizes(tmp.path(), "4, 8");
    let whole = tmp.path().join("whole");
    let outcome = reproduce::run(&args(&whole, &model, &sizes)).unwrap();
    // 2 densities × 2 seeds × 6 protocols + 2 checkpoints × 1 density × 1 seed.
    assert_eq!(outcome.ran.len(), 26);
    assert!(outcome.failed.is_empty());

    let shards: Vec<PathBuf> = (1..=2)
        .map(|i| {
            let dir = tmp.path().join(format!("shard{i}"));
            let mut a = args(&dir, &model, &sizes);
            a.shard = Some(format!("{i}/2").parse().unwrap());
            let o = reproduce::run(&a).unwrap();
            assert!(o.failed.is_empty());
            assert!(
                !dir.join("results.json").exists(),
                "a shard publishes nothing"
            );
            dir
        })
        .collect();
    let merged = tmp.path().join("merged");
    let mut m = args(&merged, &model, &sizes);
    m.merge = shards;
    reproduce::run(&m).unwrap();

    let a = std::fs::read_to_string(whole.join("results.json")).unwrap();
    let b = std::fs::read_to_string(merged.join("results.json")).unwrap();
    assert_eq!(
        a, b,
        "results.json of the merged shards differs from the whole campaign's"
    );
    for file in [
        "REPORT.md",
        "results.csv",
        "fig7_objects_per_vehicle_per_s.svg",
        "fig8_detection_vs_training.png",
        "fig9_prr_vs_training.svg",
    ] {
        assert!(merged.join(file).is_file(), "{file}");
    }

    // A number checkable by hand: periodic's detection ratio at 8 vehicles is the mean of its
    // two runs' metrics.json values.
    let run = |id: &str| json(&whole.join("runs").join(id).join("metrics.json"));
    let d1 = run("periodic-8-seed101")["detection_ratio"]
        .as_f64()
        .unwrap();
    let d2 = run("periodic-8-seed102")["detection_ratio"]
        .as_f64()
        .unwrap();
    let results = json(&whole.join("results.json"));
    let rows = results["rows"].as_array().unwrap();
    let row = rows
        .iter()
        .find(|r| {
            r["protocol"] == "periodic" && r["vehicles"] == 8 && r["metric"] == "detection_ratio"
        })
        .unwrap();
    assert!((row["mean"].as_f64().unwrap() - (d1 + d2) / 2.0).abs() < 1e-9);
    assert_eq!(row["n"], 2);
    assert_eq!(row["seeds"], serde_json::json!([101, 102]));
    // The checkpoint rows carry their training time from the curve.
    let ckpt = rows
        .iter()
        .find(|r| r["checkpoint"] == 1 && r["metric"] == "packet_reception_ratio")
        .unwrap();
    assert_eq!(ckpt["train_seconds"], 120.5);
    assert_eq!(ckpt["vehicles"], 8);
    // random ran at drl's measured share of the same density and seed.
    let share = run("drl-4-seed102")["transmit_share"].as_f64().unwrap();
    let random = json(&whole.join("runs/random-4-seed102/run.json"));
    assert_eq!(random["transmit_share"].as_f64(), Some(share));
    let config = std::fs::read_to_string(whole.join("runs/random-4-seed102/config.toml")).unwrap();
    assert!(
        config.contains(&format!("transmit_share = {share}")),
        "{config}"
    );
}

#[test]
fn a_rerun_skips_complete_runs_and_redoes_a_half_written_one() {
    let tmp = tempfile::tempdir().unwrap();
    let model = artifacts(tmp.path());
    let sizes = sizes(tmp.path(), "8");
    let out = tmp.path().join("out");
    let first = reproduce::run(&args(&out, &model, &sizes)).unwrap();
    assert_eq!(first.ran.len(), 12 + 2);

    // A run cut short (its ticks.csv gone), and an interrupted run's temporary folder.
    let cut = out.join("runs/etsi-8-seed102");
    std::fs::remove_file(cut.join("ticks.csv")).unwrap();
    let stale = out.join("runs/.tmp-novelty-8-seed101-4000000000-0");
    std::fs::create_dir_all(&stale).unwrap();
    std::fs::write(stale.join("metrics.json"), "{").unwrap();

    let second = reproduce::run(&args(&out, &model, &sizes)).unwrap();
    let ran: Vec<&str> = second.ran.iter().map(|(id, _)| id.as_str()).collect();
    assert_eq!(ran, ["etsi-8-seed102"]);
    assert_eq!(second.skipped.len(), 13);
    assert!(cut.join("ticks.csv").is_file());
    assert!(
        !stale.exists(),
        "the interrupted run's temporary folder is removed"
    );

    // Another model is another campaign: refused, not mixed in.
    std::fs::write(
        model.join("model.blob"),
        civs_model::random_blob(9, 16, false).unwrap(),
    )
    .unwrap();
    let e = reproduce::run(&args(&out, &model, &sizes))
        .unwrap_err()
        .to_string();
    assert!(e.contains("holds a campaign with another model"), "{e}");
}

#[test]
fn errors_name_the_missing_model_the_missing_runs_and_the_bad_shard() {
    let tmp = tempfile::tempdir().unwrap();
    let sizes = sizes(tmp.path(), "8");
    let e = reproduce::run(&args(
        &tmp.path().join("o"),
        &tmp.path().join("nowhere"),
        &sizes,
    ))
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("nowhere/model.blob: no such file") && e.contains("--model"),
        "{e}"
    );

    let model = artifacts(tmp.path());
    std::fs::write(
        model.join("learning_curve.csv"),
        "checkpoint,episodes\n0,0\n",
    )
    .unwrap();
    let e = reproduce::run(&args(&tmp.path().join("o"), &model, &sizes))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("learning_curve.csv, line 1: no column `train_seconds`"),
        "{e}"
    );
    std::fs::write(
        model.join("learning_curve.csv"),
        "checkpoint,episodes,train_seconds\n0,0,0\n1,4,120.5\n",
    )
    .unwrap();

    // Shard 1 of 2 alone: the merge lists what shard 2 holds.
    let shard = tmp.path().join("s1");
    let mut a = args(&shard, &model, &sizes);
    a.shard = Some("1/2".parse().unwrap());
    reproduce::run(&a).unwrap();
    let mut m = args(&tmp.path().join("m"), &model, &sizes);
    m.merge = vec![shard];
    let e = reproduce::run(&m).unwrap_err().to_string();
    assert!(e.contains("runs are missing or incomplete"), "{e}");
    assert!(e.contains("drl-8-seed102"), "shard 2 holds seed 102: {e}");

    use clap::Parser;
    let e =
        civs_sim::cli::Cli::try_parse_from(["civs", "reproduce", "--out", "x", "--shard", "3/2"])
            .unwrap_err()
            .to_string();
    assert!(e.contains("shard 3/2 is out of range"), "{e}");
}

#[test]
fn a_plan_lists_every_run_once_and_its_stage_2_lines_run_as_they_are() {
    let tmp = tempfile::tempdir().unwrap();
    let model = artifacts(tmp.path());
    let sizes = sizes(tmp.path(), "8");
    let out = tmp.path().join("out");
    let plan = tmp.path().join("plan.txt");
    let civs = env!("CARGO_BIN_EXE_civs");
    let status = std::process::Command::new(civs)
        .args(["reproduce", "--out"])
        .arg(&out)
        .arg("--model")
        .arg(&model)
        .arg("--sizes")
        .arg(&sizes)
        .arg("--plan")
        .arg(&plan)
        .status()
        .unwrap();
    assert!(status.success());
    let text = std::fs::read_to_string(&plan).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    // 1 density × 2 seeds × 6 protocols, and 2 checkpoints × 1 seed.
    assert_eq!(lines.len(), 14);
    let random: Vec<&&str> = lines
        .iter()
        .filter(|l| l.contains("--only random-"))
        .collect();
    assert_eq!(random.len(), 2);
    assert!(
        lines[12..].iter().all(|l| l.contains("--only random-")),
        "stage 2 last"
    );
    // A stage-2 line alone: it runs drl first, then random at drl's share.
    let status = std::process::Command::new("sh")
        .args(["-c", random[0]])
        .status()
        .unwrap();
    assert!(status.success());
    assert!(out.join("runs/drl-8-seed101/metrics.json").is_file());
    assert!(out.join("runs/random-8-seed101/metrics.json").is_file());
}
