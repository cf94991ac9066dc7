//! The points of a save a crash can fall between, and the hook that lets a test stop there.
//!
//! Tests that SIGKILL whole processes (`cli/tests/faults.rs`, `tests/tests/faults.rs`) cannot
//! time a signal to land between two renames, so the process must wait there to be killed.
//! The library does not decide that from the environment: whoever starts the save passes a
//! [`SaveHook`] in the [`Save`](super::Save) value (the binaries build one from
//! `EGTQC_FAULT_SAVE_PAUSE`, see [`super::fault`]), and without one a save runs straight
//! through. Nothing a save writes depends on a hook.

use std::fmt;
use std::path::Path;

/// The points of a [`save`](super::save) a crash can fall between, in order: after each,
/// what is on disk differs. [`save_interrupted`](super::save_interrupted) stops at one of
/// them; a [`SaveHook`] is told of each.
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

/// What a save calls after each of its stages, in order.
pub type AfterStage<'a> = Box<dyn FnMut(SaveStage) + 'a>;

/// A hook into saves, for fault injection: it may hold the saving thread at a stage (the
/// fault hook waits there until the process is killed) but changes nothing a save writes.
pub trait SaveHook: fmt::Debug + Send + Sync {
    /// Called as a save into `dir` begins (by the trainer at `step`, for the trainer's
    /// saves), before anything is written; what it returns is called after each stage of
    /// that save. `None`: this save is left alone.
    fn begin(&self, dir: &Path, step: Option<u64>) -> Option<AfterStage<'_>>;
}

/// Where a save ends early: `stop`, for [`save_interrupted`](super::save_interrupted),
/// returns after that stage; `after` is the hook's call for this save.
pub(super) struct Stops<'a> {
    pub(super) stop: Option<SaveStage>,
    pub(super) after: Option<AfterStage<'a>>,
}

impl Stops<'_> {
    /// Tells the hook that `stage` is done; whether the save returns there.
    pub(super) fn after(&mut self, stage: SaveStage) -> bool {
        if let Some(after) = self.after.as_mut() {
            after(stage);
        }
        self.stop == Some(stage)
    }
}
