//! What the tests of the `egtqc` binary share.

use std::process::{Command, Output};

/// Runs the `egtqc` binary of this package with `args`, its log at `warn`, and collects its
/// output.
pub fn egtqc(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_egtqc"))
        .args(args)
        .env("RUST_LOG", "warn")
        .output()
        .expect("egtqc runs")
}
