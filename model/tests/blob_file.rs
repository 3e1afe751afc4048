//! The bounded blob reader refuses what cannot be a blob before reading it, and reads a valid one.

use std::path::Path;
use std::sync::mpsc;
use std::time::Duration;

use civs_model::blob_file::{read_blob_file, BlobFileError, MAX_BLOB_LEN};

/// `read_blob_file` on another thread, failing the test instead of hanging it.
fn read_within_5_s(path: &Path) -> Result<Vec<u8>, BlobFileError> {
    let (tx, rx) = mpsc::channel();
    let path = path.to_path_buf();
    std::thread::spawn(move || {
        let _ = tx.send(read_blob_file(&path));
    });
    rx.recv_timeout(Duration::from_secs(5))
        .expect("read_blob_file returned within 5 s")
}

#[test]
fn the_bound_is_the_length_of_a_blob_with_its_f32_section() {
    // FORMAT.md: 306 888 bytes int8 only, 1 493 328 with the f32 section.
    assert_eq!(MAX_BLOB_LEN, 1_493_328);
}

#[test]
fn a_fifo_is_refused_without_blocking() {
    let dir = tempfile::tempdir().unwrap();
    let fifo = dir.path().join("model.blob");
    let made = std::process::Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .unwrap();
    assert!(made.success());
    let err = read_within_5_s(&fifo).unwrap_err();
    assert!(
        matches!(err, BlobFileError::NotRegular { kind, .. } if kind.contains("FIFO")),
        "{err}"
    );
}

#[test]
fn dev_zero_and_a_directory_are_refused_as_not_regular() {
    let err = read_within_5_s(Path::new("/dev/zero")).unwrap_err();
    assert!(err.to_string().contains("is a character device"), "{err}");
    let dir = tempfile::tempdir().unwrap();
    let err = read_within_5_s(dir.path()).unwrap_err();
    assert!(err.to_string().contains("is a directory"), "{err}");
}

#[test]
fn one_byte_more_than_the_largest_blob_is_refused_and_the_largest_is_read() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("big.blob");
    std::fs::write(&path, vec![0u8; MAX_BLOB_LEN + 1]).unwrap();
    let err = read_within_5_s(&path).unwrap_err();
    assert!(
        matches!(
            err,
            BlobFileError::TooLong {
                found: 1_493_329,
                max: 1_493_328,
                ..
            }
        ),
        "{err}"
    );
    let blob = civs_model::random_blob(7, 4, true).unwrap();
    assert_eq!(blob.len(), MAX_BLOB_LEN);
    std::fs::write(&path, &blob).unwrap();
    assert_eq!(read_within_5_s(&path).unwrap(), blob);
}

#[test]
fn a_missing_file_names_its_path() {
    let err = read_within_5_s(Path::new("/no/such/model.blob")).unwrap_err();
    assert!(
        err.to_string()
            .starts_with("cannot read model blob /no/such/model.blob: "),
        "{err}"
    );
}
