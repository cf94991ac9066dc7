//! Checkpoints round-trip exactly, and damaged ones fail with errors that say what is wrong.

use std::ops::Deref;
use std::path::{Path, PathBuf};

use egtqc_core::checkpoint::{self, CheckpointError, Save};
use egtqc_core::env::pendulum::Pendulum;
use egtqc_core::env::{GoalRewardKind, GoalRule, TaskInterface};
use egtqc_core::her::{HerConfig, HerReplayBuffer, HerStep};
use egtqc_core::memory::Memory;
use egtqc_core::normalize::{NormalizeConfig, ObsNormalizer};
use egtqc_core::replay::{ReplayBuffer, Transition};
use egtqc_core::rng::Rng;
use egtqc_core::run_config::{RunConfig, PENDULUM_TOML};
use egtqc_core::{Batch, Learner};
use tempfile::TempDir;

fn small_config() -> RunConfig {
    let mut c = RunConfig::parse(PENDULUM_TOML, "pendulum.toml").unwrap();
    c.learner.actor_hidden = vec![16];
    c.learner.critic_hidden = vec![16, 16];
    c.learner.batch_size = 16;
    c.train.buffer_size = 64;
    c
}

/// Pendulum's interface: 3 observations, 1 action.
fn pendulum() -> TaskInterface {
    TaskInterface::of(&Pendulum::new())
}

/// A checkpoint folder (not yet created) in a temporary folder of its own; both are deleted
/// when this is dropped, also when the test fails. Derefs to the checkpoint folder.
struct CkptDir {
    _tmp: TempDir,
    path: PathBuf,
}

impl CkptDir {
    fn new(name: &str) -> Self {
        let tmp = tempfile::Builder::new()
            .prefix(&format!("egtqc-ckpt-{name}-"))
            .tempdir()
            .unwrap();
        let path = tmp.path().join("checkpoint");
        Self { _tmp: tmp, path }
    }
}

impl Deref for CkptDir {
    type Target = Path;

    fn deref(&self) -> &Path {
        &self.path
    }
}

/// A learner that has taken a few updates (so moments, α and γ_H are non-trivial), saved.
fn saved(name: &str) -> (CkptDir, RunConfig, Learner, ReplayBuffer) {
    let config = small_config();
    let mut rng = Rng::seed_from_u64(11);
    let mut learner = Learner::new(config.learner.clone(), 3, 1, &mut rng).unwrap();
    let mut replay = ReplayBuffer::new(64, 3, 1);
    for k in 0..40 {
        let x = k as f32 * 0.1;
        replay
            .push(Transition {
                obs: &[x, -x, 0.5],
                action: &[x.sin()],
                reward: -x,
                next_obs: &[x + 0.1, -x, 0.4],
                terminated: k % 7 == 0,
            })
            .unwrap();
    }
    let mut batch = Batch::zeros(16, 3, 1);
    for _ in 0..5 {
        replay.sample_into(&mut batch, &mut rng).unwrap();
        learner.update(&batch, &mut rng);
    }
    let dir = CkptDir::new(name);
    let memory = Memory::Plain(replay.clone());
    checkpoint::save(Save::new(&dir, &config, &pendulum(), &learner).with_memory(&memory)).unwrap();
    (dir, config, learner, replay)
}

#[test]
fn save_then_load_gives_back_the_same_state() {
    let (dir, config, learner, replay) = saved("roundtrip");
    let ckpt = checkpoint::load(&dir).unwrap();
    assert_eq!(ckpt.learner.export_state(), learner.export_state());
    assert_eq!(ckpt.replay.as_ref(), Some(&replay));
    assert_eq!(ckpt.meta.config, config);
    assert_eq!(ckpt.meta.updates, 5);
}

/// The online learner's record goes into the sidecar and back; a save without one (the
/// trainer's) writes no `online` key, so its sidecar is what it was before the key existed.
#[test]
fn the_online_record_round_trips_and_is_absent_otherwise() {
    use egtqc_core::checkpoint::OnlineProgress;
    let (dir, config, learner, _) = saved("online");
    let meta = checkpoint::load_meta(&dir).unwrap();
    assert_eq!(meta.online, None);
    let text = std::fs::read_to_string(dir.join(checkpoint::META_FILE)).unwrap();
    assert!(!text.contains("\"online\""), "{text}");
    let online = OnlineProgress {
        transitions: 120,
        session_transitions: 20,
        origin: meta.model_checksum.clone(),
        events: None,
    };
    let task = pendulum();
    let save = Save::new(&dir, &config, &task, &learner).with_online(online.clone());
    checkpoint::save(save).unwrap();
    assert_eq!(checkpoint::load(&dir).unwrap().meta.online, Some(online));
}

/// A save without the optimisers' moments (what `egtqc checkpoint export
/// --without-optimizer` writes for the zoo): the networks, targets, α and γ_H come back bit
/// for bit, the optimisers fresh, the model file without any `optim.*` tensor; a full save's
/// sidecar has no `optimizer` key (it reads as before), and one that says the moments are
/// there when they are not names the missing tensor.
#[test]
fn a_save_without_the_optimizer_keeps_the_policy_and_starts_fresh_optimizers() {
    let (full, config, learner, _) = saved("no-optim");
    let text = std::fs::read_to_string(full.join(checkpoint::META_FILE)).unwrap();
    assert!(!text.contains("\"optimizer\""), "{text}");
    let dir = CkptDir::new("no-optim-copy");
    let task = pendulum();
    checkpoint::save(Save::new(&dir, &config, &task, &learner).without_optimizer()).unwrap();
    let ckpt = checkpoint::load(&dir).unwrap();
    assert!(!ckpt.meta.optimizer);
    assert_eq!(ckpt.meta.adam_steps, [0, 0, 0]);
    let (a, b) = (learner.export_state(), ckpt.learner.export_state());
    assert_eq!(
        (a.actor, a.critic, a.critic_target),
        (b.actor, b.critic, b.critic_target)
    );
    assert_eq!(
        (a.log_alpha.to_bits(), a.gamma.to_bits(), a.updates),
        (b.log_alpha.to_bits(), b.gamma.to_bits(), b.updates)
    );
    assert!(a.critic_adam.step > 0 && b.critic_adam.step == 0);
    assert!(b
        .critic_adam
        .m
        .iter()
        .chain(&b.actor_adam.v)
        .all(|&x| x == 0.0));
    let size = |d: &Path| {
        std::fs::metadata(d.join(checkpoint::MODEL_FILE))
            .unwrap()
            .len()
    };
    assert!(
        size(&dir) < size(&full),
        "{} vs {}",
        size(&dir),
        size(&full)
    );
    let header = std::fs::read(dir.join(checkpoint::MODEL_FILE)).unwrap();
    assert!(!String::from_utf8_lossy(&header).contains("optim."));
    // A sidecar that claims the moments are there.
    let meta_path = dir.join(checkpoint::META_FILE);
    let mut meta = read_json(&meta_path);
    meta.as_object_mut().unwrap().remove("optimizer");
    write_json(&meta_path, &meta);
    let err = checkpoint::load(&dir).unwrap_err().to_string();
    assert!(
        err.contains("optim.actor.m") || err.contains("parameters"),
        "{err}"
    );
}

#[test]
fn tensor_names_follow_pytorch_modules() {
    let (dir, ..) = saved("names");
    let bytes = std::fs::read(dir.join(checkpoint::MODEL_FILE)).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let w = st.tensor("actor.l0.weight").unwrap();
    assert_eq!(w.shape(), &[16, 3]); // nn.Linear(3, 16).weight
    assert_eq!(st.tensor("actor.mu.weight").unwrap().shape(), &[1, 16]);
    assert_eq!(st.tensor("actor.log_std.bias").unwrap().shape(), &[1]);
    assert_eq!(st.tensor("critic.1.l2.weight").unwrap().shape(), &[25, 16]);
    assert_eq!(
        st.tensor("critic_target.0.l0.weight").unwrap().shape(),
        &[16, 4]
    );
}

fn flip_byte(path: &Path, at: usize) {
    let mut bytes = std::fs::read(path).unwrap();
    let i = at.min(bytes.len() - 1);
    bytes[i] ^= 0x40;
    std::fs::write(path, bytes).unwrap();
}

#[test]
fn flipped_bytes_are_caught_by_the_checksum() {
    let (dir, ..) = saved("flip");
    let model = dir.join(checkpoint::MODEL_FILE);
    let len = std::fs::metadata(&model).unwrap().len() as usize;
    flip_byte(&model, len / 2);
    let err = checkpoint::load(&dir).unwrap_err();
    assert!(matches!(err, CheckpointError::Checksum { .. }), "{err}");
    assert!(err.to_string().contains("model.safetensors"), "{err}");
}

#[test]
fn truncated_replay_file_is_reported() {
    let (dir, ..) = saved("truncate");
    let replay = dir.join(checkpoint::REPLAY_FILE);
    let bytes = std::fs::read(&replay).unwrap();
    std::fs::write(&replay, &bytes[..bytes.len() / 3]).unwrap();
    let err = checkpoint::load(&dir).unwrap_err();
    assert!(matches!(err, CheckpointError::Checksum { .. }), "{err}");
}

#[test]
fn missing_sidecar_names_the_file() {
    let (dir, ..) = saved("nometa");
    std::fs::remove_file(dir.join(checkpoint::META_FILE)).unwrap();
    let err = checkpoint::load(&dir).unwrap_err();
    assert!(matches!(err, CheckpointError::Io { .. }));
    assert!(err.to_string().contains("meta.json"), "{err}");
}

#[test]
fn sidecar_that_disagrees_with_the_tensors_is_a_mismatch() {
    let (dir, ..) = saved("mismatch");
    let meta_path = dir.join(checkpoint::META_FILE);
    let mut meta: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&meta_path).unwrap()).unwrap();
    meta["config"]["learner"]["actor_hidden"] = serde_json::json!([32]);
    std::fs::write(&meta_path, serde_json::to_vec(&meta).unwrap()).unwrap();
    let err = checkpoint::load(&dir).unwrap_err();
    assert!(
        matches!(&err, CheckpointError::Mismatch { name, .. } if name == "actor.l0.weight"),
        "{err}"
    );
}

#[test]
fn future_format_versions_are_refused() {
    let (dir, ..) = saved("version");
    let meta_path = dir.join(checkpoint::META_FILE);
    let text = std::fs::read_to_string(&meta_path).unwrap();
    std::fs::write(
        &meta_path,
        text.replace("\"format_version\": 1", "\"format_version\": 99"),
    )
    .unwrap();
    assert!(matches!(
        checkpoint::load(&dir),
        Err(CheckpointError::Version { found: 99 })
    ));
}

/// The interface of a small goal task: 2 observations, a 3-value goal, 1 action.
fn goal_task() -> TaskInterface {
    TaskInterface {
        name: "test:goal".into(),
        obs_dim: 2,
        action_low: vec![-1.0],
        action_high: vec![1.0],
        max_episode_steps: 5,
        control_timestep: 0.04,
        goal: Some(GoalRule {
            goal_dim: 3,
            distance_threshold: 0.05,
            reward: GoalRewardKind::Sparse,
        }),
    }
}

/// A hindsight buffer whose ring has wrapped, with an episode in progress, saved with an
/// untrained learner of [`goal_task`].
fn her_saved(name: &str) -> (CkptDir, HerReplayBuffer) {
    let mut config = small_config();
    config.train.buffer_size = 23;
    let mut rng = Rng::seed_from_u64(5);
    let (o, g, a) = (2, 3, 1);
    let learner = Learner::new(config.learner.clone(), o + g, a, &mut rng).unwrap();
    let mut her = HerReplayBuffer::new(23, o, g, a, HerConfig::default());
    for k in 0..61u32 {
        let x = k as f32 * 0.01;
        her.push(HerStep {
            obs: &[x, -x],
            achieved_goal: &[x, 0.0, 1.0],
            desired_goal: &[0.5, 0.5, x],
            action: &[x.cos()],
            reward: -1.0,
            next_obs: &[x + 0.01, -x],
            next_achieved_goal: &[x + 0.01, 0.0, 1.0],
            terminated: false,
            truncated: k % 5 == 4,
        })
        .unwrap();
    }
    assert!(
        her.in_progress_len() > 0,
        "the test wants an episode in progress"
    );
    let dir = CkptDir::new(name);
    let memory = Memory::Her(her.clone());
    checkpoint::save(Save::new(&dir, &config, &goal_task(), &learner).with_memory(&memory))
        .unwrap();
    (dir, her)
}

/// A goal task's hindsight buffer survives a checkpoint exactly: same live rows in the same
/// slots (the ring has wrapped and evicted whole episodes), same bookkeeping, an episode in
/// progress included, so sampling after a resume is what it would have been.
#[test]
fn hindsight_buffers_round_trip_exactly() {
    let (dir, her) = her_saved("her");
    let (o, g, a) = her.dims();
    let mut ckpt = checkpoint::load(&dir).unwrap();
    assert!(ckpt.replay.is_none());
    assert_eq!(ckpt.task_interface(), Some(&goal_task()));
    let back = ckpt.her.take().expect("hindsight buffer restored");
    // Evicted slots are not saved (they are never read again); every live one is.
    assert_eq!(back.snapshot(), her.snapshot());
    assert_eq!(
        (back.len(), back.episodes(), back.in_progress_len()),
        (her.len(), her.episodes(), her.in_progress_len())
    );
    // Same draws from the same seed.
    let reward = |ach: &[f32], des: &[f32]| if ach[0] == des[0] { 0.0 } else { -1.0 };
    let (mut b1, mut b2) = (Batch::zeros(8, o + g, a), Batch::zeros(8, o + g, a));
    her.sample_into(&mut b1, &reward, &mut Rng::seed_from_u64(9))
        .unwrap();
    back.sample_into(&mut b2, &reward, &mut Rng::seed_from_u64(9))
        .unwrap();
    assert_eq!(b1, b2);
}

const INDEX_COLUMNS: [&str; 3] = ["her.episode_id", "her.episode_step", "her.episode_length"];

/// FNV-1a 64, hex: the sidecar's checksum of a tensor file.
fn fnv1a(bytes: &[u8]) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!("{h:016x}")
}

fn read_json(path: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

fn write_json(path: &Path, value: &serde_json::Value) {
    std::fs::write(path, serde_json::to_vec_pretty(value).unwrap()).unwrap();
}

#[test]
fn hindsight_episode_columns_are_stored_as_integers() {
    let (dir, her) = her_saved("her-dtypes");
    let bytes = std::fs::read(dir.join(checkpoint::REPLAY_FILE)).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let dtype = |name: &str| st.tensor(name).unwrap().dtype();
    use safetensors::Dtype;
    assert_eq!(dtype("her.episode_id"), Dtype::U64);
    assert_eq!(dtype("her.episode_step"), Dtype::U32);
    assert_eq!(dtype("her.episode_length"), Dtype::U32);
    assert_eq!(dtype("her.obs"), Dtype::F32);
    let ids = st.tensor("her.episode_id").unwrap();
    let first = u64::from_le_bytes(ids.data()[..8].try_into().unwrap());
    assert_eq!(first, her.snapshot().ep_id[0]);
    assert_eq!(ids.shape(), &[her.snapshot().rows()]);
}

/// Rewrites a checkpoint into the layout saved before checkpoints recorded their task and
/// stored episode bookkeeping as integers: the three index columns as F64, no `task` in
/// `meta.json` (with the replay checksum fixed, as the old writer computed it).
fn make_old_style(dir: &Path) {
    let replay = dir.join(checkpoint::REPLAY_FILE);
    let bytes = std::fs::read(&replay).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let mut tensors: Vec<(String, safetensors::Dtype, Vec<usize>, Vec<u8>)> = Vec::new();
    for (name, view) in st.tensors() {
        let (dtype, data) = if INDEX_COLUMNS.contains(&name.as_str()) {
            let width = view.data().len() / view.shape()[0].max(1);
            let as_f64: Vec<u8> = view
                .data()
                .chunks_exact(width.max(1))
                .flat_map(|b| {
                    let x = match b.len() {
                        8 => u64::from_le_bytes(b.try_into().unwrap()),
                        _ => u32::from_le_bytes(b.try_into().unwrap()).into(),
                    };
                    (x as f64).to_le_bytes()
                })
                .collect();
            (safetensors::Dtype::F64, as_f64)
        } else {
            (view.dtype(), view.data().to_vec())
        };
        tensors.push((name, dtype, view.shape().to_vec(), data));
    }
    let views: Vec<(String, safetensors::tensor::TensorView<'_>)> = tensors
        .iter()
        .map(|(n, d, s, b)| {
            let view = safetensors::tensor::TensorView::new(*d, s.clone(), b).unwrap();
            (n.clone(), view)
        })
        .collect();
    let info =
        std::collections::HashMap::from([("format".to_string(), "egtqc-checkpoint".to_string())]);
    let old = safetensors::serialize(views, Some(info)).unwrap();
    std::fs::write(&replay, &old).unwrap();
    let meta_path = dir.join(checkpoint::META_FILE);
    let mut meta = read_json(&meta_path);
    let map = meta.as_object_mut().unwrap();
    assert!(map.remove("task").is_some());
    map.insert("replay_checksum".into(), fnv1a(&old).into());
    write_json(&meta_path, &meta);
}

#[test]
fn old_checkpoints_with_f64_episode_columns_and_no_interface_still_load() {
    let (dir, her) = her_saved("her-old");
    make_old_style(&dir);
    let bytes = std::fs::read(dir.join(checkpoint::REPLAY_FILE)).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    for name in INDEX_COLUMNS {
        assert_eq!(st.tensor(name).unwrap().dtype(), safetensors::Dtype::F64);
    }
    let mut ckpt = checkpoint::load(&dir).unwrap();
    assert_eq!(ckpt.task_interface(), None);
    assert_eq!(ckpt.her.take().unwrap().snapshot(), her.snapshot());
}

#[test]
fn non_integer_episode_ids_are_refused() {
    let (dir, _) = her_saved("her-badtype");
    make_old_style(&dir);
    // F64 ids that are not integers cannot come from any writer.
    let replay = dir.join(checkpoint::REPLAY_FILE);
    let bytes = std::fs::read(&replay).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let ids = st.tensor("her.episode_id").unwrap();
    let offset = ids.data().as_ptr() as usize - bytes.as_ptr() as usize;
    let mut patched = bytes.clone();
    patched[offset..offset + 8].copy_from_slice(&0.5f64.to_le_bytes());
    std::fs::write(&replay, &patched).unwrap();
    let meta_path = dir.join(checkpoint::META_FILE);
    let mut meta = read_json(&meta_path);
    meta["replay_checksum"] = fnv1a(&patched).into();
    write_json(&meta_path, &meta);
    let err = checkpoint::load(&dir).unwrap_err();
    assert!(
        matches!(err, CheckpointError::Tensors { .. }) && err.to_string().contains("episode_id"),
        "{err}"
    );
}

#[test]
fn an_interface_that_does_not_fit_the_networks_is_refused() {
    let (dir, ..) = saved("interface");
    let ckpt = checkpoint::load(&dir).unwrap();
    assert_eq!(ckpt.task_interface(), Some(&pendulum()));
    let meta_path = dir.join(checkpoint::META_FILE);
    let mut meta = read_json(&meta_path);
    meta["task"]["obs_dim"] = 4.into();
    write_json(&meta_path, &meta);
    let err = checkpoint::load(&dir).unwrap_err();
    assert!(
        matches!(
            &err,
            CheckpointError::Interface {
                interface: 4,
                checkpoint: 3,
                ..
            }
        ),
        "{err}"
    );
    assert!(err.to_string().contains("policy input"), "{err}");

    // Saving refuses one too, before writing anything.
    let other = dir.with_extension("refused");
    let (config, learner) = (small_config(), ckpt.learner);
    let mut wide = pendulum();
    wide.action_low.push(-1.0);
    wide.action_high.push(1.0);
    let err = checkpoint::save(Save::new(&other, &config, &wide, &learner)).unwrap_err();
    assert!(
        matches!(
            &err,
            CheckpointError::Interface {
                interface: 2,
                checkpoint: 1,
                ..
            }
        ),
        "{err}"
    );
    assert!(!other.exists());
}

#[test]
fn recording_an_interface_rewrites_only_the_sidecar() {
    let (dir, her) = her_saved("her-upgrade");
    make_old_style(&dir);
    let files = |dir: &Path| {
        [checkpoint::MODEL_FILE, checkpoint::REPLAY_FILE]
            .map(|f| std::fs::read(dir.join(f)).unwrap())
    };
    let before = files(&dir);
    let mut wrong = goal_task();
    wrong.goal.as_mut().unwrap().goal_dim = 2;
    let err = checkpoint::record_task_interface(&dir, &wrong).unwrap_err();
    assert!(matches!(err, CheckpointError::Interface { .. }), "{err}");
    assert_eq!(checkpoint::load_meta(&dir).unwrap().task, None);

    let (meta, changed) = checkpoint::record_task_interface(&dir, &goal_task()).unwrap();
    assert!(changed);
    assert_eq!(meta.task_interface(), Some(&goal_task()));
    assert_eq!(files(&dir), before, "tensor files untouched");
    let mut ckpt = checkpoint::load(&dir).unwrap();
    assert_eq!(ckpt.task_interface(), Some(&goal_task()));
    assert_eq!(ckpt.her.take().unwrap().snapshot(), her.snapshot());
    let (_, changed) = checkpoint::record_task_interface(&dir, &goal_task()).unwrap();
    assert!(!changed, "a recorded interface is left alone");
}

/// A DMC checkpoint saved before interfaces carried the registry name records `walker-walk`
/// beside a run file that says `dmc:walker-walk`: every reader sees the registry name (so the
/// node's `--task` check and `egtqc checkpoint export` need no reading of their own), a copy
/// records it, and a name the run file does not confirm is left for the task checks.
#[test]
fn a_legacy_dmc_interface_name_is_read_as_the_registry_name() {
    let (dir, _, _, _) = saved("legacy-name");
    let name_as = |interface: &str| {
        let path = dir.join(checkpoint::META_FILE);
        let text = std::fs::read_to_string(&path).unwrap();
        let mut meta: serde_json::Value = serde_json::from_str(&text).unwrap();
        meta["config"]["train"]["task"] = "dmc:walker-walk".into();
        meta["task"]["name"] = interface.into();
        std::fs::write(&path, serde_json::to_vec_pretty(&meta).unwrap()).unwrap();
    };
    let name = |meta: &checkpoint::CheckpointMeta| meta.task.as_ref().unwrap().name.clone();
    name_as("walker-walk");
    assert_eq!(
        name(&checkpoint::load_meta(&dir).unwrap()),
        "dmc:walker-walk"
    );
    let ckpt = checkpoint::load(&dir).unwrap();
    assert_eq!(name(&ckpt.meta), "dmc:walker-walk");
    let copy = CkptDir::new("legacy-name-copy");
    let task = ckpt.task_interface().unwrap();
    checkpoint::save(Save::new(&copy, &ckpt.meta.config, task, &ckpt.learner)).unwrap();
    let saved = std::fs::read_to_string(copy.join(checkpoint::META_FILE)).unwrap();
    assert!(saved.contains(r#""name": "dmc:walker-walk""#), "{saved}");

    name_as("hopper-hop");
    assert_eq!(name(&checkpoint::load_meta(&dir).unwrap()), "hopper-hop");
}

/// A goal-task learner with observation normalization whose statistics have seen a few steps,
/// saved without replay (as the zoo saves).
fn normalized_saved(name: &str) -> (CkptDir, Learner) {
    let mut config = small_config();
    config.train.normalize = Some(NormalizeConfig::default());
    let mut rng = Rng::seed_from_u64(5);
    let mut learner = Learner::new(config.learner.clone(), 5, 1, &mut rng).unwrap();
    let mut n = ObsNormalizer::new(NormalizeConfig::default(), 2, Some(3));
    for k in 0..10 {
        let x = k as f32;
        n.observe(&[x, 2.0 * x, 0.5, 0.5, x], Some(&[x, 0.0, 1.0]));
    }
    learner.set_normalizer(Some(n)).unwrap();
    let dir = CkptDir::new(name);
    checkpoint::save(Save::new(&dir, &config, &goal_task(), &learner)).unwrap();
    (dir, learner)
}

/// Rewrites one F64 tensor of `model.safetensors` (and the sidecar's checksum), as a damaged
/// or hand-edited checkpoint would have it.
fn replace_f64_tensor(dir: &Path, name: &str, values: &[f64]) {
    use safetensors::tensor::{Dtype, TensorView};
    let path = dir.join(checkpoint::MODEL_FILE);
    let bytes = std::fs::read(&path).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let new: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    let mut owned: Vec<(String, Dtype, Vec<usize>, Vec<u8>)> = st
        .tensors()
        .into_iter()
        .map(|(n, t)| (n, t.dtype(), t.shape().to_vec(), t.data().to_vec()))
        .collect();
    for t in &mut owned {
        if t.0 == name {
            t.2 = vec![values.len()];
            t.3 = new.clone();
        }
    }
    let views: Vec<(String, TensorView<'_>)> = owned
        .iter()
        .map(|(n, d, s, b)| (n.clone(), TensorView::new(*d, s.clone(), b).unwrap()))
        .collect();
    let out = safetensors::serialize(views, None).unwrap();
    std::fs::write(&path, &out).unwrap();
    let meta = dir.join(checkpoint::META_FILE);
    let mut json = read_json(&meta);
    json["model_checksum"] = serde_json::Value::String(fnv1a(&out));
    write_json(&meta, &json);
}

/// The statistics live in the checkpoint and come back exactly; the loaded policy acts as the
/// saved one (it normalizes its input the same way).
#[test]
fn normalization_statistics_round_trip_and_the_policy_acts_alike() {
    let (dir, mut learner) = normalized_saved("normalize");
    let mut ckpt = checkpoint::load(&dir).unwrap();
    assert_eq!(ckpt.learner.normalizer(), learner.normalizer());
    let input = [3.0f32, 1.0, 0.2, 0.9, 4.0];
    let (mut a, mut b) = ([0.0f32], [0.0f32]);
    let mut rng = Rng::seed_from_u64(0);
    learner.act(&input, true, &mut rng, &mut a);
    ckpt.learner.act(&input, true, &mut rng, &mut b);
    assert_eq!(a, b);
    // …and differently from the raw networks: the statistics are applied.
    learner.set_normalizer(None).unwrap();
    learner.act(&input, true, &mut rng, &mut b);
    assert_ne!(a, b);
}

/// Statistics of the wrong length, with NaN or a negative variance are refused, naming the
/// tensor; so is a learner whose normalizer the run file does not declare.
#[test]
fn bad_normalization_statistics_are_refused_by_name() {
    for (tensor, values, want) in [
        (
            "normalize.obs.mean",
            vec![0.0; 3],
            "normalize.obs.mean has 3 values, expected 2",
        ),
        (
            "normalize.goal.var",
            vec![1.0, f64::NAN, 1.0],
            "normalize.goal.var holds a non-finite",
        ),
        (
            "normalize.obs.var",
            vec![1.0, -0.5],
            "normalize.obs.var holds a negative",
        ),
    ] {
        let (dir, _) = normalized_saved("normalize-bad");
        replace_f64_tensor(&dir, tensor, &values);
        let err = checkpoint::load(&dir).unwrap_err();
        assert!(matches!(err, CheckpointError::Normalize { .. }), "{err:?}");
        let chain = anyhow_chain(&err);
        assert!(chain.contains(want), "{chain}");
    }
    let (_, learner) = normalized_saved("normalize-undeclared");
    let dir = CkptDir::new("normalize-undeclared-2");
    let err =
        checkpoint::save(Save::new(&dir, &small_config(), &goal_task(), &learner)).unwrap_err();
    assert!(
        matches!(err, CheckpointError::NormalizerConfig { learner: true }),
        "{err}"
    );
}

/// The error and its causes, joined as the binaries print them.
fn anyhow_chain(err: &dyn std::error::Error) -> String {
    let mut out = err.to_string();
    let mut cause = err.source();
    while let Some(c) = cause {
        out.push_str(": ");
        out.push_str(&c.to_string());
        cause = c.source();
    }
    out
}
