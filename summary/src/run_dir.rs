//! The folder of one training run, and the names inside it.
//!
//! `egtqc train --out DIR` (egtqc_core's trainer) writes:
//!
//! ```text
//! DIR/
//!   metrics.jsonl   one JSON record per line: a training window or an evaluation, appended
//!                   as the run goes (a resumed run appends to it)
//!   checkpoint/     the latest checkpoint (egtqc_core::checkpoint's layout: model, replay,
//!                   meta.json), swapped in whole at each save (while one runs,
//!                   checkpoint.tmp-<pid>/ and checkpoint.old-<pid>/ sit beside it)
//!   summary.json    the trainer's TrainSummary, written once, last: a run with it is finished
//! ```
//!
//! Every other tool reads these names: the sweep probes and resumes runs by them, `egtqc
//! report`, `plot`, `eval` and the zoo read them, the demo and `cargo xtask demo` read the
//! summary, the policy node serves a run's `checkpoint/`. A sweep adds its own files to a run
//! folder (`run.toml`, `train.log`, `sweep.pid`: the CLI's `sweep::layout`); those are not the
//! trainer's and are not named here.
//!
//! Why in this crate: the writer (egtqc_core) and the readers down to xtask, which must build
//! before anything is provisioned and depends on serde alone, all depend on it; a name spelled
//! once cannot drift between them.

use std::path::{Path, PathBuf};

/// A training run's folder: the trainer's `--out`, with the paths of what it writes there.
///
/// A plain path underneath (nothing is checked or created); it only spells the names.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub struct RunDir(PathBuf);

impl RunDir {
    /// File name of the run's summary, written when the run finishes.
    pub const SUMMARY: &'static str = "summary.json";
    /// File name of the run's metrics, one JSON record per line.
    pub const METRICS: &'static str = "metrics.jsonl";
    /// Folder name of the run's checkpoint.
    pub const CHECKPOINT: &'static str = "checkpoint";

    /// The run folder at `path`.
    pub fn new(path: impl Into<PathBuf>) -> Self {
        Self(path.into())
    }

    /// The folder itself.
    pub fn path(&self) -> &Path {
        &self.0
    }

    /// `DIR/summary.json`: the trainer's summary, present once the run finished.
    pub fn summary(&self) -> PathBuf {
        self.0.join(Self::SUMMARY)
    }

    /// `DIR/metrics.jsonl`: training windows and evaluations.
    pub fn metrics(&self) -> PathBuf {
        self.0.join(Self::METRICS)
    }

    /// `DIR/checkpoint`: the latest checkpoint folder.
    pub fn checkpoint(&self) -> PathBuf {
        self.0.join(Self::CHECKPOINT)
    }
}

impl AsRef<Path> for RunDir {
    fn as_ref(&self) -> &Path {
        &self.0
    }
}

impl From<PathBuf> for RunDir {
    fn from(path: PathBuf) -> Self {
        Self(path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_names_are_the_trainers() {
        let run = RunDir::new("runs/x");
        assert_eq!(run.summary(), Path::new("runs/x/summary.json"));
        assert_eq!(run.metrics(), Path::new("runs/x/metrics.jsonl"));
        assert_eq!(run.checkpoint(), Path::new("runs/x/checkpoint"));
        assert_eq!(run.path(), Path::new("runs/x"));
    }
}
