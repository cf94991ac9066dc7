//! colcon for the ROS 2 packages of this repository (part of the default
//! `cargo xtask provision`, after the rclpy venv):
//!
//! - `.cache/venvs/colcon`: colcon-core and its extensions from PyPI, pinned in
//!   `tools/colcon/requirements.txt`. The ROS side of a build (ament_cmake, the rosidl
//!   generators, cmake, ninja) stays in `.cache/venvs/ros`; `tools/colcon/env.bash` puts both
//!   on the paths the way `/opt/ros/<distro>/setup.bash` would.
//! - `COLCON_IGNORE` markers in the cargo target dir, `.cache/` and `runs/`: colcon's
//!   default crawl (`colcon build` with no `--base-paths`, or the repository cloned into a
//!   larger workspace's `src/`) walks every folder below the base path for `package.xml`,
//!   `CMakeLists.txt`, `setup.py`; the target dir has thousands of folders (about 1.3 s of
//!   crawling here) and test scratch space. `.cache/` holds a `package.xml` for every ROS
//!   package of the venv plus the xtask-built `egtqc_msgs` (a duplicate of `msgs/`); colcon
//!   already skips hidden folders, the marker keeps it so for tools that do not. `runs/`
//!   (git-ignored, made here if missing) grows with every training run and sweep, none of
//!   them a package; the run tools only look at its sub-folders, so the marker file is
//!   invisible to them. `tools/colcon/README.md` names `--base-paths msgs egtqc_node
//!   sim_bridge cli`, which does not crawl at all.
//!
//! `tests/tests/colcon.rs` runs `colcon build` with both venvs and checks the install tree.

use std::path::{Path, PathBuf};

use crate::provision::{cache_dir, ensure_venv};
use crate::util::{self, Result};

/// `<root>/.cache/venvs/colcon`.
pub fn venv_dir() -> PathBuf {
    cache_dir().join("venvs").join("colcon")
}

fn requirements_file() -> PathBuf {
    util::root()
        .join("tools")
        .join("colcon")
        .join("requirements.txt")
}

/// What a `COLCON_IGNORE` marker says to whoever opens it.
const MARKER_TEXT: &str = "Written by `cargo xtask provision` (xtask/src/colcon.rs): colcon does \
                           not look for packages below this folder.\n";

/// The folders colcon must not crawl: `.cache/`, cargo's target dir and `runs/`.
fn ignored_dirs() -> Vec<PathBuf> {
    vec![cache_dir(), util::target_dir(), util::root().join("runs")]
}

/// Creates the colcon venv (unless its requirements are unchanged) and the `COLCON_IGNORE`
/// markers; returns the `colcon` executable.
pub fn ensure() -> Result<PathBuf> {
    let requirements = util::read_to_string(&requirements_file())?;
    let python = ensure_venv(&venv_dir(), &requirements)?;
    println!("python: {}", util::rel(&python));
    for dir in ignored_dirs() {
        let marker = write_marker(&dir)?;
        println!("colcon skips {}", util::rel(&marker));
    }
    Ok(venv_dir().join("bin").join("colcon"))
}

/// `<dir>/COLCON_IGNORE` (making `dir` if missing); an existing marker is left as it is.
fn write_marker(dir: &Path) -> Result<PathBuf> {
    util::create_dir_all(dir)?;
    let marker = dir.join("COLCON_IGNORE");
    if !marker.exists() {
        util::write(&marker, MARKER_TEXT)?;
    }
    Ok(marker)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout() {
        assert!(venv_dir().ends_with(".cache/venvs/colcon"));
        let dirs = ignored_dirs();
        assert!(dirs.iter().any(|d| d.ends_with(".cache")));
        assert!(dirs.contains(&util::target_dir()));
        assert!(dirs.contains(&util::root().join("runs")));
        let req = util::read_to_string(&requirements_file()).expect("requirements are readable");
        // Fully pinned: every requirement line names one exact version.
        let pins: Vec<&str> = req
            .lines()
            .map(str::trim)
            .filter(|l| !l.is_empty() && !l.starts_with('#'))
            .collect();
        assert!(pins.iter().all(|l| l.contains("==")), "{pins:?}");
        for pkg in [
            "colcon-core==",
            "colcon-cmake==",
            "colcon-ros==",
            "colcon-bash==",
        ] {
            assert!(pins.iter().any(|l| l.starts_with(pkg)), "{pkg} is pinned");
        }
        assert!(!pins.iter().any(|l| l.starts_with("colcon-cargo")));
    }

    #[test]
    fn markers_are_written_once() {
        let tmp = std::env::temp_dir().join(format!("xtask-colcon-{}", std::process::id()));
        let dir = tmp.join("new");
        let marker = write_marker(&dir).unwrap();
        assert_eq!(std::fs::read_to_string(&marker).unwrap(), MARKER_TEXT);
        std::fs::write(&marker, "mine\n").unwrap();
        write_marker(&dir).unwrap();
        assert_eq!(std::fs::read_to_string(&marker).unwrap(), "mine\n");
        std::fs::remove_dir_all(&tmp).unwrap();
    }
}
