//! Reading a model blob file, bounded: one reader for `civs`, `civs-obu`, `civs-model` and the
//! benchmarks.
//!
//! A blob is one of two lengths (`firmware/src/qnet/FORMAT.md`: 306 888 bytes int8 only,
//! 1 493 328 with the f32 section), so nothing longer than [`MAX_BLOB_LEN`] is read: a path to
//! `/dev/zero` or a huge file is refused instead of filling memory. Only regular files (or
//! symbolic links to them) are opened: a FIFO would block the open until some writer came, a
//! device or a directory is no blob. Whether the bytes are a valid blob is the firmware loader's
//! check (`Plan::from_blob`), not this reader's.

use std::io::Read;
use std::path::{Path, PathBuf};

use civs_firmware::qnet::format::{BLOB_LEN_INT8, BLOB_LEN_WITH_FLOAT};

/// The longest valid blob, bytes: the larger of the two lengths the format allows.
pub const MAX_BLOB_LEN: usize = if BLOB_LEN_WITH_FLOAT > BLOB_LEN_INT8 {
    BLOB_LEN_WITH_FLOAT
} else {
    BLOB_LEN_INT8
};

/// Why a blob file was not read.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BlobFileError {
    /// The path is not a regular file.
    #[error(
        "model blob {path}: is {kind}, not a regular file; give the path of a .blob file \
         (civs-model writes them)"
    )]
    NotRegular {
        /// The path.
        path: PathBuf,
        /// What it is ("a FIFO", "a directory", …).
        kind: &'static str,
    },
    /// The file is longer than any valid blob.
    #[error(
        "model blob {path}: {found} bytes, more than the {max} bytes of the largest valid blob \
         (format version 1: {int8} bytes int8 only, {max} with the f32 section); not a model blob"
    )]
    TooLong {
        /// The path.
        path: PathBuf,
        /// Bytes found (at least `max + 1`: reading stops there).
        found: u64,
        /// [`MAX_BLOB_LEN`].
        max: usize,
        /// The int8-only length.
        int8: usize,
    },
    /// Opening or reading failed.
    #[error("cannot read model blob {path}: {source}")]
    Io {
        /// The path.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
}

/// What a file that is not regular is, for the message.
fn kind_of(file_type: std::fs::FileType) -> &'static str {
    use std::os::unix::fs::FileTypeExt;
    if file_type.is_dir() {
        "a directory"
    } else if file_type.is_fifo() {
        "a FIFO (named pipe)"
    } else if file_type.is_char_device() {
        "a character device"
    } else if file_type.is_block_device() {
        "a block device"
    } else if file_type.is_socket() {
        "a socket"
    } else {
        "not a regular file"
    }
}

/// Read the model blob at `path`: a regular file of at most [`MAX_BLOB_LEN`] bytes.
pub fn read_blob_file(path: &Path) -> Result<Vec<u8>, BlobFileError> {
    let io = |source| BlobFileError::Io {
        path: path.to_path_buf(),
        source,
    };
    let too_long = |found| BlobFileError::TooLong {
        path: path.to_path_buf(),
        found,
        max: MAX_BLOB_LEN,
        int8: BLOB_LEN_INT8,
    };
    // Asked before opening: opening a FIFO blocks until a writer opens it.
    let meta = std::fs::metadata(path).map_err(io)?;
    if !meta.is_file() {
        return Err(BlobFileError::NotRegular {
            path: path.to_path_buf(),
            kind: kind_of(meta.file_type()),
        });
    }
    let file = std::fs::File::open(path).map_err(io)?;
    // Asked again of what was opened, in case the path was replaced meanwhile.
    let opened = file.metadata().map_err(io)?;
    if !opened.is_file() {
        return Err(BlobFileError::NotRegular {
            path: path.to_path_buf(),
            kind: kind_of(opened.file_type()),
        });
    }
    if opened.len() > MAX_BLOB_LEN as u64 {
        return Err(too_long(opened.len()));
    }
    // The length may still grow while it is read: never more than one byte past the bound.
    let mut bytes = Vec::with_capacity(opened.len() as usize);
    file.take(MAX_BLOB_LEN as u64 + 1)
        .read_to_end(&mut bytes)
        .map_err(io)?;
    if bytes.len() > MAX_BLOB_LEN {
        return Err(too_long(bytes.len() as u64));
    }
    Ok(bytes)
}
