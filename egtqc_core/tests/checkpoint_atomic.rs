//! A save replaces the checkpoint folder as a whole: killed at any point, it leaves a
//! checkpoint whose sidecar matches its tensor files — the previous one until the new one is
//! in place — and `--resume` continues from it. (The trainer and the policy node's online
//! save both write through `checkpoint::save`, so this holds for both.)

use std::path::Path;

use egtqc_core::checkpoint::{self, CheckpointError, Save, SaveStage, TrainerProgress};
use egtqc_core::env::pendulum::Pendulum;
use egtqc_core::env::{BuiltinTasks, TaskInterface};
use egtqc_core::memory::Memory;
use egtqc_core::replay::{ReplayBuffer, Transition};
use egtqc_core::rng::Rng;
use egtqc_core::run_config::{RunConfig, PENDULUM_TOML};
use egtqc_core::trainer::{train, TrainCallback, TrainOptions};
use egtqc_core::{Batch, Learner};
use tempfile::TempDir;

fn small_config() -> RunConfig {
    let mut c = RunConfig::parse(PENDULUM_TOML, "pendulum.toml").unwrap();
    c.learner.actor_hidden = vec![8];
    c.learner.critic_hidden = vec![8];
    c.learner.batch_size = 8;
    c.train.buffer_size = 64;
    c
}

/// One state to save: a learner after `updates` gradient steps on `transitions` stored
/// transitions, and the trainer's step.
struct State {
    learner: Learner,
    memory: Memory,
    step: u64,
}

impl State {
    fn new(updates: usize, transitions: usize, step: u64) -> Self {
        let config = small_config();
        let mut rng = Rng::seed_from_u64(7);
        let mut learner = Learner::new(config.learner.clone(), 3, 1, &mut rng).unwrap();
        let mut replay = ReplayBuffer::new(64, 3, 1);
        for k in 0..transitions {
            let x = k as f32 * 0.1;
            let t = Transition {
                obs: &[x, -x, 0.5],
                action: &[x.sin()],
                reward: -x,
                next_obs: &[x + 0.1, -x, 0.4],
                terminated: k % 9 == 0,
            };
            replay.push(t).unwrap();
        }
        let mut batch = Batch::zeros(8, 3, 1);
        for _ in 0..updates {
            replay.sample_into(&mut batch, &mut rng).unwrap();
            learner.update(&batch, &mut rng);
        }
        let memory = Memory::Plain(replay);
        Self {
            learner,
            memory,
            step,
        }
    }

    fn progress(&self) -> TrainerProgress {
        TrainerProgress {
            step: self.step,
            episodes: 0,
            rng: Rng::seed_from_u64(self.step),
            best_eval_return: None,
        }
    }

    fn save(&self, dir: &Path) {
        let (config, task, memory) = (small_config(), pendulum(), Some(&self.memory));
        checkpoint::save(Save {
            memory,
            ..Save::new(dir, &config, &task, &self.learner).with_progress(self.progress())
        })
        .unwrap();
    }

    /// What a save of this state killed right after `stage` leaves behind.
    fn save_killed_after(&self, dir: &Path, stage: SaveStage) {
        let (config, task, memory) = (small_config(), pendulum(), Some(&self.memory));
        let save = Save {
            memory,
            ..Save::new(dir, &config, &task, &self.learner).with_progress(self.progress())
        };
        checkpoint::save_interrupted(save, stage).unwrap();
    }

    /// `dir` loads (every checksum verified) as exactly this state.
    fn assert_loads_from(&self, dir: &Path, why: &str) {
        let ckpt = checkpoint::load(dir).unwrap_or_else(|e| panic!("{why}: {e}"));
        assert_eq!(ckpt.meta.progress.map(|p| p.step), Some(self.step), "{why}");
        assert!(
            ckpt.learner.export_state() == self.learner.export_state(),
            "{why}: the learner is another one"
        );
        let Memory::Plain(replay) = &self.memory else {
            unreachable!("plain replay only")
        };
        assert_eq!(ckpt.replay.as_ref(), Some(replay), "{why}");
        let meta = checkpoint::load_meta(dir).unwrap();
        assert_eq!(meta.progress.map(|p| p.step), Some(self.step), "{why}");
    }
}

fn pendulum() -> TaskInterface {
    TaskInterface::of(&Pendulum::new())
}

/// The names in `dir`, sorted.
fn entries(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

/// Killed after any stage, the save leaves a checkpoint that loads with matching checksums:
/// the previous one until the new one has its name, then the new one. The next save puts
/// things right (a previous checkpoint set aside is restored first) and leaves nothing
/// behind.
#[test]
fn a_save_killed_at_any_point_leaves_a_consistent_checkpoint() {
    let previous = State::new(2, 30, 100);
    let interrupted = State::new(6, 40, 200);
    let next = State::new(4, 50, 300);
    for stage in SaveStage::ALL {
        let tmp = TempDir::new().unwrap();
        let dir = tmp.path().join("checkpoint");
        previous.save(&dir);
        interrupted.save_killed_after(&dir, stage);
        let why = format!("killed after {stage:?}");
        assert_ne!(
            entries(tmp.path()),
            ["checkpoint"],
            "{why}: a killed save leaves its traces"
        );
        if stage == SaveStage::NewInPlace {
            interrupted.assert_loads_from(&dir, &why);
        } else {
            previous.assert_loads_from(&dir, &why);
        }
        if stage == SaveStage::OldSetAside {
            assert!(!dir.exists(), "the one moment the name is missing");
        }
        next.save(&dir);
        next.assert_loads_from(&dir, &format!("saved again after being {why}"));
        assert_eq!(entries(tmp.path()), ["checkpoint"], "{why}: leftovers");
        assert_eq!(
            entries(&dir),
            [
                checkpoint::META_FILE,
                checkpoint::MODEL_FILE,
                checkpoint::REPLAY_FILE
            ]
        );
    }
}

/// What other processes' killed saves left (a half-written staging folder, a previous
/// checkpoint partly deleted) is cleared by the next save, and a crash of a save from before
/// the folder swap (`model.tmp`) does not stop one; a folder of one's own that merely shares
/// the prefix is left alone.
#[test]
fn the_next_save_clears_what_killed_saves_left() {
    let tmp = TempDir::new().unwrap();
    let dir = tmp.path().join("checkpoint");
    let state = State::new(3, 30, 100);
    state.save(&dir);
    let half_written = tmp.path().join("checkpoint.tmp-1");
    std::fs::create_dir(&half_written).unwrap();
    std::fs::write(half_written.join(checkpoint::MODEL_FILE), b"trunc").unwrap();
    let partly_deleted = tmp.path().join("checkpoint.old-2");
    std::fs::create_dir(&partly_deleted).unwrap();
    std::fs::write(partly_deleted.join(checkpoint::REPLAY_FILE), b"x").unwrap();
    std::fs::create_dir(tmp.path().join("checkpoint.tmp-notes")).unwrap();
    std::fs::write(dir.join("model.tmp"), b"an old-style partial write").unwrap();
    state.assert_loads_from(&dir, "with leftovers beside it");
    state.save(&dir);
    state.assert_loads_from(&dir, "saved again");
    assert_eq!(entries(tmp.path()), ["checkpoint", "checkpoint.tmp-notes"]);
}

/// A save replaces the folder whole, so it refuses one holding anything but a checkpoint's
/// files (say the node's `save_directory` pointed at a folder of the user's) and changes
/// nothing.
#[test]
fn a_folder_with_other_files_is_not_replaced() {
    let tmp = TempDir::new().unwrap();
    let dir = tmp.path().join("mine");
    std::fs::create_dir(&dir).unwrap();
    std::fs::write(dir.join("notes.txt"), b"keep me").unwrap();
    let state = State::new(1, 20, 10);
    let (config, task) = (small_config(), pendulum());
    let err = checkpoint::save(Save::new(&dir, &config, &task, &state.learner)).unwrap_err();
    assert!(
        matches!(&err, CheckpointError::NotACheckpoint { entry, .. } if entry == "notes.txt"),
        "{err}"
    );
    assert_eq!(entries(&dir), ["notes.txt"]);
    assert_eq!(std::fs::read(dir.join("notes.txt")).unwrap(), b"keep me");
    assert_eq!(entries(tmp.path()), ["mine"]);
}

/// Records where a run starts.
#[derive(Default)]
struct Start(Option<u64>);

impl TrainCallback for Start {
    fn on_start(&mut self, start: u64, _total: u64) {
        self.0 = Some(start);
    }
}

/// `--resume` after a save was killed while its checkpoint's name was missing continues
/// from the previous checkpoint, and ends bit for bit where an uninterrupted run does.
#[test]
fn resume_after_a_killed_save_continues_from_the_previous_checkpoint() {
    let mut config = small_config();
    config.train.buffer_size = 1_000;
    config.train.eval_interval = 200;
    config.train.eval_episodes = 1;
    config.train.threads = 1;
    let opts = |out: &Path, resume| TrainOptions {
        out: out.to_path_buf(),
        resume,
        host: Default::default(),
    };
    let run = |dir: &Path, steps, resume| {
        let mut c = config.clone();
        c.train.steps = steps;
        let mut start = Start::default();
        train(c, &opts(dir, resume), &BuiltinTasks, &mut start).unwrap();
        start.0
    };
    let (straight, split) = (TempDir::new().unwrap(), TempDir::new().unwrap());
    run(straight.path(), 600, false);
    run(split.path(), 400, false);
    let ckpt_dir = split.path().join("checkpoint");

    // A later save of the same run killed with the previous checkpoint set aside.
    let mut ckpt = checkpoint::load(&ckpt_dir).unwrap();
    let mut progress = ckpt.meta.progress.clone().unwrap();
    progress.step += 1;
    let memory = ckpt.take_memory();
    let task = ckpt.task_interface().unwrap().clone();
    let save = Save {
        memory: memory.as_ref(),
        ..Save::new(&ckpt_dir, &ckpt.meta.config, &task, &ckpt.learner).with_progress(progress)
    };
    checkpoint::save_interrupted(save, SaveStage::OldSetAside).unwrap();
    assert!(!ckpt_dir.exists());

    let step = |dir: &Path| checkpoint::load_meta(dir).unwrap().progress.unwrap().step;
    assert_eq!(step(&ckpt_dir), 400);
    assert_eq!(run(split.path(), 600, true), Some(400));
    assert_eq!(step(&ckpt_dir), 600);
    for file in [checkpoint::MODEL_FILE, checkpoint::REPLAY_FILE] {
        let a = std::fs::read(straight.path().join("checkpoint").join(file)).unwrap();
        let b = std::fs::read(ckpt_dir.join(file)).unwrap();
        assert!(a == b, "{file}: the resumed run diverged");
    }
    assert_eq!(entries(split.path()), entries(straight.path()));
}
