//! Embeds the folder of the provisioned `libmujoco.so` as the run-time search path (rpath) of
//! this package's binaries, tests and benches, so they run without `LD_LIBRARY_PATH`
//! (`build_rpath.rs` says how).

include!("build_rpath.rs");

fn main() {
    rpath(std::path::Path::new(env!("CARGO_MANIFEST_DIR")));
    // The packages that use this script as theirs (analysis, bench, ...) sit beside tasks/.
    println!(
        "cargo::rerun-if-changed={}/../tasks/build_rpath.rs",
        env!("CARGO_MANIFEST_DIR")
    );
}
