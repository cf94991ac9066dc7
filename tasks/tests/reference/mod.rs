//! Runs a Python reference script (`tools/parity/<family>/reference.py`) in the reference venv
//! and hands out the trajectories it records, so that the parity tests compare the Rust tasks
//! against dm_control / Gymnasium-Robotics as they run, not against stored numbers.
//!
//! The venv is `.cache/venvs/parity` (pinned by `tools/parity/requirements.txt`), which
//! `cargo xtask provision` — and so `cargo xtask test` — creates; `EGTQC_PARITY_PYTHON`
//! names another interpreter. Each test binary runs its script once, for all tasks, into
//! cargo's per-target scratch directory; the tests of that binary then share the output.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The reference interpreter; panics with the fix when it is missing.
fn python() -> PathBuf {
    if let Some(p) = std::env::var_os("EGTQC_PARITY_PYTHON") {
        return PathBuf::from(p);
    }
    let python = root().join(".cache/venvs/parity/bin/python");
    assert!(
        python.exists(),
        "{} is missing: run `cargo xtask provision` (it creates the reference venv from \
         tools/parity/requirements.txt)",
        python.display()
    );
    python
}

/// Runs `tools/parity/<family>/reference.py --out DIR` once per test binary and returns DIR,
/// which holds `<task>.json` for every task of the family.
///
/// # Panics
/// If the interpreter is missing or the script fails (its stderr is in the message): a parity
/// test without its reference has nothing to compare with.
pub fn trajectories(family: &str) -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let out = Path::new(env!("CARGO_TARGET_TMPDIR"))
            .join("parity")
            .join(family);
        let _ = std::fs::remove_dir_all(&out);
        std::fs::create_dir_all(&out).unwrap_or_else(|e| panic!("{}: {e}", out.display()));
        let script = root()
            .join("tools/parity")
            .join(family)
            .join("reference.py");
        let python = python();
        let started = std::time::Instant::now();
        let run = Command::new(&python)
            .arg(&script)
            .arg("--out")
            .arg(&out)
            // dm_control picks an OpenGL backend on import unless told not to render.
            .env("MUJOCO_GL", "disable")
            .output()
            .unwrap_or_else(|e| panic!("could not start {}: {e}", python.display()));
        assert!(
            run.status.success(),
            "{} {} failed ({}):\n{}",
            python.display(),
            script.display(),
            run.status,
            String::from_utf8_lossy(&run.stderr)
        );
        eprintln!(
            "{family} reference recorded in {:.1} s:\n{}",
            started.elapsed().as_secs_f64(),
            String::from_utf8_lossy(&run.stdout)
        );
        out
    })
}

/// The text of `<task>.json` from [`trajectories`].
pub fn read(family: &str, task: &str) -> String {
    let path = trajectories(family).join(format!("{task}.json"));
    std::fs::read_to_string(&path).unwrap_or_else(|e| {
        panic!(
            "{}: {e} (the reference script did not record `{task}`)",
            path.display()
        )
    })
}
