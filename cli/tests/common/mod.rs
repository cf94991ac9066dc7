//! What the tests of the `egtqc` binary share.
// Every test binary compiles this module and uses only part of it.
#![allow(dead_code)]

use std::path::Path;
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

/// The shipped Pendulum run file with `extra` in `[train]`, `task` as its task and small
/// networks, written as `dir/NAME.toml` (for tests of the plumbing, not of learning).
pub fn small_run_file(dir: &Path, name: &str, task: &str, extra: &str) -> String {
    let shipped = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../egtqc_core/configs/pendulum.toml"),
    )
    .unwrap();
    let edited = shipped
        .replace("[train]\n", &format!("[train]\n{extra}eval_episodes = 1\n"))
        .replace("task = \"pendulum\"", &format!("task = \"{task}\""))
        .replace("eval_episodes = 10\n", "")
        .replace(
            "[learner]\n",
            "[learner]\nactor_hidden = [32, 32]\ncritic_hidden = [32, 32]\nbatch_size = 32\n",
        );
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, edited).unwrap();
    path.to_string_lossy().into_owned()
}

/// The run's checkpoint sidecar as JSON.
pub fn checkpoint_meta(run: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(run.join("checkpoint/meta.json")).unwrap()).unwrap()
}

/// `egtqc train --config CONFIG --steps STEPS --out OUT`, which must succeed.
pub fn train_run(config: &str, out: &Path, steps: &str) {
    let o = egtqc(&[
        "train",
        "--config",
        config,
        "--steps",
        steps,
        "--out",
        &out.to_string_lossy(),
        "--no-progress",
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
}
