//! Embeds the folder of the provisioned `libmujoco.so` as the run-time search path (rpath) of
//! this package's binaries, tests and benches, so they run without `LD_LIBRARY_PATH`.
//!
//! mujoco-rs links against `$MUJOCO_DYNAMIC_LINK_DIR/libmujoco.so` but adds no rpath.
//! `.cargo/config.toml` sets that variable to `<root>/.cache/mujoco/3.17.0/lib`, filled by
//! `cargo xtask provision`; the fallback below is the same folder.

use std::path::{Path, PathBuf};

fn main() {
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    let dir = match std::env::var_os("MUJOCO_DYNAMIC_LINK_DIR") {
        Some(dir) if !dir.is_empty() => PathBuf::from(dir),
        _ => Path::new(env!("CARGO_MANIFEST_DIR"))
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
