//! End-to-end training on Pendulum: learning, and bit-exact resumption from checkpoints.

use std::path::Path;

use egtqc_core::checkpoint;
use egtqc_core::env::BuiltinTasks as Registry;
use egtqc_core::metrics::EvalRecord;
use egtqc_core::normalize::NormalizeConfig;
use egtqc_core::run_config::{Algo, RunConfig, PENDULUM_TOML};
use egtqc_core::trainer::{
    train, RoundInfo, TrainCallback, TrainError, TrainOptions, TrainSummary,
};
use tempfile::TempDir;

fn pendulum() -> RunConfig {
    RunConfig::parse(PENDULUM_TOML, "pendulum.toml").unwrap()
}

fn opts(out: &TempDir, resume: bool) -> TrainOptions {
    TrainOptions {
        out: out.path().to_path_buf(),
        resume,
        host: Default::default(),
    }
}

/// The bar: mean evaluation return ≥ −250 within 15k steps. One seed here; the
/// three-seed, both-algorithm version is `cargo xtask bench learning`.
#[test]
fn eg_tqc_learns_pendulum_within_15k_steps() {
    let dir = tempdir("learn");
    let mut config = pendulum();
    config.train.threads = 2;
    assert_eq!(config.train.steps, 15_000);
    let summary = train(config, &opts(&dir, false), &Registry, &mut ()).unwrap();
    assert_eq!(summary.steps, 15_000);
    assert_eq!(summary.updates, 15_000 - 100);
    assert!(
        summary.final_eval_mean_return >= -250.0,
        "final evaluation return {} < −250",
        summary.final_eval_mean_return
    );
    // γ_H stayed inside its range and moved (the controller is live).
    assert!((0.97..=0.99).contains(&summary.final_gamma));
    assert_ne!(summary.final_gamma, 0.98);
    let (records, skipped) =
        egtqc_core::metrics::read_records(&dir.path().join("metrics.jsonl")).unwrap();
    assert_eq!(skipped, 0);
    assert!(records.len() >= 30, "15 train windows + 15 evaluations");
}

#[test]
fn resumed_training_continues_bit_for_bit() {
    resume_matches_straight_run(1, 1_000, 600);
}

/// Three copies of the task on their own threads: the checkpoint waits until all are between
/// episodes (Pendulum's 200-step episodes end together at multiples of 600 steps), and the run
/// is still reproducible step for step, whatever the threads' timing.
#[test]
fn resumed_training_with_parallel_envs_continues_bit_for_bit() {
    resume_matches_straight_run(3, 1_300, 600);
}

/// With observation normalization the statistics are part of what resumes: the resumed run
/// ends with the same networks, buffer and statistics (all in `model.safetensors`), and the
/// statistics moved away from their start (they were learned, and saved).
#[test]
fn resumed_training_with_normalization_continues_bit_for_bit() {
    let mut config = small(1, 1_000);
    config.train.normalize = Some(NormalizeConfig::default());
    resume_matches_straight_run_with(config, 600);
    // A run without the key computes what it did before normalization existed; with it the
    // checkpoint holds the statistics and the policy acts on normalized inputs.
    let dir = tempdir("normalized");
    let mut short = small(1, 300);
    short.train.normalize = Some(NormalizeConfig {
        clip: 5.0,
        epsilon: 1e-8,
    });
    train(short, &opts(&dir, false), &Registry, &mut ()).unwrap();
    let ck = checkpoint::load(&dir.path().join("checkpoint")).unwrap();
    let n = ck
        .learner
        .normalizer()
        .expect("statistics saved and loaded");
    assert_eq!(n.obs().count, 300.0 + egtqc_core::normalize::INITIAL_COUNT);
    assert_ne!(n.obs().mean, vec![0.0; 3]);
    assert_eq!(n.config().clip, 5.0);
}

/// The resume test's run: `envs` copies, `steps` steps, small networks.
fn small(envs: usize, steps: u64) -> RunConfig {
    let mut config = pendulum().with_algo(Algo::EgTqc, None).unwrap();
    config.train.envs = envs;
    config.learner.actor_hidden = vec![32, 32];
    config.learner.critic_hidden = vec![32, 32];
    config.learner.batch_size = 32;
    config.train.threads = 1;
    config.train.steps = steps;
    config.train.eval_interval = 500;
    config.train.eval_episodes = 2;
    config.train.checkpoint_interval = 400;
    config.train.buffer_size = 700; // the ring wraps before the end
    config
}

/// Trains `steps` steps with `envs` copies straight through, and again stopped at `split`
/// and resumed; both must end with identical learners and buffers.
fn resume_matches_straight_run(envs: usize, steps: u64, split_at: u64) {
    resume_matches_straight_run_with(small(envs, steps), split_at);
}

fn resume_matches_straight_run_with(config: RunConfig, split_at: u64) {
    let (envs, steps) = (config.train.envs, config.train.steps);
    let straight = tempdir(&format!("straight-{envs}"));
    let summary = train(config.clone(), &opts(&straight, false), &Registry, &mut ()).unwrap();
    assert_eq!(summary.steps, steps);
    // One gradient step per environment step after the 100 random ones.
    assert_eq!(summary.updates, steps - 100);

    let split = tempdir(&format!("split-{envs}"));
    let mut first = config.clone();
    first.train.steps = split_at;
    train(first, &opts(&split, false), &Registry, &mut ()).unwrap();
    let halfway = checkpoint::load_meta(&split.path().join("checkpoint")).unwrap();
    assert_eq!(halfway.progress.clone().unwrap().step, split_at);
    // Every checkpoint records its task's interface (Pendulum: 3 observations, 1 torque).
    let task = halfway
        .task_interface()
        .expect("the trainer records the task");
    assert_eq!(task.name, "pendulum");
    assert_eq!((task.policy_input_dim(), task.act_dim()), (3, 1));
    assert_eq!((task.action_low[0], task.action_high[0]), (-2.0, 2.0));
    assert_eq!((task.max_episode_steps, task.goal), (200, None));
    train(config, &opts(&split, true), &Registry, &mut ()).unwrap();

    let a = std::fs::read(straight.path().join("checkpoint/model.safetensors")).unwrap();
    let b = std::fs::read(split.path().join("checkpoint/model.safetensors")).unwrap();
    assert!(a == b, "resumed run diverged from the uninterrupted one");
    let ra = std::fs::read(straight.path().join("checkpoint/replay.safetensors")).unwrap();
    let rb = std::fs::read(split.path().join("checkpoint/replay.safetensors")).unwrap();
    assert!(ra == rb, "replay buffers differ");
}

/// Asks to stop once a round reaches `at`.
struct StopAt {
    at: u64,
    seen: u64,
}

impl TrainCallback for StopAt {
    fn on_round(&mut self, r: &RoundInfo) {
        self.seen = r.step;
    }

    fn stop_requested(&self) -> bool {
        self.seen >= self.at
    }
}

/// A run asked to stop mid-episode (step 450 of pendulum's 200-step episodes) ends at the
/// episode's end with a checkpoint there, not at the periodic one (400), and resumed from it
/// ends with the uninterrupted run's learner and buffer, byte for byte.
#[test]
fn a_run_asked_to_stop_checkpoints_at_the_episode_end_and_resumes_bit_for_bit() {
    let config = small(1, 1000);
    let straight = tempdir("stop-straight");
    train(config.clone(), &opts(&straight, false), &Registry, &mut ()).unwrap();
    let stopped = tempdir("stopped");
    let mut stop = StopAt { at: 450, seen: 0 };
    let err = train(config.clone(), &opts(&stopped, false), &Registry, &mut stop).unwrap_err();
    let TrainError::Stopped { step, steps, .. } = err else {
        panic!("{err}");
    };
    assert_eq!((step, steps), (600, 1000));
    assert!(err.to_string().contains("--resume"), "{err}");
    let meta = checkpoint::load_meta(&stopped.path().join("checkpoint")).unwrap();
    assert_eq!(meta.progress.unwrap().step, 600);
    assert!(
        !stopped.path().join("summary.json").exists(),
        "not finished"
    );
    let summary = train(config, &opts(&stopped, true), &Registry, &mut ()).unwrap();
    assert_eq!(summary.steps, 1000);
    for file in ["model.safetensors", "replay.safetensors"] {
        let a = std::fs::read(straight.path().join("checkpoint").join(file)).unwrap();
        let b = std::fs::read(stopped.path().join("checkpoint").join(file)).unwrap();
        assert!(a == b, "{file}: the stopped and resumed run diverged");
    }
}

#[test]
fn resume_refuses_a_changed_configuration() {
    let mut config = pendulum();
    config.learner.actor_hidden = vec![8];
    config.learner.critic_hidden = vec![8];
    config.learner.batch_size = 8;
    config.train.steps = 250;
    config.train.eval_episodes = 1;
    let dir = tempdir("changed");
    train(config.clone(), &opts(&dir, false), &Registry, &mut ()).unwrap();
    config.learner.tau = 0.01;
    let err = train(config, &opts(&dir, true), &Registry, &mut ()).unwrap_err();
    assert!(err.to_string().contains("configuration differs"), "{err}");
}

/// A run folder that is deleted when dropped, also when the test fails.
fn tempdir(name: &str) -> TempDir {
    tempfile::Builder::new()
        .prefix(&format!("egtqc-test-{name}-"))
        .tempdir()
        .unwrap()
}

/// Callbacks see every round, evaluation, checkpoint and the end, in order, and watching a
/// run does not change it.
#[test]
fn callbacks_observe_every_round_without_changing_the_run() {
    #[derive(Default)]
    struct Watch {
        start: Option<(u64, u64)>,
        rounds: Vec<u64>,
        evals: Vec<u64>,
        checkpoints: Vec<u64>,
        end: Option<u64>,
    }
    impl TrainCallback for Watch {
        fn on_start(&mut self, start: u64, total: u64) {
            self.start = Some((start, total));
        }
        fn on_round(&mut self, r: &RoundInfo) {
            self.rounds.push(r.step);
        }
        fn on_eval(&mut self, e: &EvalRecord) {
            self.evals.push(e.step);
        }
        fn on_checkpoint(&mut self, step: u64, dir: &Path) {
            assert!(dir.join(checkpoint::META_FILE).is_file());
            self.checkpoints.push(step);
        }
        fn on_end(&mut self, s: &TrainSummary) {
            self.end = Some(s.steps);
        }
    }
    let mut config = pendulum();
    config.learner.actor_hidden = vec![8];
    config.learner.critic_hidden = vec![8];
    config.learner.batch_size = 8;
    config.train.steps = 600;
    config.train.eval_interval = 200;
    config.train.eval_episodes = 1;
    config.train.checkpoint_interval = 200;
    let (watched, plain) = (tempdir("watched"), tempdir("plain"));
    let mut watch = Watch::default();
    train(
        config.clone(),
        &opts(&watched, false),
        &Registry,
        &mut watch,
    )
    .unwrap();
    train(config, &opts(&plain, false), &Registry, &mut ()).unwrap();
    assert_eq!(watch.start, Some((0, 600)));
    assert_eq!(watch.rounds, (1..=600).collect::<Vec<u64>>());
    assert_eq!(watch.evals, [200, 400, 600]);
    // Pendulum episodes are 200 steps, so every interval ends between episodes.
    assert_eq!(watch.checkpoints, [200, 400]);
    assert_eq!(watch.end, Some(600));
    for file in [checkpoint::MODEL_FILE, checkpoint::REPLAY_FILE] {
        let a = std::fs::read(watched.path().join("checkpoint").join(file)).unwrap();
        let b = std::fs::read(plain.path().join("checkpoint").join(file)).unwrap();
        assert!(
            a == b,
            "{file} differs between the watched and the plain run"
        );
    }
}

/// A small, fast Pendulum run for the fine-tuning tests.
fn tiny(steps: u64) -> RunConfig {
    let mut config = pendulum();
    config.learner.actor_hidden = vec![16];
    config.learner.critic_hidden = vec![16];
    config.learner.batch_size = 16;
    config.train.threads = 1;
    config.train.steps = steps;
    config.train.eval_interval = steps;
    config.train.eval_episodes = 1;
    config
}

/// `train.init` starts from the checkpoint's policy: its update count goes on, no random
/// phase runs, updates wait `learning_starts` steps; with `replay = true` the checkpoint's data
/// are kept. Resuming the fine-tuning run is bit-exact like any other.
#[test]
fn init_fine_tunes_from_a_trained_policy_and_resumes_bit_for_bit() {
    use egtqc_core::run_config::Init;
    let base = tempdir("init-base");
    let trained = train(tiny(400), &opts(&base, false), &Registry, &mut ()).unwrap();
    assert_eq!(trained.updates, 300); // 100 random steps first
    let ckpt = base.path().join("checkpoint");

    let mut config = tiny(300);
    config.train.seed = 7;
    config.train.learning_starts = 16;
    config.train.init = Some(Init {
        checkpoint: ckpt.clone(),
        replay: false,
    });
    let fine = tempdir("init-fine");
    let summary = train(config.clone(), &opts(&fine, false), &Registry, &mut ()).unwrap();
    // The trained policy acts at once; updates start after `learning_starts` (16) steps.
    assert_eq!(summary.updates, 300 + (300 - 16));
    let meta = checkpoint::load_meta(&fine.path().join("checkpoint")).unwrap();
    assert_eq!(
        meta.config.train.init, config.train.init,
        "the run file records init"
    );

    let mut keep = config.clone();
    keep.train.learning_starts = 0;
    keep.train.init = Some(Init {
        checkpoint: ckpt.clone(),
        replay: true,
    });
    let kept = tempdir("init-keep");
    let summary = train(keep, &opts(&kept, false), &Registry, &mut ()).unwrap();
    assert_eq!(
        summary.updates,
        300 + 300,
        "the kept buffer is sampled at once"
    );

    // Stopped at 200 steps and resumed: the same networks and buffer as straight through.
    let split = tempdir("init-split");
    let mut first = config.clone();
    first.train.steps = 200;
    train(first, &opts(&split, false), &Registry, &mut ()).unwrap();
    train(config, &opts(&split, true), &Registry, &mut ()).unwrap();
    for file in ["model.safetensors", "replay.safetensors"] {
        let a = std::fs::read(fine.path().join("checkpoint").join(file)).unwrap();
        let b = std::fs::read(split.path().join("checkpoint").join(file)).unwrap();
        assert!(a == b, "{file}: the resumed fine-tuning run diverged");
    }
}

/// A checkpoint that does not fit the run is refused with the reason, before any step.
#[test]
fn init_refuses_a_checkpoint_that_does_not_fit() {
    use egtqc_core::run_config::Init;
    let base = tempdir("init-unfit");
    train(tiny(150), &opts(&base, false), &Registry, &mut ()).unwrap();
    let init = |replay| {
        Some(Init {
            checkpoint: base.path().join("checkpoint"),
            replay,
        })
    };
    let mut other = tiny(50);
    other.learner.tau = 0.01;
    other.train.init = init(false);
    let dir = tempdir("init-unfit-run");
    let err = train(other, &opts(&dir, false), &Registry, &mut ()).unwrap_err();
    assert!(err.to_string().contains("[learner] table differs"), "{err}");
    assert!(
        !dir.path().join("metrics.jsonl").exists(),
        "nothing was written"
    );

    let mut missing = tiny(50);
    missing.train.init = Some(Init {
        checkpoint: base.path().join("nowhere"),
        replay: false,
    });
    let err = train(missing, &opts(&dir, false), &Registry, &mut ()).unwrap_err();
    assert!(err.to_string().contains("nowhere"), "{err}");
}

/// A registry without models (Pendulum only) refuses a model shift by name and reason, and
/// runs the identity as the unshifted task.
#[test]
fn a_dynamics_shift_the_registry_cannot_apply_is_refused() {
    let mut config = tiny(50);
    config.train.dynamics = "mass=2".parse().unwrap();
    let dir = tempdir("unshiftable");
    let err = train(config, &opts(&dir, false), &Registry, &mut ()).unwrap_err();
    let text = err.to_string();
    assert!(
        text.contains("pendulum") && text.contains("mass=2"),
        "{text}"
    );
}
