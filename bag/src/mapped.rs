//! The `.mcap` file as a read-only memory map: the readers index and decode it in place, so
//! opening a bag costs its summary, not its size, and iterating holds one chunk at a time.
//!
//! This is the crate's only `unsafe`: mapping the file, and handing back the pages of a
//! chunk once it is decoded.
#![allow(unsafe_code)]

use std::fs::File;
use std::ops::Range;
use std::path::Path;

/// A mapped file (an empty one maps nothing).
#[derive(Default)]
pub(crate) struct MappedFile {
    map: Option<memmap2::Mmap>,
}

impl MappedFile {
    /// Maps the whole of `path` read-only.
    pub(crate) fn open(path: &Path) -> std::io::Result<Self> {
        let file = File::open(path)?;
        if file.metadata()?.len() == 0 {
            return Ok(Self { map: None });
        }
        // SAFETY: the map is only sound while nobody changes the file's bytes under it: Rust
        // treats the slice it hands out as immutable. We rely on bags being immutable once
        // written: `BagWriter` creates a new `.mcap` in an empty folder (it never truncates or
        // reopens an existing bag), only appends to it, and seeks back only to patch the
        // header of the chunk it is closing (the mcap crate's chunk writer); a finished bag is
        // never touched again. A reader that maps a bag still being recorded sees the length
        // the file had at open time (later appends are simply not seen) and at worst a chunk
        // whose header is patched meanwhile, which fails its checks like any damaged chunk and
        // is reported, not trusted.
        // If another process truncates the file while it is mapped, touching a page past the
        // new end raises SIGBUS and kills this process (nothing is silently misread); if one
        // rewrites bytes in place, chunks read afterwards may fail their CRC and be reported
        // lost, or decode the new bytes. Do not edit or truncate a bag a reader has open.
        let map = unsafe { memmap2::Mmap::map(&file)? };
        Ok(Self { map: Some(map) })
    }

    /// The file's bytes.
    pub(crate) fn bytes(&self) -> &[u8] {
        self.map.as_deref().unwrap_or(&[])
    }

    /// Drops the pages of `range` from this process's resident set once they are decoded,
    /// so iterating a large bag does not keep every page it touched mapped in (they stay in
    /// the page cache, and are read back from it if touched again). Best effort: a failure
    /// only leaves the pages resident.
    pub(crate) fn release(&self, range: Range<usize>) {
        #[cfg(target_os = "linux")]
        if let Some(map) = &self.map {
            let end = range.end.min(map.len());
            if range.start < end {
                // SAFETY: MADV_DONTNEED on a read-only shared file mapping only unmaps the
                // pages; the next access faults them back in from the file, with the same
                // bytes as long as the file is not modified (the assumption of `open` above).
                // So slices borrowed from `bytes()` keep reading what they read before.
                let _ = unsafe {
                    map.unchecked_advise_range(
                        memmap2::UncheckedAdvice::DontNeed,
                        range.start,
                        end - range.start,
                    )
                };
            }
        }
        #[cfg(not(target_os = "linux"))]
        let _ = range;
    }
}
