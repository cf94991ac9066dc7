//! What the bag tests share.
// Every test binary compiles this module and uses only part of it.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use egtqc_bag::{BagWriter, WriterOptions};

/// A bag folder path unique to this test process and `name`, removed if a previous run left
/// it behind (the writer creates it; each test removes it when done).
pub fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("egtqc-bag-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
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
