//! Fault injection for the tests that SIGKILL whole processes at chosen points
//! (`cli/tests/faults.rs`: `egtqc train` and `egtqc sweep`; `tests/tests/faults.rs`: the
//! policy node's online checkpoint). A test cannot time a signal to land between two renames
//! of a save, so the process waits there, says so on its log, and the test kills it.
//!
//! This module only parses what a test asked for and waits; it reads no environment. The
//! binaries (`egtqc`'s `fault.rs`, `egtqc_node`'s `main.rs`) read the variables and pass a
//! [`SavePause`] into their saves as a [`SaveHook`], so the library's saves depend on nothing
//! but their arguments, and a binary that passes none cannot be held.

use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use super::hooks::{AfterStage, SaveHook, SaveStage};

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
    /// The target a variable's `text` names; `None` when it is empty (unset).
    pub fn parse(text: &str) -> Option<Self> {
        if text.is_empty() {
            return None;
        }
        let (what, within) = match text.split_once('@') {
            Some((w, p)) => (w.to_string(), Some(p.to_string())),
            None => (text.to_string(), None),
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

/// The hook [`SAVE_PAUSE`] asks for: the `n`-th save of this process into a matching folder
/// waits forever after `stage`. One per process, so the count is the process's.
#[derive(Debug)]
pub struct SavePause {
    stage: SaveStage,
    n: u64,
    target: Target,
    saves: AtomicU64,
}

impl SavePause {
    /// The hook that the value `text` of [`SAVE_PAUSE`] names; `None` when it is empty, or
    /// (logged) not `<stage>[:<n>][@<path part>]`.
    pub fn parse(text: &str) -> Option<Self> {
        let target = Target::parse(text)?;
        let (stage, n) = match target.what.split_once(':') {
            Some((s, n)) => (s, n.parse().ok()),
            None => (target.what.as_str(), Some(1)),
        };
        let stage = SaveStage::ALL
            .into_iter()
            .find(|s| format!("{s:?}") == stage);
        match (stage, n) {
            (Some(stage), Some(n)) => Some(Self {
                stage,
                n,
                target,
                saves: AtomicU64::new(0),
            }),
            _ => {
                tracing::error!("{SAVE_PAUSE}={}: not <stage>[:<n>]", target.what);
                None
            }
        }
    }
}

impl SaveHook for SavePause {
    fn begin(&self, dir: &Path, step: Option<u64>) -> Option<AfterStage<'_>> {
        if !self.target.applies_to(dir) {
            return None;
        }
        let k = self.saves.fetch_add(1, Ordering::Relaxed) + 1;
        if k != self.n {
            return None;
        }
        let step = step.map_or(String::new(), |s| format!(" (step {s})"));
        let what = format!("save {k} of {}{step}", dir.display());
        Some(Box::new(move |stage| {
            if stage == self.stage {
                pause(&format!("{what} after {stage:?}"));
            }
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_save_pause_names_a_stage_an_ordinal_and_a_folder() {
        assert!(SavePause::parse("").is_none());
        assert!(SavePause::parse("Sideways").is_none());
        assert!(SavePause::parse("MetaWritten:x").is_none());
        let p = SavePause::parse("MetaWritten:2@run-b").unwrap();
        assert_eq!((p.stage, p.n), (SaveStage::MetaWritten, 2));
        let (a, b) = (
            Path::new("/runs/run-a/checkpoint"),
            Path::new("/runs/run-b/checkpoint"),
        );
        assert!(p.begin(a, None).is_none(), "another folder");
        assert!(p.begin(b, Some(5)).is_none(), "the first save of run-b");
        let mut second = p.begin(b, Some(10)).expect("the second save of run-b");
        // Stages other than the paused one pass.
        second(SaveStage::ModelWritten);
        second(SaveStage::NewInPlace);
        assert!(p.begin(b, Some(15)).is_none(), "the third save of run-b");
        let first = SavePause::parse("OldSetAside").unwrap();
        assert_eq!((first.stage, first.n), (SaveStage::OldSetAside, 1));
        assert!(first.begin(a, None).is_some());
    }
}
