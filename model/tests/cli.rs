//! The `civs-model` binary: `random-blob` writes what `inspect` accepts; a bad blob exits 1 with
//! the loader's message.

use std::path::PathBuf;
use std::process::{Command, Output};

fn civs_model(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_civs-model"))
        .args(args)
        .output()
        .unwrap()
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("civs-model-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

#[test]
fn random_blob_then_inspect() {
    let path = scratch("random.bin");
    let p = path.to_str().unwrap();
    let out = civs_model(&["random-blob", "--seed", "7", "--out", p, "--no-float"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(
        text(&out.stderr).contains("RANDOM WEIGHTS (seed 7)"),
        "{}",
        text(&out.stderr)
    );
    assert!(
        text(&out.stdout).contains("306888 bytes, int8 only"),
        "{}",
        text(&out.stdout)
    );
    assert_eq!(std::fs::read(&path).unwrap().len(), 306_888);

    let out = civs_model(&["inspect", p]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    let stdout = text(&out.stdout);
    assert!(stdout.contains("valid CIVS model blob"), "{stdout}");
    assert!(stdout.contains("version   1"), "{stdout}");
    assert!(
        stdout.contains("conv1  conv 32@8x8 stride 2 pad 3"),
        "{stdout}"
    );

    // The same seed writes the same bytes.
    let again = scratch("again.bin");
    let out = civs_model(&[
        "random-blob",
        "--seed",
        "7",
        "--out",
        again.to_str().unwrap(),
        "--no-float",
    ]);
    assert!(out.status.success());
    assert_eq!(
        std::fs::read(&path).unwrap(),
        std::fs::read(&again).unwrap()
    );
}

#[test]
fn inspect_refuses_a_truncated_blob_with_exit_code_1() {
    let path = scratch("cut.bin");
    let p = path.to_str().unwrap();
    assert!(civs_model(&["random-blob", "--seed", "8", "--out", p])
        .status
        .success());
    let mut bytes = std::fs::read(&path).unwrap();
    assert_eq!(bytes.len(), 1_493_328);
    bytes.truncate(1000);
    std::fs::write(&path, &bytes).unwrap();
    let out = civs_model(&["inspect", p]);
    assert_eq!(out.status.code(), Some(1));
    let stderr = text(&out.stderr);
    assert!(
        stderr.contains("truncated: 1000 bytes, the header implies 1493328"),
        "{stderr}"
    );
}

#[test]
fn help_says_random_blobs_are_not_for_results() {
    let out = civs_model(&["random-blob", "--help"]);
    assert!(out.status.success());
    assert!(
        text(&out.stdout).contains("FOR TESTS AND BRING-UP ONLY"),
        "{}",
        text(&out.stdout)
    );
}

#[test]
fn inspect_into_a_closed_pipe_ends_without_a_panic() {
    let path = scratch("piped.bin");
    let p = path.to_str().unwrap();
    assert!(
        civs_model(&["random-blob", "--seed", "3", "--out", p, "--no-float"])
            .status
            .success()
    );
    // `civs-model inspect FILE | head -0`: every write fails with a broken pipe.
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let out = Command::new(env!("CARGO_BIN_EXE_civs-model"))
        .args(["inspect", p])
        .stdout(writer)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    assert!(
        !text(&out.stderr).contains("panicked"),
        "{}",
        text(&out.stderr)
    );
}
