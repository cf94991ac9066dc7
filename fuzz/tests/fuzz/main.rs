//! Fuzzing every decoder a stranger can feed egtqc, from real valid inputs (see the
//! `egtqc_fuzz` crate docs for the engine): CDR of every message and service half the nodes
//! and the bag tools decode, typed and schema-driven; MCAP records, chunks and whole bags
//! (indexed and recovered); rosbag2 metadata.yaml; checkpoints (meta.json and both
//! safetensors files); TOML run files; launch YAML, `--ros-args` and params files; robot files; the
//! init-state and action files of `egtqc env rollout`.
//!
//! Each target runs `EGTQC_FUZZ_CASES` cases (default 10 000) and fails on a panic, or on a
//! case whose largest allocation or live-bytes peak exceeds its limit, measured by the
//! counting allocator below. `cargo xtask fuzz --cases N` runs long campaigns.

#[global_allocator]
static ALLOC: egtqc_fuzz::alloc::Counting = egtqc_fuzz::alloc::Counting;

mod bag;
mod cdr;
mod checkpoint;
mod env;
mod launch;
mod robot;
mod run_config;

/// A scratch folder on tmpfs when there is one: the file-based targets write every case.
pub fn scratch(name: &str) -> tempfile::TempDir {
    let builder = tempfile::Builder::new()
        .prefix(&format!("egtqc-fuzz-{name}-"))
        .tempdir_in("/dev/shm");
    builder.unwrap_or_else(|_| tempfile::tempdir().unwrap())
}

/// The counting allocator is this binary's: otherwise no allocation check would run.
#[test]
fn allocations_are_measured() {
    assert!(egtqc_fuzz::alloc::installed());
    let armed = egtqc_fuzz::alloc::Armed::new();
    let v = std::hint::black_box(vec![0u8; 3 << 20]);
    let usage = armed.finish();
    drop(v);
    assert!(usage.largest >= 3 << 20, "{usage:?}");
    assert!(usage.peak >= 3 << 20, "{usage:?}");
}
