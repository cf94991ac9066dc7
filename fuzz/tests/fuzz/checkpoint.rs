//! Checkpoints: `checkpoint::load` on a directory whose `meta.json`, `model.safetensors` or
//! `replay.safetensors` is mutated. A mutated tensor file gets its checksum re-stamped in
//! the sidecar (anyone can compute FNV-1a), so the damage reaches the safetensors header
//! parser and the shape checks behind the checksum.
//!
//! Seeds: a Pendulum checkpoint written by a tiny training run (plain replay), and one saved
//! with a hindsight buffer (the goal-task layout).

use std::path::{Path, PathBuf};

use egtqc_core::checkpoint::{self, CheckpointError, Save, META_FILE, MODEL_FILE, REPLAY_FILE};
use egtqc_core::env::{BuiltinTasks, GoalRewardKind, GoalRule, TaskInterface};
use egtqc_core::her::HerConfig;
use egtqc_core::memory::{Memory, StepGoals};
use egtqc_core::rng::Rng;
use egtqc_core::run_config::{RunConfig, PENDULUM_TOML};
use egtqc_core::trainer::{train, TrainOptions};
use egtqc_core::Learner;
use egtqc_fuzz::{Campaign, Limit};
use serde_json::Value;

fn tiny_config() -> RunConfig {
    let mut config = RunConfig::parse(PENDULUM_TOML, "pendulum.toml").unwrap();
    config.learner.actor_hidden = vec![8, 8];
    config.learner.critic_hidden = vec![8, 8];
    config.learner.batch_size = 8;
    config.train.threads = 1;
    config.train.steps = 300;
    config.train.eval_interval = 300;
    config.train.eval_episodes = 1;
    config.train.checkpoint_interval = 300;
    config.train.buffer_size = 250; // the ring wraps
    config
}

/// A checkpoint written by the trainer after 300 Pendulum steps.
fn trained(dir: &Path) -> PathBuf {
    let out = dir.join("trained");
    let opts = TrainOptions {
        out: out.clone(),
        resume: false,
        host: Default::default(),
    };
    train(tiny_config(), &opts, &BuiltinTasks, &mut ()).unwrap();
    out.join("checkpoint")
}

/// A checkpoint of a goal task's learner with two stored episodes in its hindsight buffer,
/// the second one in progress.
fn with_her(dir: &Path) -> PathBuf {
    let (obs, goal, act) = (3, 2, 1);
    let mut config = tiny_config();
    config.train.her = Some(HerConfig::default());
    config.train.buffer_size = 40;
    let mut rng = Rng::seed_from_u64(3);
    let learner = Learner::new(config.learner.clone(), obs + goal, act, &mut rng).unwrap();
    let mut memory = Memory::new(40, obs, act, Some(goal), HerConfig::default());
    for t in 0..25u8 {
        let f = f32::from(t) * 0.01;
        let goals = StepGoals {
            achieved: &[f, f],
            desired: &[0.5, 0.5],
            next_achieved: &[f + 0.01, f],
        };
        let end = t == 14;
        memory
            .push(
                &[f; 3],
                &[0.1],
                -1.0,
                &[f + 0.01; 3],
                false,
                end,
                Some(goals),
            )
            .unwrap();
    }
    let task = TaskInterface {
        name: "fuzz-goal".into(),
        obs_dim: obs,
        action_low: vec![-1.0],
        action_high: vec![1.0],
        max_episode_steps: 15,
        control_timestep: 0.04,
        goal: Some(GoalRule {
            goal_dim: goal,
            distance_threshold: 0.05,
            reward: GoalRewardKind::Sparse,
        }),
    };
    let out = dir.join("her");
    checkpoint::save(Save::new(&out, &config, &task, &learner).with_memory(&memory)).unwrap();
    out
}

fn fnv1a(bytes: &[u8]) -> String {
    let h = bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    });
    format!("{h:016x}")
}

/// A working copy of checkpoint `src` in `dst`, rewritten per case.
struct Scratch {
    dir: PathBuf,
    meta: Value,
    files: Vec<(String, Vec<u8>)>,
}

impl Scratch {
    fn new(src: &Path, dst: PathBuf) -> Self {
        std::fs::create_dir_all(&dst).unwrap();
        let mut files = Vec::new();
        for name in [MODEL_FILE, REPLAY_FILE] {
            if let Ok(bytes) = std::fs::read(src.join(name)) {
                std::fs::write(dst.join(name), &bytes).unwrap();
                files.push((name.to_string(), bytes));
            }
        }
        let meta = std::fs::read_to_string(src.join(META_FILE)).unwrap();
        std::fs::write(dst.join(META_FILE), &meta).unwrap();
        Self {
            dir: dst,
            meta: serde_json::from_str(&meta).unwrap(),
            files,
        }
    }

    fn file(&self, name: &str) -> Vec<u8> {
        self.files
            .iter()
            .find(|(n, _)| n == name)
            .unwrap()
            .1
            .clone()
    }

    /// Writes `bytes` as tensor file `name`, with its checksum in an otherwise intact sidecar.
    fn put_tensors(&self, name: &str, bytes: &[u8]) {
        let mut meta = self.meta.clone();
        let key = if name == MODEL_FILE {
            "model_checksum"
        } else {
            "replay_checksum"
        };
        meta[key] = Value::String(fnv1a(bytes));
        std::fs::write(self.dir.join(name), bytes).unwrap();
        std::fs::write(self.dir.join(META_FILE), serde_json::to_vec(&meta).unwrap()).unwrap();
    }

    /// Loads the directory the way every consumer does (the sidecar first, then everything).
    fn load(&self) -> bool {
        let meta = checkpoint::load_meta(&self.dir).is_ok();
        checkpoint::load(&self.dir).is_ok() && meta
    }
}

/// Bytes a mutated sidecar may legitimately make the loader ask for: the replay capacity
/// and the learner's batch workspaces it declares are allocated (lazily, zero pages) by
/// design, so they widen the limit; any other size must come from the files themselves.
fn declared_bytes(meta: &[u8]) -> usize {
    let Ok(v) = serde_json::from_slice::<Value>(meta) else {
        return 0;
    };
    let Ok(config) = serde_json::from_value::<RunConfig>(v["config"].clone()) else {
        return 0;
    };
    let n = |v: &Value| v.as_u64().map_or(0, |x| x as usize);
    let (t, l) = (&config.train, &config.learner);
    let buffer = t.buffer_size.max(n(&v["replay_len"]));
    let widest = l
        .actor_hidden
        .iter()
        .chain(&l.critic_hidden)
        .chain([&n(&v["obs_dim"]), &n(&v["act_dim"]), &l.atoms])
        .copied()
        .max()
        .unwrap_or(0);
    // A row of the plain or the hindsight buffer (two goals more than the observation).
    let row = 2 * n(&v["obs_dim"]) + n(&v["act_dim"]) + 3 * n(&v["her"]["goal_dim"]) + 16;
    let replay = buffer.saturating_mul(row).saturating_mul(4);
    let batch = l
        .batch_size
        .saturating_mul(widest)
        .saturating_mul(l.critics.max(1))
        .saturating_mul(4 * 16);
    replay.saturating_add(batch).saturating_mul(2)
}

fn seeds_dir() -> (tempfile::TempDir, Vec<PathBuf>) {
    let dir = crate::scratch("checkpoint");
    let srcs = vec![trained(dir.path()), with_her(dir.path())];
    (dir, srcs)
}

/// Each case: `[which checkpoint] ++ mutated file`.
fn tagged(files: &[Vec<u8>]) -> Vec<Vec<u8>> {
    files
        .iter()
        .enumerate()
        .map(|(i, f)| [&[i as u8][..], f].concat())
        .collect()
}

fn untag(input: &[u8], n: usize) -> Option<(usize, &[u8])> {
    let (&i, rest) = input.split_first()?;
    Some((usize::from(i) % n, rest))
}

/// Mutates the tagged seed's payload, keeping its tag.
fn mutate_tagged(m: &mut egtqc_fuzz::Mutator, seeds: &[Vec<u8>]) -> Vec<u8> {
    let i = m.rng.below(seeds.len());
    let payloads: Vec<Vec<u8>> = seeds.iter().map(|s| s[1..].to_vec()).collect();
    let mut data = payloads[i].clone();
    for _ in 0..m.rng.range(1, 4) {
        m.mutate(&mut data, &payloads);
    }
    [&[i as u8][..], &data].concat()
}

#[test]
fn meta_json() {
    let (dir, srcs) = seeds_dir();
    let scratch: Vec<Scratch> = srcs
        .iter()
        .enumerate()
        .map(|(i, s)| Scratch::new(s, dir.path().join(format!("meta-{i}"))))
        .collect();
    let metas: Vec<Vec<u8>> = srcs
        .iter()
        .map(|s| std::fs::read(s.join(META_FILE)).unwrap())
        .collect();
    Campaign::new("checkpoint/meta.json", tagged(&metas))
        .text()
        .generate(mutate_tagged)
        .limit_with(|input| declared_bytes(input.get(1..).unwrap_or_default()))
        .run(|input| {
            let Some((i, meta)) = untag(input, scratch.len()) else {
                return false;
            };
            std::fs::write(scratch[i].dir.join(META_FILE), meta).unwrap();
            scratch[i].load()
        });
}

fn tensor_target(name: &str, file: &str) {
    let (dir, srcs) = seeds_dir();
    let scratch: Vec<Scratch> = srcs
        .iter()
        .enumerate()
        .map(|(i, s)| Scratch::new(s, dir.path().join(format!("{name}-{i}"))))
        .collect();
    let files: Vec<Vec<u8>> = scratch.iter().map(|s| s.file(file)).collect();
    Campaign::new(format!("checkpoint/{name}"), tagged(&files))
        .generate(mutate_tagged)
        .limit(Limit::default())
        .run(|input| {
            let Some((i, bytes)) = untag(input, scratch.len()) else {
                return false;
            };
            scratch[i].put_tensors(file, bytes);
            scratch[i].load()
        });
}

#[test]
fn model_safetensors() {
    tensor_target("model.safetensors", MODEL_FILE);
}

#[test]
fn replay_safetensors() {
    tensor_target("replay.safetensors", REPLAY_FILE);
}

/// The defects the fuzzing found in `checkpoint::load`, each as a real sidecar with one
/// field changed (the minimal form of the failing cases); each is now a typed error.
#[test]
fn hostile_sidecars_are_errors() {
    type Edit = fn(&mut Value);
    let no_task = |m: &mut Value| {
        m.as_object_mut().unwrap().remove("task");
    };
    let cases: [(&str, usize, Edit); 6] = [
        // Aborted: a 77 GB zeroed allocation in `ReplayBuffer::new` (case 71 of the seed).
        ("buffer_size 2^32-1", 0, |m| {
            m["config"]["train"]["buffer_size"] = u32::MAX.into()
        }),
        // Aborted: `Learner::from_parts` sizes its minibatch buffers by it (case 724).
        ("batch_size 2^32-1", 0, |m| {
            m["config"]["learner"]["batch_size"] = u32::MAX.into()
        }),
        // Panicked: "layer sizes must be positive" in the shape code.
        ("obs_dim 0 without a task", 0, |m| {
            m["obs_dim"] = 0.into();
            m.as_object_mut().unwrap().remove("task");
        }),
        // Asked for 2^43 floats in `Reader::flat` before looking at the tensors.
        ("obs_dim 2^40 without a task", 0, |m| {
            m["obs_dim"] = (1u64 << 40).into();
            m.as_object_mut().unwrap().remove("task");
        }),
        // `n_complete + cur_len` overflowed (a panic in debug builds).
        ("her.n_complete usize::MAX", 1, |m| {
            m["her"]["n_complete"] = u64::MAX.into()
        }),
        // The hindsight buffer's capacity, as for the plain one.
        ("her buffer_size 2^40", 1, |m| {
            m["config"]["train"]["buffer_size"] = (1u64 << 40).into()
        }),
    ];
    let (dir, srcs) = seeds_dir();
    for (i, (what, src, edit)) in cases.into_iter().enumerate() {
        let s = Scratch::new(&srcs[src], dir.path().join(format!("hostile-{i}")));
        let mut meta = s.meta.clone();
        if src == 0 && i >= 2 {
            no_task(&mut meta);
        }
        edit(&mut meta);
        std::fs::write(s.dir.join(META_FILE), serde_json::to_vec(&meta).unwrap()).unwrap();
        match checkpoint::load(&s.dir) {
            Err(e @ CheckpointError::Meta { .. }) => eprintln!("{what}: {e}"),
            Err(e) => panic!("{what}: not a sidecar error: {e}"),
            Ok(_) => panic!("{what}: loaded"),
        }
    }
}
