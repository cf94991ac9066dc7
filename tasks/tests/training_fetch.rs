//! Training on a MuJoCo goal task: EG-TQC + HER on fetch:reach.

use std::path::Path;

use egtqc_core::checkpoint;
use egtqc_core::run_config::RunConfig;
use egtqc_core::trainer::{train, TrainOptions};
use egtqc_tasks::Registry;

fn opts(out: &Path, resume: bool) -> TrainOptions {
    TrainOptions {
        out: out.to_path_buf(),
        resume,
    }
}

/// The bar for goal tasks: EG-TQC + HER on fetch:reach reaches ≥ 0.95 evaluation
/// success within 20k steps (shipped configuration, seed 0).
#[test]
fn eg_tqc_with_her_solves_fetch_reach_within_20k_steps() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let mut config = RunConfig::parse(egtqc_core::run_config::FETCH_TOML, "fetch.toml").unwrap();
    config.train.threads = 2;
    assert_eq!(
        (config.train.task.as_str(), config.train.steps),
        ("fetch:reach", 20_000)
    );
    let summary = train(config, &opts(dir, false), &Registry, &mut ()).unwrap();
    let success = summary
        .final_success_rate
        .expect("goal tasks report success");
    assert!(success >= 0.95, "final success rate {success} < 0.95");
    // The goal-conditioned policy takes observation ‖ goal: 10 + 3 inputs.
    let ckpt = checkpoint::load(&dir.join("checkpoint")).unwrap();
    assert_eq!(ckpt.meta.obs_dim, 13);
    let task = ckpt.task_interface().expect("the trainer records the task");
    assert_eq!(task.goal, Some(egtqc_tasks::fetch::GOAL_RULE));
    assert_eq!(
        (task.obs_dim, task.policy_input_dim(), task.act_dim()),
        (10, 13, 4)
    );
    let her = ckpt
        .her
        .expect("goal tasks checkpoint their hindsight buffer");
    assert_eq!(her.len(), 20_000, "every step of the 400 complete episodes");
}
