//! The repository as a colcon workspace (issue 16): `colcon build` of the four ROS 2 packages
//! (egtqc_msgs, egtqc_node, sim_bridge, egtqc) into a temporary build/install base, exactly as
//! tools/colcon/README.md tells a user (`source tools/colcon/env.bash`, `colcon build
//! --base-paths ...`), reusing the cargo target dir this test was built in; then the install
//! tree as ROS 2 tools see it: `tools/colcon/check_install.py` (ament_index_python from the
//! rclpy venv) after `source <install>/setup.bash`, an installed node's `--help`, and
//! `egtqc launch --dry-run` of an installed launch file finding the nodes at
//! `<prefix>/lib/<pkg>/<exec>`.
//!
//! First `colcon list` in the repository root must find exactly these four packages (the
//! default crawl stays out of the target dir, `.cache/` and `runs/`); then it runs `cargo build
//! --release --locked --bins -p egtqc_node -p sim_bridge -p egtqc_cli` itself (the command the
//! packages share, a no-op after `cargo xtask test`'s build), and requires colcon's cargo steps
//! to compile nothing. colcon's build, install and log bases are in a temporary folder; the
//! test fails if it leaves `build/`, `install/` or `log/` in the repository.
//!
//! Needs `cargo xtask provision` (the ros and colcon venvs). Costs about a minute on two idle
//! cores, two on a loaded box; about three quarters of it is the egtqc_msgs rosidl build
//! (cmake configure, then C/C++ for the generated interfaces and their typesupports), which
//! no cargo reuse can skip.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use egtqc_tests::nodes::scratch;
use egtqc_tests::workspace_root;
use serde_json::Value;

/// Variables a caller's shell may hold that would change what colcon, cmake or Python find.
const SCRUBBED: &[&str] = &[
    "AMENT_PREFIX_PATH",
    "CMAKE_PREFIX_PATH",
    "COLCON_PREFIX_PATH",
    "COLCON_DEFAULTS_FILE",
    "COLCON_LOG_PATH",
    "PYTHONPATH",
    "PYTHONHOME",
    "VIRTUAL_ENV",
    "ROS_DISTRO",
    "CMAKE_GENERATOR",
];

/// The four packages and, for the three with one, the executable each installs.
const PACKAGES: [&str; 4] = ["egtqc_msgs", "egtqc_node", "sim_bridge", "egtqc"];

/// The target dir this test runs from (`<target>/release/deps/colcon-…`).
fn target_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    exe.ancestors()
        .nth(3)
        .expect("<target>/<profile>/deps/<test>")
        .to_path_buf()
}

/// `bash -c SCRIPT` in the workspace root with a clean ROS environment; `SCRIPT` sees
/// `$B` (build base), `$I` (install base), `$L` (log base).
fn bash(root: &Path, scratch: &Path, script: &str) -> Command {
    let mut c = Command::new("bash");
    c.arg("-c").arg(script).current_dir(root);
    for name in SCRUBBED {
        c.env_remove(name);
    }
    c.env("B", scratch.join("build"))
        .env("I", scratch.join("install"))
        .env("L", scratch.join("log"))
        // No user-level colcon defaults or mixins.
        .env("COLCON_HOME", scratch.join("colcon_home"))
        .env("CARGO_TARGET_DIR", target_dir())
        .env("PYTHONDONTWRITEBYTECODE", "1");
    c
}

/// Runs `c`, returns stdout; panics with both streams when it fails.
fn run(mut c: Command, what: &str) -> String {
    let out = c
        .output()
        .unwrap_or_else(|e| panic!("{what}: cannot start bash: {e}"));
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(
        out.status.success(),
        "{what} failed ({}):\n--- stdout\n{}\n--- stderr\n{}",
        out.status,
        tail(&stdout, 12_000),
        tail(&stderr, 12_000)
    );
    stdout
}

fn tail(text: &str, max: usize) -> &str {
    let start = text.len().saturating_sub(max);
    let start = (start..text.len())
        .find(|&i| text.is_char_boundary(i))
        .unwrap_or(text.len());
    &text[start..]
}

/// `Compiling …` lines cargo printed in the colcon logs: what the cargo steps rebuilt.
fn compiled_crates(log_base: &Path) -> Vec<String> {
    let mut lines = Vec::new();
    for pkg in ["egtqc_node", "sim_bridge", "egtqc"] {
        let log = log_base
            .join("latest_build")
            .join(pkg)
            .join("stdout_stderr.log");
        let text = std::fs::read_to_string(&log)
            .unwrap_or_else(|e| panic!("colcon log {}: {e}", log.display()));
        lines.extend(
            text.lines()
                .map(str::trim)
                .filter(|l| l.starts_with("Compiling "))
                .map(|l| format!("{pkg}: {l}")),
        );
    }
    lines
}

/// The workspace folders a `colcon build` in the repository root would write; the test's
/// build must leave them alone (its bases are in a temporary folder).
const ROOT_BASES: [&str; 3] = ["build", "install", "log"];

#[test]
fn colcon_build_installs_the_ros_packages_where_ros2_looks() {
    let root = workspace_root();
    for venv in ["ros", "colcon"] {
        let python = root.join(".cache/venvs").join(venv).join("bin/python");
        assert!(
            python.is_file(),
            "{} is missing: run `cargo xtask provision`",
            python.display()
        );
    }
    let tmp = scratch("colcon");
    let dir = tmp.path();
    let install = dir.join("install");
    let root_bases_before: Vec<bool> = ROOT_BASES.iter().map(|b| root.join(b).exists()).collect();

    crawl_finds_only_the_ros_packages(&root, dir);
    cargo_build_beforehand(&root);
    let compiled = colcon_build(&root, dir, COLCON_BUILD, &PACKAGES);
    if !compiled.is_empty() {
        // Sources edited while the test ran (a shared checkout) look the same as a colcon
        // cargo step that builds differently from the command by hand. Tell them apart:
        // build by hand again, then colcon's cargo packages again; with the same target dir,
        // profile, features and environment the second colcon build finds everything fresh.
        eprintln!(
            "colcon's cargo steps compiled {} crate(s); building by hand and with colcon again",
            compiled.len()
        );
        cargo_build_beforehand(&root);
        let again = colcon_build(&root, dir, COLCON_REBUILD, &PACKAGES[1..]);
        assert!(
            again.is_empty(),
            "colcon's cargo steps rebuilt what `cargo build` had built (the target dir, the \
             feature set or the environment differs):\n{}\nbefore that, the first build \
             compiled:\n{}",
            again.join("\n"),
            compiled.join("\n")
        );
    }
    for (base, existed) in ROOT_BASES.iter().zip(root_bases_before) {
        assert!(
            existed || !root.join(base).exists(),
            "the test's colcon build wrote {} into the repository",
            root.join(base).display()
        );
    }

    let start = Instant::now();
    check_install_tree(&root, dir, &install);
    check_installed_executables(&root, dir, &install);
    eprintln!("install checks: {:.1} s", start.elapsed().as_secs_f64());
}

/// `colcon list` in the repository root, with colcon's default crawl (no `--base-paths`):
/// exactly the four packages, so the `COLCON_IGNORE` markers of `cargo xtask provision` keep
/// it out of the target dir, `.cache/` and `runs/`, and nothing else in the tree looks like a
/// package (a stray CMakeLists.txt or setup.py would be built by a plain `colcon build`).
fn crawl_finds_only_the_ros_packages(root: &Path, dir: &Path) {
    let start = Instant::now();
    let list = run(
        bash(
            root,
            dir,
            "set -e; source tools/colcon/env.bash; colcon --log-base \"$L\" list --names-only",
        ),
        "colcon list",
    );
    let mut found: Vec<&str> = list
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect();
    found.sort_unstable();
    let mut wanted = PACKAGES.to_vec();
    wanted.sort_unstable();
    assert_eq!(found, wanted, "colcon's crawl of {}", root.display());
    eprintln!("colcon list: {:.1} s", start.elapsed().as_secs_f64());
}

/// The binaries built by hand first (a no-op after `cargo xtask test`'s build), so the colcon
/// build must find them fresh.
fn cargo_build_beforehand(root: &Path) {
    let start = Instant::now();
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let mut prebuild = Command::new(cargo);
    prebuild
        .args(["build", "--release", "--locked", "--bins"])
        .args(["-p", "egtqc_node", "-p", "sim_bridge", "-p", "egtqc_cli"])
        .current_dir(root)
        .env("CARGO_TARGET_DIR", target_dir());
    let status = prebuild.status().expect("cargo runs");
    assert!(
        status.success(),
        "cargo build of the ROS binaries: {status}"
    );
    eprintln!(
        "cargo build beforehand: {:.1} s",
        start.elapsed().as_secs_f64()
    );
}

/// The build, as tools/colcon/README.md has it.
const COLCON_BUILD: &str = "set -e; source tools/colcon/env.bash; \
     colcon --log-base \"$L\" build --base-paths msgs egtqc_node sim_bridge cli \
     --build-base \"$B\" --install-base \"$I\" --event-handlers console_direct-";

/// The cargo packages again, in the same build and install bases (egtqc_msgs is built).
const COLCON_REBUILD: &str = "set -e; source tools/colcon/env.bash; \
     colcon --log-base \"$L\" build --base-paths msgs egtqc_node sim_bridge cli \
     --packages-select egtqc_node sim_bridge egtqc \
     --build-base \"$B\" --install-base \"$I\" --event-handlers console_direct-";

/// Runs the colcon build `script`, which builds `packages`; returns the crates its cargo
/// steps compiled.
fn colcon_build(root: &Path, dir: &Path, script: &str, packages: &[&str]) -> Vec<String> {
    let start = Instant::now();
    let build = run(bash(root, dir, script), "colcon build");
    let build_s = start.elapsed().as_secs_f64();
    let finished: Vec<&str> = build
        .lines()
        .filter(|l| l.starts_with("Finished <<< "))
        .collect();
    for pkg in packages {
        assert!(
            finished
                .iter()
                .any(|l| l.starts_with(&format!("Finished <<< {pkg} "))),
            "colcon did not build {pkg}:\n{build}"
        );
    }
    let compiled = compiled_crates(&dir.join("log"));
    eprintln!(
        "colcon build: {build_s:.1} s ({}), its cargo steps compiled {} crate(s)",
        finished.join(", "),
        compiled.len()
    );
    compiled
}

/// The install tree through ament_index_python, after sourcing it.
fn check_install_tree(root: &Path, dir: &Path, install: &Path) {
    let check = run(
        bash(
            root,
            dir,
            "set -e; source tools/colcon/env.bash; source \"$I/setup.bash\"; \
             python tools/colcon/check_install.py \"$I\" launch_configs/*.launch.yaml",
        ),
        "check_install.py",
    );
    let report: Value = serde_json::from_str(check.trim())
        .unwrap_or_else(|e| panic!("check_install.py printed no JSON ({e}):\n{check}"));
    for pkg in PACKAGES {
        // The default (isolated) layout: one prefix per package.
        assert_eq!(
            report["prefixes"][pkg].as_str().map(PathBuf::from),
            Some(install.join(pkg)),
            "{report}"
        );
    }
    for (key, path) in [
        (
            "egtqc_node/egtqc_node",
            "egtqc_node/lib/egtqc_node/egtqc_node",
        ),
        (
            "sim_bridge/sim_bridge",
            "sim_bridge/lib/sim_bridge/sim_bridge",
        ),
        ("egtqc/egtqc", "egtqc/lib/egtqc/egtqc"),
    ] {
        assert_eq!(
            report["executables"][key].as_str().map(PathBuf::from),
            Some(install.join(path)),
            "{report}"
        );
    }
    assert_eq!(
        report["launch_nodes"]["system.launch.yaml"],
        serde_json::json!(["sim_bridge/sim_bridge", "egtqc_node/egtqc_node"]),
        "{report}"
    );
    assert!(
        report["observation_fields"]
            .as_array()
            .is_some_and(|f| f.iter().any(|f| f == "desired_goal")),
        "{report}"
    );
}

/// An installed node runs; the installed `egtqc launch` (on `PATH` once the install is
/// sourced) finds the installed nodes at `<prefix>/lib/<pkg>/<exec>`.
fn check_installed_executables(root: &Path, dir: &Path, install: &Path) {
    let help = run(
        bash(
            root,
            dir,
            "\"$I/egtqc_node/lib/egtqc_node/egtqc_node\" --help",
        ),
        "egtqc_node --help",
    );
    assert!(help.contains("--checkpoint"), "{help}");
    let plan = run(
        bash(
            root,
            dir,
            "set -e; source tools/colcon/env.bash; source \"$I/setup.bash\"; \
             command -v egtqc; \
             egtqc launch \"$I/egtqc/share/egtqc/launch/system.launch.yaml\" checkpoint:=ck \
             --dry-run",
        ),
        "egtqc launch --dry-run",
    );
    assert!(
        plan.lines()
            .next()
            .is_some_and(|l| Path::new(l) == install.join("egtqc/bin/egtqc")),
        "sourcing the install puts bin/egtqc on PATH:\n{plan}"
    );
    for exe in [
        "sim_bridge/lib/sim_bridge/sim_bridge",
        "egtqc_node/lib/egtqc_node/egtqc_node",
    ] {
        let path = install.join(exe).display().to_string();
        assert!(
            plan.lines().any(|l| l.contains(&format!("] {path} "))),
            "egtqc launch runs {path}:\n{plan}"
        );
    }
}
