//! Checkpoints: a safetensors file of every learned tensor plus a JSON sidecar.
//!
//! Layout of a checkpoint directory:
//! - `model.safetensors`: `actor.*`, `critic.{n}.l{i}.*`, `critic_target.*` in PyTorch
//!   `nn.Linear` layout and names (so `safetensors.torch.load_file` gives a state dict), the
//!   flat Adam moments `optim.{actor,critic,log_alpha}.{m,v}`, `log_alpha` (F32), and
//!   `gamma`, `velocity` (F64, see [`crate::discount`]).
//! - `replay.safetensors` (optional): the replay buffer's slots, with its cursor in the sidecar;
//!   for goal tasks the hindsight buffer's live rows (`her.*`), with its
//!   bookkeeping in the sidecar, so goal-task runs resume and online learning continues on the
//!   trained data. Episode ids are U64, steps and lengths U32; checkpoints written before
//!   that stored them as F64 and still load.
//! - `meta.json`: format version, dimensions, the task's [`TaskInterface`] (absent in
//!   checkpoints saved before it was recorded; `egtqc checkpoint upgrade` adds it), the run
//!   configuration, counters, RNG state and an FNV-1a checksum of each tensor file.
//!
//! # A save replaces the whole folder at once
//! The three files only make sense together (the sidecar's checksums name the tensor files'
//! bytes), so a save never rewrites them one by one in place: a crash between two renames
//! would leave a sidecar whose checksum disagrees with its model, and neither the old nor the
//! new checkpoint would load. Instead [`save`] writes the new checkpoint into a fresh sibling
//! folder `<name>.tmp-<pid>`, flushes every file and the folder to disk, then sets the
//! previous folder aside as `<name>.old-<pid>`, renames the new one to `<name>`, flushes the
//! parent, and only then deletes the previous one. Every moment of that leaves one complete,
//! consistent checkpoint to read:
//! - before the first rename, `<name>` is the previous checkpoint, untouched;
//! - between the two renames `<name>` is missing, and [`load`] / [`load_meta`] read the
//!   previous checkpoint where it was set aside (the next [`save`] puts it back first);
//! - after the second, `<name>` is the new checkpoint; leftovers are deleted by the next save.
//!
//! Swapping folders rather than letting the sidecar name tensor files of new names keeps the
//! layout exactly what it was: the same three fixed names, so every existing checkpoint loads,
//! older builds load new ones, `safetensors.torch.load_file("model.safetensors")` keeps
//! working, and the tensor files keep their bytes (studies compare them byte for byte); nor
//! are there orphaned tensor files to collect. Because the folder is replaced whole, [`save`]
//! refuses a target folder that holds anything but a checkpoint's files
//! ([`CheckpointError::NotACheckpoint`]) instead of deleting it.

use std::borrow::Cow;
use std::collections::HashMap;
use std::ffi::OsString;
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::actor::Actor;
use crate::critic::critic_shape;
use crate::env::TaskInterface;
use crate::her::{HerReplayBuffer, HerSnapshot};
use crate::memory::Memory;
use crate::naming::{actor_tensors, critic_tensors, NamedRange};
use crate::nn::{Adam, AdamConfig};
use crate::normalize::{NormalizeError, ObsNormalizer};
use crate::replay::ReplayBuffer;
use crate::rng::Rng;
use crate::run_config::RunConfig;
use crate::tqc::{Learner, LearnerState};

/// Version of the checkpoint layout.
pub const FORMAT_VERSION: u32 = 1;
/// Tensor file of a checkpoint directory.
pub const MODEL_FILE: &str = "model.safetensors";
/// Replay file of a checkpoint directory.
pub const REPLAY_FILE: &str = "replay.safetensors";
/// Sidecar of a checkpoint directory.
pub const META_FILE: &str = "meta.json";

/// Why a checkpoint could not be written or read.
#[derive(Debug, Error)]
pub enum CheckpointError {
    /// File system error.
    #[error("{path}")]
    Io {
        /// Path involved.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// The sidecar is missing fields or not JSON.
    #[error("{path}: not a valid checkpoint sidecar: {message}")]
    Meta {
        /// Path of meta.json.
        path: PathBuf,
        /// Parser message.
        message: String,
    },
    /// A layout this build cannot read.
    #[error(
        "checkpoint format version {found} is not supported (this build reads {FORMAT_VERSION})"
    )]
    Version {
        /// Version found.
        found: u32,
    },
    /// The file's bytes differ from what the sidecar recorded.
    #[error("{path}: checksum mismatch (file corrupt or from another save)")]
    Checksum {
        /// File.
        path: PathBuf,
    },
    /// The tensor file does not parse.
    #[error("{path}: invalid safetensors data: {message}")]
    Tensors {
        /// File.
        path: PathBuf,
        /// Parser message.
        message: String,
    },
    /// A tensor is absent.
    #[error("{path}: tensor {name} is missing")]
    MissingTensor {
        /// File.
        path: PathBuf,
        /// Tensor name.
        name: String,
    },
    /// A tensor has another shape or type than the configuration implies.
    #[error("{path}: tensor {name} is {found}, expected {expected}")]
    Mismatch {
        /// File.
        path: PathBuf,
        /// Tensor name.
        name: String,
        /// What was found.
        found: String,
        /// What was expected.
        expected: String,
    },
    /// Observation-normalization statistics that cannot be used (wrong length, NaN, a
    /// negative variance), or a normalizer without `[train.normalize]` (or the reverse).
    #[error("{path}: observation normalization")]
    Normalize {
        /// File.
        path: PathBuf,
        /// What is wrong, naming the tensor.
        source: NormalizeError,
    },
    /// The learner normalizes its inputs and the run file has no `[train.normalize]`, or the
    /// reverse: the saved policy would act on other inputs than it was trained on.
    #[error(
        "the learner {} its inputs but the run file {} [train.normalize]",
        if *learner { "normalizes" } else { "does not normalize" },
        if *learner { "has no" } else { "has" }
    )]
    NormalizerConfig {
        /// Whether the learner has statistics.
        learner: bool,
    },
    /// The tensors do not form a valid learner.
    #[error("checkpoint does not fit its configuration")]
    Learner(#[from] crate::tqc::LearnerError),
    /// Invalid configuration inside the sidecar.
    #[error("checkpoint configuration is invalid")]
    Config(#[from] crate::run_config::RunConfigError),
    /// The task interface does not fit the networks (or the hindsight buffer) it is saved
    /// with.
    #[error(
        "the interface of task {task} does not fit the checkpoint: {what} is {interface} in \
         the interface, {checkpoint} in the checkpoint"
    )]
    Interface {
        /// The interface's task name.
        task: String,
        /// The size that differs, e.g. `policy input (observation + goal)`.
        what: &'static str,
        /// That size according to the interface.
        interface: usize,
        /// That size according to the networks or the buffer.
        checkpoint: usize,
    },
    /// The folder to save into holds something a checkpoint does not; a save replaces the
    /// folder as a whole, so it would be lost.
    #[error(
        "{path}: {entry} is not part of a checkpoint, so the folder is not replaced (save into \
         a new folder or an existing checkpoint)"
    )]
    NotACheckpoint {
        /// The folder.
        path: PathBuf,
        /// What it holds that a checkpoint does not.
        entry: String,
    },
}

/// Where the trainer stood when it saved, for exact resumption.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainerProgress {
    /// Environment steps done.
    pub step: u64,
    /// Episodes finished.
    pub episodes: u64,
    /// The trainer's random state.
    pub rng: Rng,
    /// Best evaluation mean return so far.
    pub best_eval_return: Option<f64>,
}

/// The sidecar.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct CheckpointMeta {
    /// Layout version.
    pub format_version: u32,
    /// Observation size.
    pub obs_dim: usize,
    /// Action size.
    pub act_dim: usize,
    /// What the policy needs to know of its task (sizes, action bounds, control period, goal
    /// rule); absent in checkpoints saved before it was recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub task: Option<TaskInterface>,
    /// The run's configuration (learner shapes come from here).
    pub config: RunConfig,
    /// Gradient steps taken.
    pub updates: u64,
    /// Adam step counters of actor, critic, log α.
    pub adam_steps: [u64; 3],
    /// Trainer progress, absent for checkpoints saved outside the trainer.
    pub progress: Option<TrainerProgress>,
    /// Transitions in `replay.safetensors` (0: no replay file).
    pub replay_len: usize,
    /// The replay buffer's write cursor (slot of the next insertion).
    pub replay_cursor: usize,
    /// FNV-1a 64 of `model.safetensors`, hex.
    pub model_checksum: String,
    /// FNV-1a 64 of `replay.safetensors`, hex (empty without replay).
    pub replay_checksum: String,
    /// Bookkeeping of a saved hindsight buffer (goal tasks); its rows are in
    /// `replay.safetensors`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub her: Option<HerMeta>,
}

/// The scalar state of a saved [`HerReplayBuffer`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HerMeta {
    /// Observation size without the goal.
    pub obs_dim: usize,
    /// Goal size.
    pub goal_dim: usize,
    /// Ring slot of the oldest stored step.
    pub head: usize,
    /// Steps of complete episodes.
    pub n_complete: usize,
    /// Complete episodes stored.
    pub n_episodes: usize,
    /// Steps of the episode in progress.
    pub cur_len: usize,
    /// Id of the episode in progress.
    pub cur_id: u64,
}

/// A loaded checkpoint.
#[derive(Debug)]
pub struct Checkpoint {
    /// The sidecar.
    pub meta: CheckpointMeta,
    /// The learner, ready to act or to keep training.
    pub learner: Learner,
    /// The replay buffer, when it was saved.
    pub replay: Option<ReplayBuffer>,
    /// The hindsight buffer of a goal task, when it was saved.
    pub her: Option<HerReplayBuffer>,
}

impl CheckpointMeta {
    /// The task interface the checkpoint was saved with, if it records one.
    pub fn task_interface(&self) -> Option<&TaskInterface> {
        self.task.as_ref()
    }

    /// Checks that `task` fits this checkpoint: its observation plus goal is the networks'
    /// input, its action size theirs, and a saved hindsight buffer has its observation and
    /// goal sizes.
    ///
    /// # Errors
    /// [`CheckpointError::Interface`] naming the first size that differs.
    pub fn check_interface(&self, task: &TaskInterface) -> Result<(), CheckpointError> {
        let her = self.her.as_ref();
        check_interface(
            task,
            self.obs_dim,
            self.act_dim,
            her.map(|h| (h.obs_dim, h.goal_dim)),
        )
    }
}

/// The checks of [`CheckpointMeta::check_interface`], for a learner with `input` inputs and
/// `act_dim` actions and, for a hindsight buffer, its `(obs_dim, goal_dim)`.
fn check_interface(
    task: &TaskInterface,
    input: usize,
    act_dim: usize,
    her: Option<(usize, usize)>,
) -> Result<(), CheckpointError> {
    let goal = task.goal_dim().unwrap_or(0);
    let mut sizes = vec![
        (
            "policy input (observation + goal)",
            task.policy_input_dim(),
            input,
        ),
        ("the action size", task.act_dim(), act_dim),
        (
            "the number of upper action bounds",
            task.action_high.len(),
            act_dim,
        ),
    ];
    if let Some((o, g)) = her {
        sizes.push(("the hindsight buffer's observation size", task.obs_dim, o));
        sizes.push(("the hindsight buffer's goal size", goal, g));
    }
    match sizes.into_iter().find(|(_, i, c)| i != c) {
        Some((what, interface, checkpoint)) => Err(CheckpointError::Interface {
            task: task.name.clone(),
            what,
            interface,
            checkpoint,
        }),
        None => Ok(()),
    }
}

impl Checkpoint {
    /// The task interface the checkpoint was saved with, if it records one.
    pub fn task_interface(&self) -> Option<&TaskInterface> {
        self.meta.task_interface()
    }

    /// The saved experience as the trainer's storage, if any was saved.
    pub fn take_memory(&mut self) -> Option<Memory> {
        match (self.replay.take(), self.her.take()) {
            (Some(r), _) => Some(Memory::Plain(r)),
            (None, Some(h)) => Some(Memory::Her(h)),
            (None, None) => None,
        }
    }
}

fn fnv1a(bytes: &[u8]) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!("{h:016x}")
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> CheckpointError + '_ {
    move |source| CheckpointError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn f32_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

fn f64_bytes(v: &[f64]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

fn u64_bytes(v: &[u64]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

fn u32_bytes(v: &[u32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// Tensors to write: name, dtype, shape, bytes.
type Entry = (String, Dtype, Vec<usize>, Vec<u8>);

fn named_entries(names: &[NamedRange], flat: &[f32], out: &mut Vec<Entry>) {
    for t in names {
        out.push((
            t.name.clone(),
            Dtype::F32,
            t.shape.clone(),
            f32_bytes(&flat[t.range.clone()]),
        ));
    }
}

fn serialize(entries: &[Entry], path: &Path) -> Result<Vec<u8>, CheckpointError> {
    let tensor_err = |e: safetensors::SafeTensorError| CheckpointError::Tensors {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    let views = entries
        .iter()
        .map(|(name, dtype, shape, bytes)| {
            TensorView::new(*dtype, shape.clone(), bytes)
                .map(|v| (name.clone(), v))
                .map_err(tensor_err)
        })
        .collect::<Result<Vec<_>, _>>()?;
    let info = HashMap::from([("format".to_string(), "egtqc-checkpoint".to_string())]);
    safetensors::serialize(views, Some(info)).map_err(tensor_err)
}

/// Writes `bytes` to the new file `path` and flushes it to disk, so that a rename publishing
/// it can never publish a file whose data was still only in memory when the power went.
fn write_synced(path: &Path, bytes: &[u8]) -> Result<(), CheckpointError> {
    let mut file = fs::File::create(path).map_err(io_err(path))?;
    file.write_all(bytes).map_err(io_err(path))?;
    file.sync_all().map_err(io_err(path))
}

/// The folder `path` is in (`.` for a bare name).
fn parent_of(path: &Path) -> &Path {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    }
}

/// Flushes the entries of `dir` (names created or renamed in it) to disk. Only Unix can
/// open a folder for that; elsewhere the renames are left to the file system.
fn sync_dir(dir: &Path) -> Result<(), CheckpointError> {
    #[cfg(unix)]
    fs::File::open(dir)
        .and_then(|f| f.sync_all())
        .map_err(io_err(dir))?;
    #[cfg(not(unix))]
    let _ = dir;
    Ok(())
}

/// Writes `bytes` to `path` through a temporary file and a rename, so readers never see a
/// half-written file. For a file that stands alone ([`record_task_interface`] rewriting
/// only the sidecar); a whole checkpoint is replaced by [`save`]'s folder swap.
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), CheckpointError> {
    let tmp = path.with_extension("tmp");
    write_synced(&tmp, bytes)?;
    fs::rename(&tmp, path).map_err(io_err(path))?;
    sync_dir(parent_of(path))
}

/// Serializes `entries` into the new file `path`; returns the file's checksum.
fn write_tensors(entries: &[Entry], path: &Path) -> Result<String, CheckpointError> {
    let bytes = serialize(entries, path)?;
    write_synced(path, &bytes)?;
    Ok(fnv1a(&bytes))
}

/// How many values a row of a hindsight column holds.
#[derive(Clone, Copy, Debug)]
enum Width {
    Obs,
    Goal,
    Action,
    One,
}

impl Width {
    /// The column's tensor shape for `rows` rows of a buffer with `(obs, goal, action)` sizes.
    fn shape(self, rows: usize, (o, g, a): (usize, usize, usize)) -> Vec<usize> {
        match self {
            Width::Obs => vec![rows, o],
            Width::Goal => vec![rows, g],
            Width::Action => vec![rows, a],
            Width::One => vec![rows],
        }
    }
}

/// One column of a [`HerSnapshot`], by element type.
enum Column<'a> {
    F32(&'a mut Vec<f32>),
    U64(&'a mut Vec<u64>),
    U32(&'a mut Vec<u32>),
}

/// A hindsight column: tensor name, row width, and the snapshot field it holds.
type HerColumn = (&'static str, Width, fn(&mut HerSnapshot) -> Column<'_>);

/// The tensors of a saved hindsight buffer, in file order. Saving and loading both walk this
/// table; each tensor has its field's element type (F32, U64 episode ids, U32 steps and
/// lengths).
const HER_COLUMNS: [HerColumn; 11] = [
    ("her.obs", Width::Obs, |s| Column::F32(&mut s.obs)),
    ("her.achieved_goal", Width::Goal, |s| {
        Column::F32(&mut s.achieved_goal)
    }),
    ("her.desired_goal", Width::Goal, |s| {
        Column::F32(&mut s.desired_goal)
    }),
    ("her.action", Width::Action, |s| Column::F32(&mut s.action)),
    ("her.reward", Width::One, |s| Column::F32(&mut s.reward)),
    ("her.next_obs", Width::Obs, |s| Column::F32(&mut s.next_obs)),
    ("her.next_achieved_goal", Width::Goal, |s| {
        Column::F32(&mut s.next_achieved_goal)
    }),
    ("her.terminated", Width::One, |s| {
        Column::F32(&mut s.terminated)
    }),
    ("her.episode_id", Width::One, |s| Column::U64(&mut s.ep_id)),
    ("her.episode_step", Width::One, |s| Column::U32(&mut s.ep_t)),
    ("her.episode_length", Width::One, |s| {
        Column::U32(&mut s.ep_len)
    }),
];

/// The learner's tensors: networks, Adam moments, log α, γ_H and its velocity.
fn model_entries(learner: &Learner, state: &LearnerState) -> Vec<Entry> {
    let actor_shape = learner.actor().net().shape();
    let cshape = learner.critic().shape();
    let mut entries = Vec::new();
    named_entries(
        &actor_tensors(actor_shape, "actor"),
        &state.actor,
        &mut entries,
    );
    named_entries(
        &critic_tensors(cshape, "critic"),
        &state.critic,
        &mut entries,
    );
    let target = critic_tensors(cshape, "critic_target");
    named_entries(&target, &state.critic_target, &mut entries);
    for (name, adam) in [
        ("actor", &state.actor_adam),
        ("critic", &state.critic_adam),
        ("log_alpha", &state.alpha_adam),
    ] {
        for (moment, v) in [("m", &adam.m), ("v", &adam.v)] {
            let name = format!("optim.{name}.{moment}");
            entries.push((name, Dtype::F32, vec![v.len()], f32_bytes(v)));
        }
    }
    let log_alpha = f32_bytes(&[state.log_alpha]);
    entries.push(("log_alpha".into(), Dtype::F32, vec![1], log_alpha));
    for (name, x) in [("gamma", state.gamma), ("velocity", state.velocity)] {
        entries.push((name.into(), Dtype::F64, vec![1], f64_bytes(&[x])));
    }
    for t in learner
        .normalizer()
        .map(ObsNormalizer::tensors)
        .unwrap_or_default()
    {
        let shape = vec![t.values.len()];
        entries.push((t.name, Dtype::F64, shape, f64_bytes(&t.values)));
    }
    entries
}

/// The observation-normalization statistics a checkpoint's `[train.normalize]` asks for.
fn load_normalizer(
    r: &Reader<'_>,
    meta: &CheckpointMeta,
) -> Result<Option<ObsNormalizer>, CheckpointError> {
    let Some(config) = meta.config.train.normalize else {
        return Ok(None);
    };
    let goal_dim = meta.task.as_ref().and_then(TaskInterface::goal_dim);
    let obs_dim = meta.obs_dim.saturating_sub(goal_dim.unwrap_or(0));
    let mut failed = None;
    let read = |name: &str| match r.f64_vector(name) {
        Ok(v) => Some(v),
        Err(CheckpointError::MissingTensor { .. }) => None,
        Err(e) => {
            failed.get_or_insert(e);
            None
        }
    };
    let normalizer = ObsNormalizer::from_tensors(config, obs_dim, goal_dim, read);
    if let Some(e) = failed {
        return Err(e);
    }
    normalizer
        .map(Some)
        .map_err(|source| CheckpointError::Normalize {
            path: r.path.to_path_buf(),
            source,
        })
}

/// The live rows of a hindsight buffer as tensors ([`HER_COLUMNS`]), and its bookkeeping.
fn her_entries(her: &HerReplayBuffer) -> (Vec<Entry>, HerMeta) {
    let mut snap = her.snapshot();
    let (rows, dims) = (snap.rows(), her.dims());
    let entries = HER_COLUMNS
        .iter()
        .map(|&(name, width, field)| {
            let (dtype, bytes) = match field(&mut snap) {
                Column::F32(v) => (Dtype::F32, f32_bytes(v)),
                Column::U64(v) => (Dtype::U64, u64_bytes(v)),
                Column::U32(v) => (Dtype::U32, u32_bytes(v)),
            };
            (name.to_string(), dtype, width.shape(rows, dims), bytes)
        })
        .collect();
    let meta = HerMeta {
        obs_dim: dims.0,
        goal_dim: dims.1,
        head: snap.head,
        n_complete: snap.n_complete,
        n_episodes: snap.n_episodes,
        cur_len: snap.cur_len,
        cur_id: snap.cur_id,
    };
    (entries, meta)
}

/// A plain replay buffer's slots as tensors.
fn plain_entries(buf: &ReplayBuffer) -> Vec<Entry> {
    let ((o, a), n) = (buf.dims(), buf.len());
    let (cols, _) = buf.columns();
    let names = ["obs", "action", "reward", "next_obs", "terminated"];
    let shapes = [vec![n, o], vec![n, a], vec![n], vec![n, o], vec![n]];
    names
        .iter()
        .zip(shapes)
        .zip(cols)
        .map(|((name, shape), col)| (name.to_string(), Dtype::F32, shape, f32_bytes(col)))
        .collect()
}

/// What the sidecar records of a saved replay file.
#[derive(Default)]
struct ReplayRecord {
    len: usize,
    cursor: usize,
    checksum: String,
    her: Option<HerMeta>,
}

/// Writes the replay file of `memory` into the fresh folder `dir` (none when there is nothing
/// to keep).
fn write_replay(dir: &Path, memory: Option<&Memory>) -> Result<ReplayRecord, CheckpointError> {
    let path = dir.join(REPLAY_FILE);
    let keep =
        |m: &&Memory| !m.is_empty() || matches!(m, Memory::Her(h) if h.in_progress_len() > 0);
    match memory.filter(keep) {
        Some(Memory::Her(her)) => {
            let (entries, meta) = her_entries(her);
            let checksum = write_tensors(&entries, &path)?;
            Ok(ReplayRecord {
                checksum,
                her: Some(meta),
                ..ReplayRecord::default()
            })
        }
        Some(Memory::Plain(buf)) => Ok(ReplayRecord {
            len: buf.len(),
            cursor: buf.columns().1,
            checksum: write_tensors(&plain_entries(buf), &path)?,
            her: None,
        }),
        None => Ok(ReplayRecord::default()),
    }
}

/// `meta` as the bytes of a sidecar at `path`.
fn meta_json(path: &Path, meta: &CheckpointMeta) -> Result<Vec<u8>, CheckpointError> {
    serde_json::to_vec_pretty(meta).map_err(|e| CheckpointError::Meta {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}

/// Replaces the sidecar of `dir`, atomically.
fn write_meta(dir: &Path, meta: &CheckpointMeta) -> Result<(), CheckpointError> {
    let path = dir.join(META_FILE);
    write_atomic(&path, &meta_json(&path, meta)?)
}

/// The points of a [`save`] a crash can fall between, in order: after each, what is on disk
/// differs. [`save_interrupted`] stops at one of them.
#[doc(hidden)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SaveStage {
    /// The new tensor file is in the staging folder.
    ModelWritten,
    /// The new replay file too (when there is experience to keep).
    ReplayWritten,
    /// The new sidecar too; the staging folder is complete and flushed.
    MetaWritten,
    /// The previous checkpoint is set aside; the checkpoint's own name is missing.
    OldSetAside,
    /// The new checkpoint is in place; the previous one not yet deleted.
    NewInPlace,
}

impl SaveStage {
    /// Every stage, in the order a save passes them.
    pub const ALL: [SaveStage; 5] = [
        SaveStage::ModelWritten,
        SaveStage::ReplayWritten,
        SaveStage::MetaWritten,
        SaveStage::OldSetAside,
        SaveStage::NewInPlace,
    ];
}

/// What may be in a checkpoint folder: its files, and what saves before the folder swap left
/// when interrupted (`<stem>.tmp`). Anything else makes [`save`] refuse to replace the folder.
const CHECKPOINT_ENTRIES: [&str; 6] = [
    MODEL_FILE,
    REPLAY_FILE,
    META_FILE,
    "model.tmp",
    "replay.tmp",
    "meta.tmp",
];

/// A checkpoint folder and the sibling folders a save of it uses: `<name>.tmp-<pid>` to
/// write the new checkpoint into, `<name>.old-<pid>` to set the previous one aside.
struct Slot {
    /// The checkpoint folder.
    dir: PathBuf,
    /// The folder it is in.
    parent: PathBuf,
    /// Its name.
    name: OsString,
}

impl Slot {
    /// The slot of `dir`; a symbolic link is followed, so the folder it points to is replaced,
    /// not the link.
    fn of(dir: &Path) -> Result<Self, CheckpointError> {
        let dir = match fs::symlink_metadata(dir) {
            Ok(m) if m.file_type().is_symlink() => fs::canonicalize(dir).map_err(io_err(dir))?,
            _ => dir.to_path_buf(),
        };
        let name = dir.file_name().map(OsString::from).ok_or_else(|| {
            let message = "a checkpoint folder needs a name of its own";
            io_err(&dir)(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                message,
            ))
        })?;
        let parent = parent_of(&dir).to_path_buf();
        Ok(Self { dir, parent, name })
    }

    /// The sibling `<name>.<kind>-<pid>` of this process.
    fn sibling(&self, kind: &str) -> PathBuf {
        let mut name = self.name.clone();
        name.push(format!(".{kind}-{}", std::process::id()));
        self.parent.join(name)
    }

    /// Every sibling `<name>.<kind>-<pid>`, of any process, sorted.
    fn siblings(&self, kind: &str) -> Vec<PathBuf> {
        let prefix = format!("{}.{kind}-", self.name.to_string_lossy());
        let Ok(entries) = fs::read_dir(&self.parent) else {
            return Vec::new();
        };
        let mut found: Vec<PathBuf> = entries
            .filter_map(Result::ok)
            .filter(|e| {
                let name = e.file_name();
                let name = name.to_string_lossy();
                name.strip_prefix(&prefix)
                    .is_some_and(|pid| !pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit()))
            })
            .map(|e| e.path())
            .collect();
        found.sort();
        found
    }

    /// The previous checkpoint an interrupted save set aside (the most recent when, against
    /// expectation, there are several), if the checkpoint's own name is missing.
    fn set_aside(&self) -> Option<PathBuf> {
        if fs::symlink_metadata(&self.dir).is_ok() {
            return None;
        }
        let modified = |p: &PathBuf| fs::metadata(p.join(META_FILE)).and_then(|m| m.modified());
        self.siblings("old")
            .into_iter()
            .filter_map(|p| modified(&p).ok().map(|t| (t, p)))
            .max()
            .map(|(_, p)| p)
    }

    /// Undoes what an interrupted save left: puts a previous checkpoint set aside back under
    /// its name, and deletes staging folders and checkpoints already replaced (a leftover that
    /// cannot be deleted is only logged: it holds nothing the checkpoint needs).
    fn recover(&self) -> Result<(), CheckpointError> {
        if let Some(old) = self.set_aside() {
            tracing::warn!(
                "{} is missing (a save was interrupted); restoring the previous checkpoint \
                 from {}",
                self.dir.display(),
                old.display()
            );
            fs::rename(&old, &self.dir).map_err(io_err(&self.dir))?;
            sync_dir(&self.parent)?;
        }
        for leftover in self.siblings("tmp").into_iter().chain(self.siblings("old")) {
            remove_leftover(&leftover);
        }
        Ok(())
    }

    /// Whether the folder is absent or a checkpoint, so replacing it loses nothing else.
    fn check_replaceable(&self) -> Result<(), CheckpointError> {
        let not_ours = |entry: String| CheckpointError::NotACheckpoint {
            path: self.dir.clone(),
            entry,
        };
        match fs::metadata(&self.dir) {
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
            Err(e) => return Err(io_err(&self.dir)(e)),
            Ok(m) if !m.is_dir() => return Err(not_ours("the path itself (a file)".into())),
            Ok(_) => {}
        }
        for entry in fs::read_dir(&self.dir).map_err(io_err(&self.dir))? {
            let name = entry.map_err(io_err(&self.dir))?.file_name();
            if !CHECKPOINT_ENTRIES.iter().any(|&ours| name == ours) {
                return Err(not_ours(name.to_string_lossy().into_owned()));
            }
        }
        Ok(())
    }

    /// Swaps the complete, flushed checkpoint in `staging` in for the folder (see the module
    /// doc for why every moment of it leaves a consistent checkpoint), stopping where `stops` says.
    /// Once the new checkpoint has its name the save has succeeded; the previous one is then
    /// deleted on a best-effort basis (the next save retries).
    fn replace_with(&self, staging: &Path, stops: &Stops) -> Result<(), CheckpointError> {
        let aside = self.sibling("old");
        let had_previous = fs::symlink_metadata(&self.dir).is_ok();
        if had_previous {
            fs::rename(&self.dir, &aside).map_err(io_err(&self.dir))?;
        }
        if stops.after(SaveStage::OldSetAside) {
            return Ok(());
        }
        if let Err(e) = fs::rename(staging, &self.dir) {
            // Put the previous checkpoint back rather than leave the name missing.
            if had_previous {
                let _ = fs::rename(&aside, &self.dir);
            }
            return Err(io_err(&self.dir)(e));
        }
        sync_dir(&self.parent)?;
        if !stops.after(SaveStage::NewInPlace) && had_previous {
            remove_leftover(&aside);
        }
        Ok(())
    }
}

/// Deletes what a save left beside a checkpoint; a failure is logged, not returned.
fn remove_leftover(path: &Path) {
    match fs::remove_dir_all(path) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
            tracing::warn!("could not delete {}: {e}", path.display());
        }
        _ => {}
    }
}

/// The folder to read for the checkpoint `dir`: `dir`, or, when it is missing because a save
/// was interrupted after setting the previous checkpoint aside, that previous checkpoint.
fn resolve(dir: &Path) -> Cow<'_, Path> {
    match Slot::of(dir).ok().and_then(|slot| slot.set_aside()) {
        Some(old) => {
            tracing::warn!(
                "{} is missing (a save was interrupted); reading the previous checkpoint from {}",
                dir.display(),
                old.display()
            );
            Cow::Owned(old)
        }
        None => Cow::Borrowed(dir),
    }
}

/// Saves `learner` (and optionally its experience, plain or hindsight, and the trainer's
/// progress) as the checkpoint `dir`, with the interface of the task it acts on. The folder
/// is replaced as a whole, so a crash at any moment leaves either the previous checkpoint or
/// the new one readable, never a mix (see the module doc).
///
/// # Errors
/// [`CheckpointError::Interface`] when `task` does not fit the learner or the hindsight
/// buffer, [`CheckpointError::NotACheckpoint`] when `dir` holds other files (nothing is
/// written then); file system errors.
pub fn save(
    dir: &Path,
    config: &RunConfig,
    task: &TaskInterface,
    learner: &Learner,
    memory: Option<&Memory>,
    progress: Option<TrainerProgress>,
) -> Result<(), CheckpointError> {
    let saved = save_until(dir, config, task, learner, memory, progress, None);
    if saved.is_err() {
        // A save that failed (disk full, ...) leaves no half-written staging folder behind.
        if let Ok(slot) = Slot::of(dir) {
            remove_leftover(&slot.sibling("tmp"));
        }
    }
    saved
}

/// [`save`], stopped right after `stage` as if the process had been killed there: it leaves
/// what a crash at that moment would leave on disk. For the tests that show every such state
/// still loads a consistent checkpoint; no use outside them.
///
/// # Errors
/// As [`save`].
#[doc(hidden)]
pub fn save_interrupted(
    dir: &Path,
    config: &RunConfig,
    task: &TaskInterface,
    learner: &Learner,
    memory: Option<&Memory>,
    progress: Option<TrainerProgress>,
    stage: SaveStage,
) -> Result<(), CheckpointError> {
    save_until(dir, config, task, learner, memory, progress, Some(stage))
}

/// [`save`], returning early after `stop` when given.
fn save_until(
    dir: &Path,
    config: &RunConfig,
    task: &TaskInterface,
    learner: &Learner,
    memory: Option<&Memory>,
    progress: Option<TrainerProgress>,
    stop: Option<SaveStage>,
) -> Result<(), CheckpointError> {
    let her_dims = match memory {
        Some(Memory::Her(h)) => Some((h.dims().0, h.dims().1)),
        _ => None,
    };
    check_interface(task, learner.obs_dim(), learner.act_dim(), her_dims)?;
    let normalizes = learner.normalizer().is_some();
    if normalizes != config.train.normalize.is_some() {
        return Err(CheckpointError::NormalizerConfig {
            learner: normalizes,
        });
    }
    let stops = Stops {
        stop,
        pause: fault::save_pause(dir, progress.as_ref().map(|p| p.step)),
    };
    let slot = Slot::of(dir)?;
    slot.recover()?;
    slot.check_replaceable()?;
    fs::create_dir_all(&slot.parent).map_err(io_err(&slot.parent))?;
    let staging = slot.sibling("tmp");
    fs::create_dir(&staging).map_err(io_err(&staging))?;
    let state = learner.export_state();
    let model_path = staging.join(MODEL_FILE);
    let model_checksum = write_tensors(&model_entries(learner, &state), &model_path)?;
    if stops.after(SaveStage::ModelWritten) {
        return Ok(());
    }
    let replay = write_replay(&staging, memory)?;
    if stops.after(SaveStage::ReplayWritten) {
        return Ok(());
    }
    let meta = CheckpointMeta {
        format_version: FORMAT_VERSION,
        obs_dim: learner.obs_dim(),
        act_dim: learner.act_dim(),
        task: Some(task.clone()),
        config: config.clone(),
        updates: state.updates,
        adam_steps: [
            state.actor_adam.step,
            state.critic_adam.step,
            state.alpha_adam.step,
        ],
        progress,
        replay_len: replay.len,
        replay_cursor: replay.cursor,
        model_checksum,
        replay_checksum: replay.checksum,
        her: replay.her,
    };
    let meta_path = staging.join(META_FILE);
    write_synced(&meta_path, &meta_json(&meta_path, &meta)?)?;
    sync_dir(&staging)?;
    if stops.after(SaveStage::MetaWritten) {
        return Ok(());
    }
    slot.replace_with(&staging, &stops)
}

/// Where a save ends early: `stop`, for [`save_interrupted`], returns after that stage; `pause`
/// waits there to be killed ([`fault`]'s hook, with the text it reports).
struct Stops {
    stop: Option<SaveStage>,
    pause: Option<(SaveStage, String)>,
}

impl Stops {
    /// Whether the save returns after `stage` (it never returns from a pause there).
    fn after(&self, stage: SaveStage) -> bool {
        if let Some((at, what)) = &self.pause {
            if *at == stage {
                fault::pause(&format!("{what} after {stage:?}"));
            }
        }
        self.stop == Some(stage)
    }
}

/// Fault-injection hooks for the tests that SIGKILL whole processes at chosen points
/// (`cli/tests/faults.rs`: `egtqc train` and `egtqc sweep`; `tests/tests/faults.rs`: the
/// policy node's online checkpoint). A test cannot time a signal to land between two renames
/// of a save, so the process waits there, says so on its log, and the test kills it. Inert
/// unless a test sets the variable; no use outside those tests, and nothing a save writes
/// depends on them.
#[doc(hidden)]
pub mod fault {
    use std::path::Path;
    use std::sync::atomic::{AtomicU64, Ordering};
    use std::sync::OnceLock;
    use std::time::Duration;

    use super::SaveStage;

    /// `EGTQC_FAULT_SAVE_PAUSE=<stage>[:<n>][@<path part>]`: the `n`-th save (default: the
    /// first) of this process into a folder whose path contains `<path part>` (any folder
    /// without it) waits forever after `<stage>` (a [`SaveStage`] name, `OldSetAside`).
    pub const SAVE_PAUSE: &str = "EGTQC_FAULT_SAVE_PAUSE";
    /// What a paused process logs (at `warn`) before it waits, followed by where it is.
    pub const MARKER: &str = "egtqc-fault: paused at";

    /// A point named by a fault variable, `<what>[@<path part>]`.
    #[derive(Clone, Debug, PartialEq, Eq)]
    pub struct Target {
        /// The point, in the variable's own terms.
        pub what: String,
        /// Only in a process working on a folder whose path contains this.
        pub within: Option<String>,
    }

    impl Target {
        /// The target that `var` names, if it is set.
        pub fn from_env(var: &str) -> Option<Self> {
            let text = std::env::var(var).ok().filter(|v| !v.is_empty())?;
            let (what, within) = match text.split_once('@') {
                Some((w, p)) => (w.to_string(), Some(p.to_string())),
                None => (text, None),
            };
            Some(Self { what, within })
        }

        /// Whether the target applies to work on `path`.
        pub fn applies_to(&self, path: &Path) -> bool {
            self.within
                .as_ref()
                .is_none_or(|w| path.to_string_lossy().contains(w.as_str()))
        }
    }

    /// Logs [`MARKER`] and `point`, then waits until the process is killed.
    pub fn pause(point: &str) -> ! {
        tracing::warn!("{MARKER} {point}");
        loop {
            std::thread::sleep(Duration::from_secs(3600));
        }
    }

    /// [`SAVE_PAUSE`] parsed: the stage and the ordinal of the save to stop.
    fn save_target() -> Option<&'static (SaveStage, u64, Target)> {
        static TARGET: OnceLock<Option<(SaveStage, u64, Target)>> = OnceLock::new();
        TARGET
            .get_or_init(|| {
                let target = Target::from_env(SAVE_PAUSE)?;
                let (stage, n) = match target.what.split_once(':') {
                    Some((s, n)) => (s, n.parse().ok()),
                    None => (target.what.as_str(), Some(1)),
                };
                let stage = SaveStage::ALL
                    .into_iter()
                    .find(|s| format!("{s:?}") == stage);
                match (stage, n) {
                    (Some(stage), Some(n)) => Some((stage, n, target)),
                    _ => {
                        tracing::error!("{SAVE_PAUSE}={}: not <stage>[:<n>]", target.what);
                        None
                    }
                }
            })
            .as_ref()
    }

    /// For a save into `dir` (of the trainer at `step`): the stage to pause after and what
    /// to report there, when [`SAVE_PAUSE`] names this save.
    pub(super) fn save_pause(dir: &Path, step: Option<u64>) -> Option<(SaveStage, String)> {
        static SAVES: AtomicU64 = AtomicU64::new(0);
        let (stage, n, target) = save_target()?;
        if !target.applies_to(dir) {
            return None;
        }
        let k = SAVES.fetch_add(1, Ordering::Relaxed) + 1;
        let step = step.map_or(String::new(), |s| format!(" (step {s})"));
        (k == *n).then(|| (*stage, format!("save {k} of {}{step}", dir.display())))
    }
}

/// Records `task` in the sidecar of the checkpoint in `dir`, one saved before checkpoints
/// carried their task's interface. Only `meta.json` is rewritten (atomically); the tensor
/// files and their checksums are untouched. Returns the sidecar as it now is, and whether it
/// was changed: a checkpoint that already records an interface is left alone.
///
/// # Errors
/// An unreadable sidecar (see [`load_meta`]), [`CheckpointError::Interface`] when `task`
/// does not fit the checkpoint, file system errors.
pub fn record_task_interface(
    dir: &Path,
    task: &TaskInterface,
) -> Result<(CheckpointMeta, bool), CheckpointError> {
    Slot::of(dir)?.recover()?;
    let mut meta = load_meta(dir)?;
    if meta.task.is_some() {
        return Ok((meta, false));
    }
    meta.check_interface(task)?;
    meta.task = Some(task.clone());
    write_meta(dir, &meta)?;
    Ok((meta, true))
}

struct Reader<'a> {
    path: &'a Path,
    tensors: SafeTensors<'a>,
}

/// Decodes an episode-bookkeeping column: `dtype` now, F64 in checkpoints written before.
fn index_column<T: TryFrom<u64>>(
    r: &Reader<'_>,
    name: &str,
    dtype: Dtype,
    rows: usize,
    from_le: fn(&[u8]) -> u64,
) -> Result<Vec<T>, CheckpointError> {
    let (found, data) = r.raw_of(name, &[dtype, Dtype::F64], &[rows])?;
    let bad = || CheckpointError::Tensors {
        path: r.path.to_path_buf(),
        message: format!("tensor {name} holds a value that is not a {dtype:?} integer"),
    };
    let width = data.len() / rows.max(1);
    data.chunks_exact(width.max(1))
        .map(|b| {
            let x = if found == Dtype::F64 {
                let f = f64::from_le_bytes(b.try_into().expect("8 bytes"));
                let exact = f >= 0.0 && f.fract() == 0.0 && f < u64::MAX as f64;
                exact.then_some(f as u64).ok_or_else(bad)?
            } else {
                from_le(b)
            };
            T::try_from(x).map_err(|_| bad())
        })
        .collect()
}

fn load_her(
    dir: &Path,
    meta: &CheckpointMeta,
    h: &HerMeta,
) -> Result<HerReplayBuffer, CheckpointError> {
    let path = dir.join(REPLAY_FILE);
    let bytes = read_checked(&path, &meta.replay_checksum)?;
    let r = parse_tensors(&path, &bytes)?;
    let n = h
        .n_complete
        .checked_add(h.cur_len)
        .ok_or_else(|| CheckpointError::Meta {
            path: dir.join(META_FILE),
            message: "the hindsight step counts overflow".into(),
        })?;
    let dims = (h.obs_dim, h.goal_dim, meta.act_dim);
    let mut snap = HerSnapshot {
        head: h.head,
        n_complete: h.n_complete,
        n_episodes: h.n_episodes,
        cur_len: h.cur_len,
        cur_id: h.cur_id,
        ..HerSnapshot::default()
    };
    let u64_le = |b: &[u8]| u64::from_le_bytes(b.try_into().expect("8 bytes"));
    let u32_le = |b: &[u8]| u32::from_le_bytes(b.try_into().expect("4 bytes")).into();
    for &(name, width, field) in &HER_COLUMNS {
        match field(&mut snap) {
            Column::F32(v) => *v = r.f32s(name, &width.shape(n, dims))?,
            Column::U64(v) => *v = index_column(&r, name, Dtype::U64, n, u64_le)?,
            Column::U32(v) => *v = index_column(&r, name, Dtype::U32, n, u32_le)?,
        }
    }
    let capacity = meta.config.train.buffer_size.max(n);
    let config = meta.config.train.her.unwrap_or_default();
    let (o, g, a) = dims;
    let row = [o, o, g, g, g, a, 2]
        .iter()
        .try_fold(16usize, |b, &f| b.checked_add(f.checked_mul(4)?));
    let sidecar = dir.join(META_FILE);
    check_capacity(
        capacity,
        row.unwrap_or(usize::MAX),
        "replay buffer",
        &sidecar,
    )?;
    HerReplayBuffer::from_snapshot(capacity, o, g, a, config, &snap).map_err(|e| {
        CheckpointError::Tensors {
            path,
            message: e.to_string(),
        }
    })
}

impl Reader<'_> {
    fn raw(&self, name: &str, dtype: Dtype, shape: &[usize]) -> Result<&[u8], CheckpointError> {
        Ok(self.raw_of(name, &[dtype], shape)?.1)
    }

    /// A tensor of `shape` stored as any of `dtypes`, with the one it has.
    fn raw_of(
        &self,
        name: &str,
        dtypes: &[Dtype],
        shape: &[usize],
    ) -> Result<(Dtype, &[u8]), CheckpointError> {
        let t = self
            .tensors
            .tensor(name)
            .map_err(|_| CheckpointError::MissingTensor {
                path: self.path.to_path_buf(),
                name: name.to_string(),
            })?;
        if !dtypes.contains(&t.dtype()) || t.shape() != shape {
            let names: Vec<String> = dtypes.iter().map(|d| format!("{d:?}")).collect();
            return Err(CheckpointError::Mismatch {
                path: self.path.to_path_buf(),
                name: name.to_string(),
                found: format!("{:?} {:?}", t.dtype(), t.shape()),
                expected: format!("{} {shape:?}", names.join(" or ")),
            });
        }
        Ok((t.dtype(), t.data()))
    }

    fn f32s(&self, name: &str, shape: &[usize]) -> Result<Vec<f32>, CheckpointError> {
        let data = self.raw(name, Dtype::F32, shape)?;
        Ok(data
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes(b.try_into().expect("4 bytes")))
            .collect())
    }

    /// A one-dimensional F64 tensor of any length.
    fn f64_vector(&self, name: &str) -> Result<Vec<f64>, CheckpointError> {
        let len = match self.tensors.tensor(name) {
            Ok(t) if t.shape().len() == 1 => t.shape()[0],
            _ => 0,
        };
        let data = self.raw(name, Dtype::F64, &[len])?;
        Ok(data
            .chunks_exact(8)
            .map(|b| f64::from_le_bytes(b.try_into().expect("8 bytes")))
            .collect())
    }

    fn f64_scalar(&self, name: &str) -> Result<f64, CheckpointError> {
        let data = self.raw(name, Dtype::F64, &[1])?;
        Ok(f64::from_le_bytes(data.try_into().expect("8 bytes")))
    }

    fn flat(&self, names: &[NamedRange], len: usize) -> Result<Vec<f32>, CheckpointError> {
        let mut out = vec![0.0; len];
        for t in names {
            out[t.range.clone()].copy_from_slice(&self.f32s(&t.name, &t.shape)?);
        }
        Ok(out)
    }
}

/// Parameters of an ensemble of `members` MLPs with layer `sizes`, `None` on overflow (the
/// count `EnsembleShape::param_count` gives when it does not overflow).
fn checked_params(members: usize, sizes: &[usize]) -> Option<usize> {
    sizes.windows(2).try_fold(0usize, |total, w| {
        let layer = w[0].checked_mul(w[1])?.checked_add(w[1])?;
        total.checked_add(layer.checked_mul(members)?)
    })
}

/// The sizes a sidecar records are checked before anything is allocated for them (issue 17's
/// fuzzing: a huge `buffer_size` or `batch_size` aborted the process on its allocation).
/// Every parameter, Adam moment and target weight is an F32 of the model file, so they
/// cannot outnumber its bytes / 4; this also keeps the shape arithmetic from overflowing.
fn check_sizes(
    meta: &CheckpointMeta,
    file_bytes: usize,
    path: &Path,
) -> Result<(), CheckpointError> {
    let (o, a, lc) = (meta.obs_dim, meta.act_dim, &meta.config.learner);
    let sizes = |first: Option<usize>, hidden: &[usize], last: Option<usize>| {
        let mut s = vec![first?];
        s.extend_from_slice(hidden);
        s.push(last?);
        Some(s)
    };
    let actor = sizes(Some(o), &lc.actor_hidden, a.checked_mul(2));
    let critic = sizes(o.checked_add(a), &lc.critic_hidden, Some(lc.atoms));
    let floats = actor
        .and_then(|s| checked_params(1, &s)?.checked_mul(3))
        .zip(critic.and_then(|s| checked_params(lc.critics, &s)?.checked_mul(4)))
        .and_then(|(x, y)| x.checked_add(y));
    if !matches!(floats, Some(n) if o > 0 && a > 0 && n <= file_bytes / 4) {
        return Err(CheckpointError::Meta {
            path: path.to_path_buf(),
            message: format!(
                "its sizes ({o} observations, {a} actions and the configured layers) need \
                 more parameters than the {file_bytes}-byte model file holds"
            ),
        });
    }
    // The learner keeps minibatch buffers of `batch_size` rows through every layer (a
    // generous estimate: 8 floats per unit), and the node and trainer allocate the configured
    // replay capacity: both come from the sidecar alone, so both are probed.
    let units =
        |hidden: &[usize], extra: usize| hidden.iter().try_fold(extra, |t, &h| t.checked_add(h));
    let per_row = units(&lc.actor_hidden, 3 * a + o)
        .zip(units(&lc.critic_hidden, lc.atoms).and_then(|u| u.checked_mul(lc.critics)))
        .and_then(|(x, y)| x.checked_add(y)?.checked_add(o + a)?.checked_mul(8 * 4));
    check_capacity(
        lc.batch_size,
        per_row.unwrap_or(usize::MAX),
        "minibatch",
        path,
    )?;
    let row = (2 * o + a + 2) * 4;
    check_capacity(meta.config.train.buffer_size, row, "replay buffer", path)
}

/// Buffers of `rows` rows the sidecar asks for must be ones the allocator can grant: probed
/// with a fallible reservation (freed at once; the buffers' zeroed pages are only mapped as
/// they are used), so an absurd `buffer_size` or `batch_size` is an error rather than an
/// overflow or an abort.
fn check_capacity(
    rows: usize,
    row_bytes: usize,
    what: &str,
    path: &Path,
) -> Result<(), CheckpointError> {
    let bytes = rows
        .checked_mul(row_bytes)
        .filter(|&b| b <= isize::MAX as usize);
    match bytes {
        Some(b) if Vec::<u8>::new().try_reserve_exact(b).is_ok() => Ok(()),
        _ => Err(CheckpointError::Meta {
            path: path.to_path_buf(),
            message: format!("a {what} of {rows} rows cannot be allocated"),
        }),
    }
}

fn read_checked(path: &Path, checksum: &str) -> Result<Vec<u8>, CheckpointError> {
    let bytes = fs::read(path).map_err(io_err(path))?;
    if fnv1a(&bytes) != checksum {
        return Err(CheckpointError::Checksum {
            path: path.to_path_buf(),
        });
    }
    Ok(bytes)
}

fn parse_tensors<'a>(path: &'a Path, bytes: &'a [u8]) -> Result<Reader<'a>, CheckpointError> {
    let tensors = SafeTensors::deserialize(bytes).map_err(|e| CheckpointError::Tensors {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    Ok(Reader { path, tensors })
}

/// Reads only the sidecar of a checkpoint directory (of the previous checkpoint when a save
/// of `dir` was interrupted with `dir` missing, see the module doc).
///
/// # Errors
/// Missing or invalid `meta.json`, an unsupported version, an invalid configuration, or a
/// recorded task interface that does not fit the recorded sizes
/// ([`CheckpointError::Interface`]).
pub fn load_meta(dir: &Path) -> Result<CheckpointMeta, CheckpointError> {
    let meta_path = resolve(dir).join(META_FILE);
    let text = fs::read_to_string(&meta_path).map_err(io_err(&meta_path))?;
    let meta: CheckpointMeta = serde_json::from_str(&text).map_err(|e| CheckpointError::Meta {
        path: meta_path.clone(),
        message: e.to_string(),
    })?;
    if meta.format_version != FORMAT_VERSION {
        return Err(CheckpointError::Version {
            found: meta.format_version,
        });
    }
    meta.config.validate()?;
    if let Some(task) = &meta.task {
        meta.check_interface(task)?;
    }
    Ok(meta)
}

/// Loads a checkpoint directory written by [`save`] (the previous checkpoint when a save of
/// `dir` was interrupted with `dir` missing, see the module doc).
///
/// # Errors
/// Missing files, checksum mismatches, unparsable tensors, tensors that do not match the
/// recorded configuration, or a task interface that does not fit the networks — each named
/// in the error. Checkpoints without a task interface (saved before it was recorded) load,
/// with [`CheckpointMeta::task`] `None`.
pub fn load(dir: &Path) -> Result<Checkpoint, CheckpointError> {
    let resolved = resolve(dir);
    let dir = resolved.as_ref();
    let meta = load_meta(dir)?;
    let (o, a) = (meta.obs_dim, meta.act_dim);
    let lc = &meta.config.learner;
    let model_path = dir.join(MODEL_FILE);
    let bytes = read_checked(&model_path, &meta.model_checksum)?;
    let r = parse_tensors(&model_path, &bytes)?;
    check_sizes(&meta, bytes.len(), &dir.join(META_FILE))?;
    let actor_shape = Actor::shape(o, a, &lc.actor_hidden);
    let cshape = critic_shape(o, a, &lc.critic_hidden, lc.critics, lc.atoms);
    let adam = |name: &str, lr: f32, len: usize, step: u64| -> Result<Adam, CheckpointError> {
        Ok(Adam {
            config: AdamConfig::with_lr(lr),
            step,
            m: r.f32s(&format!("optim.{name}.m"), &[len])?,
            v: r.f32s(&format!("optim.{name}.v"), &[len])?,
        })
    };
    let state = LearnerState {
        actor: r.flat(
            &actor_tensors(&actor_shape, "actor"),
            actor_shape.param_count(),
        )?,
        critic: r.flat(&critic_tensors(&cshape, "critic"), cshape.param_count())?,
        critic_target: r.flat(
            &critic_tensors(&cshape, "critic_target"),
            cshape.param_count(),
        )?,
        actor_adam: adam(
            "actor",
            lc.actor_lr,
            actor_shape.param_count(),
            meta.adam_steps[0],
        )?,
        critic_adam: adam(
            "critic",
            lc.critic_lr,
            cshape.param_count(),
            meta.adam_steps[1],
        )?,
        alpha_adam: adam("log_alpha", lc.alpha_lr, 1, meta.adam_steps[2])?,
        log_alpha: r.f32s("log_alpha", &[1])?[0],
        gamma: r.f64_scalar("gamma")?,
        velocity: r.f64_scalar("velocity")?,
        updates: meta.updates,
    };
    let mut learner = Learner::from_state(lc.clone(), o, a, state)?;
    learner.set_normalizer(load_normalizer(&r, &meta)?)?;

    let replay =
        if meta.replay_len > 0 {
            let path = dir.join(REPLAY_FILE);
            let bytes = read_checked(&path, &meta.replay_checksum)?;
            let r = parse_tensors(&path, &bytes)?;
            let n = meta.replay_len;
            let obs = r.f32s("obs", &[n, o])?;
            let action = r.f32s("action", &[n, a])?;
            let reward = r.f32s("reward", &[n])?;
            let next_obs = r.f32s("next_obs", &[n, o])?;
            let terminated = r.f32s("terminated", &[n])?;
            let cols = [
                &obs[..],
                &action[..],
                &reward[..],
                &next_obs[..],
                &terminated[..],
            ];
            let capacity = meta.config.train.buffer_size.max(n);
            let sidecar = dir.join(META_FILE);
            check_capacity(capacity, (2 * o + a + 2) * 4, "replay buffer", &sidecar)?;
            let buf = ReplayBuffer::from_columns(capacity, o, a, cols, meta.replay_cursor)
                .map_err(|e| CheckpointError::Tensors {
                    path: path.clone(),
                    message: e.to_string(),
                })?;
            Some(buf)
        } else {
            None
        };
    let her = match &meta.her {
        Some(h) => Some(load_her(dir, &meta, h)?),
        None => None,
    };
    Ok(Checkpoint {
        meta,
        learner,
        replay,
        her,
    })
}
