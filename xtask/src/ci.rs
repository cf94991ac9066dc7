//! `cargo xtask test`: the CI gate (formatting, lints, tests). First runs the default
//! `cargo xtask provision` ([`provision::Parts::Tests`]: libmujoco, the model assets and the
//! test venvs; needs `python3` with pip).

use crate::provision;
use crate::util::{self, Error, Result};

pub fn run_cli(args: &[String]) -> Result<()> {
    if let Some(a) = args.first() {
        return Err(Error::usage(format!("test: unexpected argument `{a}`")));
    }
    run()
}

pub fn run() -> Result<()> {
    provision::run(provision::Parts::Tests)?;

    util::header("cargo fmt --all -- --check");
    util::run(util::cargo().args(["fmt", "--all", "--", "--check"]))?;

    util::header("cargo clippy --workspace --all-targets --release -- -D warnings");
    util::run(util::cargo().args([
        "clippy",
        "--workspace",
        "--all-targets",
        "--release",
        "--",
        "-D",
        "warnings",
    ]))?;

    // The cross-crate tests (tests/) run the node binaries as a user would; cargo only
    // builds a package's binaries for its own tests, so build them all first.
    util::header("cargo build --workspace --release --bins");
    util::run(util::cargo().args(["build", "--workspace", "--release", "--bins"]))?;

    util::header("cargo test --workspace --release");
    util::run(util::cargo().args(["test", "--workspace", "--release"]))?;

    util::header("all checks passed");
    Ok(())
}
