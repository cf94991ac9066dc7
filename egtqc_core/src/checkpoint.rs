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
//!   configuration, counters, RNG state and an FNV-1a checksum of each tensor file. It is
//!   written last (after the tensor files are renamed into place), so a crash mid-save never
//!   leaves a sidecar describing a partial model.

use std::collections::HashMap;
use std::fs;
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
    #[error("{path}: {source}")]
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
    /// The tensors do not form a valid learner.
    #[error("checkpoint does not fit its configuration: {0}")]
    Learner(#[from] crate::tqc::LearnerError),
    /// Invalid configuration inside the sidecar.
    #[error("checkpoint configuration is invalid: {0}")]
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

/// Writes `bytes` to `path` through a temporary file and a rename, so readers never see a
/// half-written file.
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), CheckpointError> {
    let tmp = path.with_extension("tmp");
    fs::write(&tmp, bytes).map_err(io_err(&tmp))?;
    fs::rename(&tmp, path).map_err(io_err(path))
}

/// Serializes `entries` into `path` (atomically); returns the file's checksum.
fn write_tensors(entries: &[Entry], path: &Path) -> Result<String, CheckpointError> {
    let bytes = serialize(entries, path)?;
    write_atomic(path, &bytes)?;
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
    entries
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

/// Writes the replay file of `memory` (or removes a stale one when there is nothing to keep).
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
        None => {
            if path.exists() {
                fs::remove_file(&path).map_err(io_err(&path))?;
            }
            Ok(ReplayRecord::default())
        }
    }
}

/// Writes `meta` as the sidecar of `dir`, atomically.
fn write_meta(dir: &Path, meta: &CheckpointMeta) -> Result<(), CheckpointError> {
    let path = dir.join(META_FILE);
    let json = serde_json::to_vec_pretty(meta).map_err(|e| CheckpointError::Meta {
        path: path.clone(),
        message: e.to_string(),
    })?;
    write_atomic(&path, &json)
}

/// Saves `learner` (and optionally its experience, plain or hindsight, and the trainer's
/// progress) into `dir`, with the interface of the task it acts on.
///
/// # Errors
/// [`CheckpointError::Interface`] when `task` does not fit the learner or the hindsight
/// buffer (nothing is written then); file system errors.
pub fn save(
    dir: &Path,
    config: &RunConfig,
    task: &TaskInterface,
    learner: &Learner,
    memory: Option<&Memory>,
    progress: Option<TrainerProgress>,
) -> Result<(), CheckpointError> {
    let her_dims = match memory {
        Some(Memory::Her(h)) => Some((h.dims().0, h.dims().1)),
        _ => None,
    };
    check_interface(task, learner.obs_dim(), learner.act_dim(), her_dims)?;
    fs::create_dir_all(dir).map_err(io_err(dir))?;
    let state = learner.export_state();
    let model_checksum = write_tensors(&model_entries(learner, &state), &dir.join(MODEL_FILE))?;
    let replay = write_replay(dir, memory)?;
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
    write_meta(dir, &meta)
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
    let n = h.n_complete + h.cur_len;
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

/// Reads only the sidecar of a checkpoint directory.
///
/// # Errors
/// Missing or invalid `meta.json`, an unsupported version, an invalid configuration, or a
/// recorded task interface that does not fit the recorded sizes
/// ([`CheckpointError::Interface`]).
pub fn load_meta(dir: &Path) -> Result<CheckpointMeta, CheckpointError> {
    let meta_path = dir.join(META_FILE);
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

/// Loads a checkpoint directory written by [`save`].
///
/// # Errors
/// Missing files, checksum mismatches, unparsable tensors, tensors that do not match the
/// recorded configuration, or a task interface that does not fit the networks — each named
/// in the error. Checkpoints without a task interface (saved before it was recorded) load,
/// with [`CheckpointMeta::task`] `None`.
pub fn load(dir: &Path) -> Result<Checkpoint, CheckpointError> {
    let meta = load_meta(dir)?;
    let (o, a) = (meta.obs_dim, meta.act_dim);
    let lc = &meta.config.learner;
    let model_path = dir.join(MODEL_FILE);
    let bytes = read_checked(&model_path, &meta.model_checksum)?;
    let r = parse_tensors(&model_path, &bytes)?;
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
    let learner = Learner::from_state(lc.clone(), o, a, state)?;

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
