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
        host: Default::default(),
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

/// Observation normalization on a goal task: the goal statistic learns from the achieved and
/// the desired goal of every collected step (two rows per step), the observation statistic
/// from every observation acted on, and a run stopped at a checkpoint and resumed ends with
/// the same networks, statistics and hindsight buffer as the uninterrupted one.
#[test]
fn normalized_her_training_resumes_bit_for_bit() {
    let mut config = RunConfig::parse(egtqc_core::run_config::FETCH_TOML, "fetch.toml").unwrap();
    config.train.steps = 1_500;
    config.train.learning_starts = 200;
    config.train.eval_interval = 1_500;
    config.train.eval_episodes = 2;
    config.train.checkpoint_interval = 500;
    config.train.threads = 1;
    config.learner.actor_hidden = vec![32, 32];
    config.learner.critic_hidden = vec![32, 32];
    config.learner.batch_size = 32;
    config.train.normalize = Some(egtqc_core::normalize::NormalizeConfig {
        clip: 5.0,
        epsilon: 1e-8,
    });
    let straight = tempfile::tempdir().unwrap();
    train(
        config.clone(),
        &opts(straight.path(), false),
        &Registry,
        &mut (),
    )
    .unwrap();
    let split = tempfile::tempdir().unwrap();
    let mut first = config.clone();
    first.train.steps = 1_000;
    train(first, &opts(split.path(), false), &Registry, &mut ()).unwrap();
    train(config, &opts(split.path(), true), &Registry, &mut ()).unwrap();
    for file in [checkpoint::MODEL_FILE, checkpoint::REPLAY_FILE] {
        let a = std::fs::read(straight.path().join("checkpoint").join(file)).unwrap();
        let b = std::fs::read(split.path().join("checkpoint").join(file)).unwrap();
        assert!(a == b, "{file} differs after the resume");
    }
    let ckpt = checkpoint::load(&straight.path().join("checkpoint")).unwrap();
    let n = ckpt.learner.normalizer().expect("saved with the policy");
    let start = egtqc_core::normalize::INITIAL_COUNT;
    assert_eq!(n.obs().count, 1_500.0 + start);
    assert_eq!(
        n.goal().unwrap().count,
        3_000.0 + start,
        "achieved and desired per step"
    );
    // Fetch reach's gripper sits near (1.34, 0.75, 0.53): the statistics found it.
    assert!(
        (n.goal().unwrap().mean[0] - 1.34).abs() < 0.1,
        "{:?}",
        n.goal()
    );
}
