//! What the tests of the `egtqc` binary share.
// Every test binary compiles this module and uses only part of it.
#![allow(dead_code)]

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

/// Process output as text (lossy UTF-8).
pub fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// A small Pendulum sweep grid for the sweep tests: EG-TQC and TQC γ = 0.98 over `seeds` (TOML
/// list text such as `[0, 1]`), `steps` steps, evaluation and checkpoints every `every` steps,
/// `width`-unit networks trained on batches of `width`.
pub fn tiny_grid(header: &str, seeds: &str, steps: u64, every: u64, width: usize) -> String {
    format!(
        r#"# {header}
[sweep]
run_file = "pendulum"
tasks = ["pendulum"]
seeds = {seeds}
steps = {steps}

[sweep.set]
"train.learning_starts" = 100
"train.eval_interval" = {every}
"train.eval_episodes" = 1
"train.log_interval" = 100
"train.checkpoint_interval" = {every}
"train.buffer_size" = 1000
"learner.batch_size" = {width}
"learner.actor_hidden" = [{width}, {width}]
"learner.critic_hidden" = [{width}, {width}]
"learner.atoms" = 5

[[sweep.variant]]
name = "eg-tqc"
algo = "eg-tqc"

[[sweep.variant]]
name = "tqc-0.98"
algo = "tqc"
gamma = 0.98
"#
    )
}
