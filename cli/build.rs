//! The `egtqc` binary's build script: the commit it is built from, for the provenance each run
//! records (`egtqc_core::trainer::Provenance`), and the run-time search path of libmujoco.so.
//!
//! **Commit.** `EGTQC_COMMIT` is `git rev-parse --short=12 HEAD`, with `-dirty` appended when
//! `git status --porcelain --untracked-files=no` lists changes (a run trained from edited
//! sources cannot be rebuilt from its commit alone); it is left unset where git or the
//! repository is missing (a source tarball), and the binary then says `unknown`. The script
//! reruns when HEAD moves (the HEAD file and the ref it points to) and when a source of the
//! binary changes — the `src/` and `Cargo.toml` of this package and of every workspace crate it
//! is built from, found through their `path = "…"` dependencies. A source change rebuilds the
//! binary anyway, so the only extra work is two git calls, and the `-dirty` mark follows edits
//! rather than only commits. Edits elsewhere in the working tree (another package, a doc) mark
//! the binary dirty only once its own sources change or HEAD moves.
//!
//! **Run-time search path.** `tasks/build_rpath.rs`, included: what every package that links
//! MuJoCo embeds.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::Command;

fn main() {
    let manifest = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    commit(&manifest);
    rpath(&manifest);
}

/// `git -C <dir> ARGS`'s trimmed stdout, or `None` when git is missing or fails.
fn git(dir: &Path, args: &[&str]) -> Option<String> {
    let out = Command::new("git")
        .arg("-C")
        .arg(dir)
        .args(args)
        .output()
        .ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

/// Sets `EGTQC_COMMIT` and the rerun triggers.
fn commit(manifest: &Path) {
    for dir in sources(manifest) {
        println!("cargo::rerun-if-changed={}", dir.join("src").display());
        println!(
            "cargo::rerun-if-changed={}",
            dir.join("Cargo.toml").display()
        );
    }
    println!("cargo::rerun-if-changed=build.rs");
    println!("cargo::rerun-if-changed=../tasks/build_rpath.rs");
    let Some(head) = git(manifest, &["rev-parse", "--short=12", "HEAD"]) else {
        return;
    };
    // `--git-path` resolves linked worktrees; the paths it prints are relative to `-C`.
    let git_path =
        |p: &str| git(manifest, &["rev-parse", "--git-path", p]).map(|g| manifest.join(g));
    if let Some(path) = git_path("HEAD") {
        println!("cargo::rerun-if-changed={}", path.display());
    }
    if let Some(path) = git(manifest, &["symbolic-ref", "-q", "HEAD"])
        .and_then(|r| git_path(&r))
        .filter(|p| p.is_file())
    {
        // A ref only in packed-refs has no file of its own; HEAD's file then still moves.
        println!("cargo::rerun-if-changed={}", path.display());
    }
    let dirty = git(manifest, &["status", "--porcelain", "--untracked-files=no"])
        .is_some_and(|s| !s.is_empty());
    let suffix = if dirty { "-dirty" } else { "" };
    println!("cargo::rustc-env=EGTQC_COMMIT={head}{suffix}");
}

/// This package's folder and those of the workspace crates it depends on through
/// `path = "…"` entries of their Cargo.toml files, transitively.
fn sources(manifest: &Path) -> BTreeSet<PathBuf> {
    let mut seen = BTreeSet::new();
    let mut todo = vec![manifest.to_path_buf()];
    while let Some(dir) = todo.pop() {
        let Ok(dir) = dir.canonicalize() else {
            continue;
        };
        if !seen.insert(dir.clone()) {
            continue;
        }
        let text = std::fs::read_to_string(dir.join("Cargo.toml")).unwrap_or_default();
        for line in text.lines().filter(|l| l.contains('{')) {
            if let Some(rest) = line.split("path = \"").nth(1) {
                if let Some(rel) = rest.split('"').next() {
                    todo.push(dir.join(rel));
                }
            }
        }
    }
    seen
}

include!("../tasks/build_rpath.rs");
