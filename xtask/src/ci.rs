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

/// DDS Security (`ROS_SECURITY_*`, `egtqc security`) is off in a plain build (it adds
/// OpenSSL, ring and an x509 stack); the gate builds, lints and tests it, and the node
/// binaries the cross-crate tests run carry it (tests/tests/security.rs needs them so).
const SECURITY_FEATURES: &str = "egtqc_cli/security,egtqc_node/security,sim_bridge/security,\
                                 egtqc_bag_dds/security,egtqc_tests/security";

pub fn run() -> Result<()> {
    provision::run(provision::Parts::Tests)?;

    util::header("cargo fmt --all -- --check");
    util::run(util::cargo().args(["fmt", "--all", "--", "--check"]))?;

    util::header("cargo clippy --workspace --all-targets --release --features … -- -D warnings");
    util::run(util::cargo().args([
        "clippy",
        "--workspace",
        "--all-targets",
        "--release",
        "--features",
        SECURITY_FEATURES,
        "--",
        "-D",
        "warnings",
    ]))?;

    // The book: mdBook builds it, and every link of it and of the top-level markdown must
    // resolve (a few seconds; the reference pages' drift tests are part of `cargo test`).
    util::header("cargo xtask book");
    crate::book::build()?;

    // The cross-crate tests (tests/) run the node binaries as a user would; cargo only
    // builds a package's binaries for its own tests, so build them all first.
    util::header("cargo build --workspace --release --bins --features …");
    util::run(util::cargo().args([
        "build",
        "--workspace",
        "--release",
        "--bins",
        "--features",
        SECURITY_FEATURES,
    ]))?;

    util::header("cargo test --workspace --release --features …");
    util::run(util::cargo().args([
        "test",
        "--workspace",
        "--release",
        "--features",
        SECURITY_FEATURES,
    ]))?;

    // A plain build must refuse ROS_SECURITY_ENABLE=true rather than run unsecured: that
    // path only exists without the feature, so check it on its own.
    util::header("cargo test --release -p egtqc_ros --lib (without DDS Security)");
    util::run(util::cargo().args(["test", "--release", "-p", "egtqc_ros", "--lib"]))?;

    util::header("all checks passed");
    Ok(())
}
