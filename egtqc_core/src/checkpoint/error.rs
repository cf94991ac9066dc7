//! The one error type of the checkpoint module: every part that writes or reads its own
//! tensors (learner, replay, hindsight buffer, normalization) reports through it, so a caller
//! matches one enum whichever part found the fault, and each message names the file.

use std::path::{Path, PathBuf};

use thiserror::Error;

use super::layout::FORMAT_VERSION;
use crate::normalize::NormalizeError;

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

/// `CheckpointError::Io` for `path`, as a `map_err` argument.
pub(crate) fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> CheckpointError + '_ {
    move |source| CheckpointError::Io {
        path: path.to_path_buf(),
        source,
    }
}
