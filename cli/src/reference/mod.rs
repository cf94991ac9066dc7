//! The book's reference pages (`docs/book/src/reference/`), generated from the code they
//! describe, and their drift tests.
//!
//! Here because `egtqc` is the crate that can see everything the pages describe: its own
//! command tree, and (as dev-dependencies) the node crates' parameters, topics and command
//! lines, the run-file types of `egtqc_core` and the robot-file parser of `egtqc_robot`.
//! Each page has one module that renders it and one test that compares it with the committed
//! file; with `EGTQC_WRITE_REFERENCE=1` (what `cargo xtask reference` sets) the test writes
//! the page instead. So a renamed flag, a new parameter or run-file key shows up as a failing
//! test until the page is regenerated, and no page is typed by hand.

mod cli_page;
mod markdown;
mod parameters;
mod robot_file;
mod run_file;
mod topics;

use std::path::PathBuf;

/// The variable that makes the tests write the pages (xtask's `reference::WRITE_ENV`).
const WRITE_ENV: &str = "EGTQC_WRITE_REFERENCE";

/// Where the page `name` is committed.
fn page_path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../docs/book/src/reference")
        .join(name)
}

/// Writes the page with [`WRITE_ENV`] set; otherwise fails, with the first differing line,
/// unless the committed page is `generated`.
fn check_page(name: &str, generated: &str) {
    let path = page_path(name);
    if std::env::var_os(WRITE_ENV).is_some_and(|v| !v.is_empty() && v != "0") {
        std::fs::write(&path, generated)
            .unwrap_or_else(|e| panic!("could not write {}: {e}", path.display()));
        return;
    }
    let committed = std::fs::read_to_string(&path).unwrap_or_default();
    if committed == generated {
        return;
    }
    let line = committed
        .lines()
        .zip(generated.lines())
        .position(|(a, b)| a != b)
        .unwrap_or_else(|| committed.lines().count().min(generated.lines().count()));
    panic!(
        "docs/book/src/reference/{name} is not what the code generates (first difference at \
         line {}: committed {:?}, generated {:?}); regenerate it with `cargo xtask reference` \
         and commit it",
        line + 1,
        committed.lines().nth(line).unwrap_or("<end>"),
        generated.lines().nth(line).unwrap_or("<end>"),
    );
}

#[test]
fn cli_md() {
    check_page("cli.md", &cli_page::render());
}

#[test]
fn parameters_md() {
    check_page("parameters.md", &parameters::render());
}

#[test]
fn topics_md() {
    check_page("topics.md", &topics::render());
}

#[test]
fn run_file_md() {
    check_page("run-file.md", &run_file::render());
}

#[test]
fn robot_file_md() {
    check_page("robot-file.md", &robot_file::render());
}
