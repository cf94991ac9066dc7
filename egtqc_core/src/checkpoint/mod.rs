//! Checkpoints: a safetensors file of every learned tensor, the experience in a second one,
//! and a JSON sidecar (`layout.rs` describes the folder).
//!
//! Each part of a learner names, writes and reads its own tensors, as candle's `VarBuilder`
//! lets each layer name its weights: the learner's networks, Adam moments, log α and γ_H
//! (`crate::tqc`), the plain replay buffer (`crate::replay`), the hindsight buffer
//! (`crate::her`) and the observation statistics (`crate::normalize`), through a small
//! writer and reader of named tensors (`tensors`). This module only orchestrates: it
//! decides which files a checkpoint has, hands each part its file, records the sidecar, and
//! replaces the folder as a whole (`swap`: a crash at any moment leaves the previous or
//! the new checkpoint, never a mix).
//!
//! - [`save`] takes one [`Save`] value: the folder, the run configuration, the task's
//!   interface, the learner and optionally its experience, the trainer's progress (or the
//!   online learner's) and a [`SaveHook`] (fault injection, see `hooks.rs`).
//! - [`load`] and [`load_meta`] read a folder (the previous checkpoint when a save of it was
//!   interrupted with the folder missing), checking checksums, shapes and sizes before
//!   anything is allocated for them, and read legacy DMC task names as registry names
//!   ([`legacy_task_name`]).

mod error;
pub mod fault;
mod hooks;
mod layout;
mod swap;
mod tensors;

use std::path::Path;

pub use error::CheckpointError;
pub use hooks::{AfterStage, SaveHook, SaveStage};
pub use layout::{
    legacy_task_name, locate, CheckpointMeta, HerMeta, OnlineProgress, TrainerProgress,
    FORMAT_VERSION, META_FILE, MODEL_FILE, REPLAY_FILE,
};
pub(crate) use tensors::{check_capacity, TensorReader, TensorWriter};

use crate::env::TaskInterface;
use crate::her::HerReplayBuffer;
use crate::memory::Memory;
use crate::replay::ReplayBuffer;
use crate::run_config::RunConfig;
use crate::tqc::Learner;
use hooks::Stops;
use swap::Slot;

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

/// What [`save`] writes, and where: one value, so the trainer, the node's online learner and
/// `egtqc checkpoint export` say which parts they save by name rather than by position.
#[derive(Clone)]
pub struct Save<'a> {
    /// The checkpoint folder (absent, or a checkpoint to replace).
    pub dir: &'a Path,
    /// The run's configuration, recorded in the sidecar.
    pub config: &'a RunConfig,
    /// The interface of the task the learner acts on.
    pub task: &'a TaskInterface,
    /// The learner (with its observation statistics, if it normalizes).
    pub learner: &'a Learner,
    /// The experience to keep, plain or hindsight; `None` writes no replay file.
    pub memory: Option<&'a Memory>,
    /// Where the trainer stood, for `--resume`; `None` outside the trainer.
    pub progress: Option<TrainerProgress>,
    /// Where the node's online learner stood; `None` outside the policy node.
    pub online: Option<OnlineProgress>,
    /// Told of each stage of the save (fault injection); `None` in normal use.
    pub hook: Option<&'a dyn SaveHook>,
    /// Keep the optimisers' moments (what every save but an export for serving does; see
    /// [`CheckpointMeta::optimizer`]).
    pub optimizer: bool,
}

impl<'a> Save<'a> {
    /// A save of `learner` alone, without experience, progress or hook.
    pub fn new(
        dir: &'a Path,
        config: &'a RunConfig,
        task: &'a TaskInterface,
        learner: &'a Learner,
    ) -> Self {
        Self {
            dir,
            config,
            task,
            learner,
            memory: None,
            progress: None,
            online: None,
            hook: None,
            optimizer: true,
        }
    }

    /// Keeps `memory` too.
    pub fn with_memory(self, memory: &'a Memory) -> Self {
        Self {
            memory: Some(memory),
            ..self
        }
    }

    /// Records the trainer's `progress` too.
    pub fn with_progress(self, progress: TrainerProgress) -> Self {
        Self {
            progress: Some(progress),
            ..self
        }
    }

    /// Records the online learner's `online` progress too.
    pub fn with_online(self, online: OnlineProgress) -> Self {
        Self {
            online: Some(online),
            ..self
        }
    }

    /// Tells `hook` of each stage.
    pub fn with_hook(self, hook: &'a dyn SaveHook) -> Self {
        Self {
            hook: Some(hook),
            ..self
        }
    }

    /// Leaves the optimisers' moments out (see [`CheckpointMeta::optimizer`]).
    pub fn without_optimizer(self) -> Self {
        Self {
            optimizer: false,
            ..self
        }
    }
}

/// Saves a learner (and optionally its experience, plain or hindsight, and the trainer's
/// progress) as the checkpoint `save.dir`, with the interface of the task it acts on. The
/// folder is replaced as a whole, so a crash at any moment leaves either the previous
/// checkpoint or the new one readable, never a mix (see `swap`).
///
/// # Errors
/// [`CheckpointError::Interface`] when the task does not fit the learner or the hindsight
/// buffer, [`CheckpointError::NormalizerConfig`] when the learner's statistics and the run
/// file's `[train.normalize]` disagree, [`CheckpointError::NotACheckpoint`] when the folder
/// holds other files (nothing is written then); file system errors.
pub fn save(save: Save<'_>) -> Result<(), CheckpointError> {
    let dir = save.dir;
    let saved = save_until(save, None);
    if saved.is_err() {
        // A save that failed (disk full, ...) leaves no half-written staging folder behind.
        if let Ok(slot) = Slot::of(dir) {
            slot.discard_staging();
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
pub fn save_interrupted(save: Save<'_>, stage: SaveStage) -> Result<(), CheckpointError> {
    save_until(save, Some(stage))
}

/// [`save`], returning early after `stop` when given.
fn save_until(save: Save<'_>, stop: Option<SaveStage>) -> Result<(), CheckpointError> {
    let Save {
        dir,
        config,
        task,
        learner,
        memory,
        progress,
        online,
        hook,
        optimizer,
    } = save;
    let her_dims = match memory {
        Some(Memory::Her(h)) => Some((h.dims().0, h.dims().1)),
        _ => None,
    };
    layout::check_interface(task, learner.obs_dim(), learner.act_dim(), her_dims)?;
    let normalizes = learner.normalizer().is_some();
    if normalizes != config.train.normalize.is_some() {
        return Err(CheckpointError::NormalizerConfig {
            learner: normalizes,
        });
    }
    let mut stops = Stops {
        stop,
        after: hook.and_then(|h| h.begin(dir, progress.as_ref().map(|p| p.step))),
    };
    let slot = Slot::of(dir)?;
    let staging = slot.open_staging()?;
    let mut model = TensorWriter::default();
    let counters = learner.write_tensors(&mut model, optimizer);
    let model_checksum = write_tensor_file(&model, &staging.join(MODEL_FILE))?;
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
        updates: counters.updates,
        adam_steps: counters.adam_steps,
        optimizer,
        progress,
        online,
        replay_len: replay.len,
        replay_cursor: replay.cursor,
        model_checksum,
        replay_checksum: replay.checksum,
        her: replay.her,
    };
    let meta_path = staging.join(META_FILE);
    swap::write_synced(&meta_path, &meta.to_json(&meta_path)?)?;
    swap::sync_dir(&staging)?;
    if stops.after(SaveStage::MetaWritten) {
        return Ok(());
    }
    slot.replace_with(&staging, &mut stops)
}

/// Writes the tensors of `writer` to the new file `path`; returns the checksum the sidecar
/// records of it.
fn write_tensor_file(writer: &TensorWriter, path: &Path) -> Result<String, CheckpointError> {
    let bytes = writer.serialize(path)?;
    swap::write_synced(path, &bytes)?;
    Ok(layout::fnv1a(&bytes))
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
/// to keep: no stored step, not even of an episode in progress).
fn write_replay(dir: &Path, memory: Option<&Memory>) -> Result<ReplayRecord, CheckpointError> {
    let keep =
        |m: &&Memory| !m.is_empty() || matches!(m, Memory::Her(h) if h.in_progress_len() > 0);
    let Some(memory) = memory.filter(keep) else {
        return Ok(ReplayRecord::default());
    };
    let mut tensors = TensorWriter::default();
    let mut record = match memory {
        Memory::Her(her) => ReplayRecord {
            her: Some(her.write_tensors(&mut tensors)),
            ..ReplayRecord::default()
        },
        Memory::Plain(buf) => {
            let (len, cursor) = buf.write_tensors(&mut tensors);
            ReplayRecord {
                len,
                cursor,
                ..ReplayRecord::default()
            }
        }
    };
    record.checksum = write_tensor_file(&tensors, &dir.join(REPLAY_FILE))?;
    Ok(record)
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
    let path = dir.join(META_FILE);
    swap::write_atomic(&path, &meta.to_json(&path)?)?;
    Ok((meta, true))
}

/// Reads only the sidecar of a checkpoint directory (of the previous checkpoint when a save
/// of `dir` was interrupted with `dir` missing, see `swap`). A legacy DMC interface name
/// is read as its registry name ([`legacy_task_name`]).
///
/// # Errors
/// Missing or invalid `meta.json`, an unsupported version, an invalid configuration, or a
/// recorded task interface that does not fit the recorded sizes
/// ([`CheckpointError::Interface`]).
pub fn load_meta(dir: &Path) -> Result<CheckpointMeta, CheckpointError> {
    let mut meta = CheckpointMeta::read(&swap::resolve(dir).join(META_FILE))?;
    meta.config.validate()?;
    if let Some(task) = &meta.task {
        meta.check_interface(task)?;
    }
    meta.read_legacy_task_name();
    Ok(meta)
}

/// Loads a checkpoint directory written by [`save`] (the previous checkpoint when a save of
/// `dir` was interrupted with `dir` missing, see `swap`).
///
/// Every size the sidecar gives is checked before anything is allocated for it, and each
/// part checks its own tensors' dtypes and shapes against the sidecar.
///
/// # Errors
/// Missing files, checksum mismatches, unparsable tensors, tensors that do not match the
/// recorded configuration, or a task interface that does not fit the networks — each named
/// in the error. Checkpoints without a task interface (saved before it was recorded) load,
/// with [`CheckpointMeta::task`] `None`.
pub fn load(dir: &Path) -> Result<Checkpoint, CheckpointError> {
    let resolved = swap::resolve(dir);
    let dir = resolved.as_ref();
    let meta = load_meta(dir)?;
    let sidecar = dir.join(META_FILE);
    let model_path = dir.join(MODEL_FILE);
    let bytes = layout::read_checked(&model_path, &meta.model_checksum)?;
    let model = TensorReader::parse(&model_path, &bytes)?;
    Learner::check_saved_sizes(&meta, bytes.len(), &sidecar)?;
    // The node and the trainer allocate the configured replay capacity whatever was saved.
    let (o, a) = (meta.obs_dim, meta.act_dim);
    ReplayBuffer::check_capacity(meta.config.train.buffer_size, o, a, &sidecar)?;
    let learner = Learner::read_tensors(&model, &meta)?;
    let replay_path = dir.join(REPLAY_FILE);
    let replay = match meta.replay_len {
        0 => None,
        _ => Some(read_replay(&replay_path, &meta, |r| {
            ReplayBuffer::read_tensors(r, &meta, &sidecar)
        })?),
    };
    let her = match &meta.her {
        Some(h) => Some(read_replay(&replay_path, &meta, |r| {
            HerReplayBuffer::read_tensors(r, &meta, h, &sidecar)
        })?),
        None => None,
    };
    Ok(Checkpoint {
        meta,
        learner,
        replay,
        her,
    })
}

/// Hands the replay file `path`, checked against the sidecar's checksum, to the part that
/// reads it.
fn read_replay<T>(
    path: &Path,
    meta: &CheckpointMeta,
    read: impl FnOnce(&TensorReader<'_>) -> Result<T, CheckpointError>,
) -> Result<T, CheckpointError> {
    let bytes = layout::read_checked(path, &meta.replay_checksum)?;
    read(&TensorReader::parse(path, &bytes)?)
}
