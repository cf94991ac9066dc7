//! `cargo xtask reference`: regenerates the book's reference pages from the code.
//!
//! The pages (`docs/book/src/reference/{cli,parameters,topics,run-file,robot-file}.md`) are
//! written by the drift tests of `egtqc`'s `reference` module (`cli/src/reference/`), which
//! can see every crate they describe: the command-line tree, the nodes' parameters, topics
//! and services, the run-file and robot-file types. Run as plain tests they fail when a
//! committed page differs from what the code generates; with [`WRITE_ENV`] set they write the
//! pages instead. xtask only runs them (it links none of those crates).

use crate::util::{self, Error, Result};

/// The variable that makes the drift tests write the pages instead of comparing them.
pub const WRITE_ENV: &str = "EGTQC_WRITE_REFERENCE";

/// `cargo xtask reference`: takes no arguments.
pub fn run_cli(args: &[String]) -> Result<()> {
    if let Some(a) = args.first() {
        return Err(Error::usage(format!(
            "reference: unexpected argument `{a}`"
        )));
    }
    util::header("reference: writing docs/book/src/reference/ from the code");
    util::run(
        util::cargo()
            .args([
                "test",
                "--release",
                "-p",
                "egtqc_cli",
                "--bin",
                "egtqc",
                "reference::",
            ])
            .env(WRITE_ENV, "1"),
    )?;
    println!("reference pages written; review them with `git diff docs/book/src/reference`");
    Ok(())
}
