// The run-time search path of libmujoco.so, shared by the build scripts of every package that
// links MuJoCo: `tasks/build.rs` (also used as-is by analysis, bench, fuzz and sim_bridge) and
// `cli/build.rs` (which has other work too; a package has one build script), each of which
// `include!`s this file and calls `rpath(CARGO_MANIFEST_DIR)`.
//
// mujoco-rs links against `$MUJOCO_DYNAMIC_LINK_DIR/libmujoco.so` but adds no rpath.
// `.cargo/config.toml` sets that variable to `<root>/.cache/mujoco/3.17.0/lib`, filled by
// `cargo xtask provision`; the fallback below is the same folder.

/// Embeds the folder of the provisioned `libmujoco.so` as the rpath of the package's binaries,
/// tests and benches (`manifest`: the package's folder, one level below the workspace root).
fn rpath(manifest: &std::path::Path) {
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    let dir = match std::env::var_os("MUJOCO_DYNAMIC_LINK_DIR") {
        Some(dir) if !dir.is_empty() => std::path::PathBuf::from(dir),
        _ => manifest
            .parent()
            .expect("the crates using this build script live one level below the workspace root")
            .join(".cache/mujoco/3.17.0/lib"),
    };
    let target_os = std::env::var("CARGO_CFG_TARGET_OS").unwrap_or_default();
    if target_os == "linux" {
        println!(
            "cargo::rerun-if-changed={}",
            dir.join("libmujoco.so").display()
        );
        if !dir.join("libmujoco.so").is_file() {
            panic!(
                "{} has no libmujoco.so: run `cargo xtask provision` (it downloads MuJoCo \
                 3.17.0 into .cache/), or point MUJOCO_DYNAMIC_LINK_DIR at a MuJoCo 3.17.0 lib/ folder",
                dir.display()
            );
        }
        println!("cargo::rustc-link-arg=-Wl,-rpath,{}", dir.display());
    }
}
