//! What the bag tests share.
// Every test binary compiles this module and uses only part of it.
#![allow(dead_code)]

use std::ops::Deref;
use std::path::{Path, PathBuf};

use egtqc_bag::{BagWriter, WriterOptions};
use tempfile::TempDir;

/// A bag folder path inside a fresh temporary folder; both are deleted when this is dropped,
/// so a failing test leaves nothing behind either. The bag folder itself is not created (the
/// writer creates it). Derefs to the bag folder's path.
pub struct TmpBag {
    /// Keeps the temporary folder alive (and deletes it on drop).
    _root: TempDir,
    path: PathBuf,
}

impl Deref for TmpBag {
    type Target = Path;

    fn deref(&self) -> &Path {
        &self.path
    }
}

impl AsRef<Path> for TmpBag {
    fn as_ref(&self) -> &Path {
        &self.path
    }
}

/// A bag folder path `name` in a temporary folder of its own (see [`TmpBag`]).
pub fn tmp(name: &str) -> TmpBag {
    let root = tempfile::Builder::new()
        .prefix("egtqc-bag-")
        .tempdir()
        .expect("a temporary folder");
    let path = root.path().join(name);
    TmpBag { _root: root, path }
}

/// A writer with 4 KiB chunks, so that a few hundred messages span many chunks: what the
/// recovery tests cut through and the Python readers must stitch together.
pub fn small_chunk_writer(dir: &Path) -> BagWriter {
    BagWriter::create(
        dir,
        WriterOptions {
            chunk_size: 4096,
            ..Default::default()
        },
    )
    .expect("a bag writer in a fresh temp folder")
}
