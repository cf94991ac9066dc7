//! Fault-injection hooks of `egtqc train`, for `cli/tests/faults.rs`, which SIGKILLs runs at
//! chosen points and resumes them: the process must be at the point when the signal comes,
//! and say so. Inert unless a variable is set; nothing a run computes or writes depends on
//! them (a paused process only waits, a marked round only logs).
//!
//! - `EGTQC_FAULT_EVAL_PAUSE=<episode>:<step>[@<path part>]`: the evaluation environment
//!   waits forever before the `<step>`-th step of its `<episode>`-th episode in this process,
//!   that is, in the middle of an evaluation.
//! - `EGTQC_FAULT_ROUND_MARK=<step>[@<path part>]`: logs when the round that reaches `<step>`
//!   is over, so the test can kill the run a moment later, while it collects and updates.
//! - `EGTQC_FAULT_SAVE_PAUSE=<stage>[:<n>][@<path part>]`: the `n`-th checkpoint save waits
//!   forever after `<stage>` ([`fault::SavePause`], handed to the trainer's saves through
//!   [`TrainCallback::save_hook`]).
//!
//! `@<path part>` limits a hook to runs whose `--out` (a save: whose checkpoint folder)
//! contains it (one run of a sweep). All log [`fault::MARKER`]. The variables are read here,
//! in the binary: the library only parses what they say ([`egtqc_core::checkpoint::fault`]).

use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

use egtqc_core::checkpoint::fault::{self, SavePause, Target};
use egtqc_core::checkpoint::SaveHook;
use egtqc_core::env::{Env, EnvError, StepResult, TaskRegistry};
use egtqc_core::trainer::{RoundInfo, TrainCallback};
use egtqc_tasks::wrapper::{Layer, Wrapped};

/// `EGTQC_FAULT_EVAL_PAUSE`, see the module doc.
const EVAL_PAUSE: &str = "EGTQC_FAULT_EVAL_PAUSE";
/// `EGTQC_FAULT_ROUND_MARK`, see the module doc.
const ROUND_MARK: &str = "EGTQC_FAULT_ROUND_MARK";

/// The hooks set for one run.
#[derive(Debug, Default)]
pub struct Hooks {
    /// Pause before step `.1` of evaluation episode `.0` (both from 1).
    eval_pause: Option<(u64, u64)>,
    /// Log after the round that reaches this step.
    round_mark: Option<u64>,
    /// Hold a checkpoint save after a stage.
    save_pause: Option<SavePause>,
}

/// The target the variable `var` names, if it is set.
fn target(var: &str) -> Option<Target> {
    Target::parse(&std::env::var(var).ok()?)
}

impl Hooks {
    /// The hooks the environment sets for a run into `out`.
    pub fn from_env(out: &Path) -> Self {
        let target = |var: &str| target(var).filter(|t| t.applies_to(out));
        let eval_pause = target(EVAL_PAUSE).and_then(|t| {
            let (e, s) = t.what.split_once(':')?;
            Some((e.parse().ok()?, s.parse().ok()?))
        });
        let round_mark = target(ROUND_MARK).and_then(|t| t.what.parse().ok());
        // Matched against each save's folder by the hook itself.
        let save_pause = std::env::var(fault::SAVE_PAUSE)
            .ok()
            .and_then(|text| SavePause::parse(&text));
        Self {
            eval_pause,
            round_mark,
            save_pause,
        }
    }
}

/// The run's tasks, with the evaluation copy pausing where [`Hooks`] says.
///
/// The trainer makes its `envs` collection copies first and then the evaluation copy, so the
/// copy made `envs`-th (from 0) is the one that evaluates.
pub struct HookedTasks<'a> {
    inner: &'a dyn TaskRegistry,
    eval_copy: usize,
    made: AtomicUsize,
    eval_pause: Option<(u64, u64)>,
}

impl<'a> HookedTasks<'a> {
    /// `inner`'s tasks for a run with `envs` collection copies.
    pub fn new(inner: &'a dyn TaskRegistry, envs: usize, hooks: &Hooks) -> Self {
        Self {
            inner,
            eval_copy: envs,
            made: AtomicUsize::new(0),
            eval_pause: hooks.eval_pause,
        }
    }
}

impl TaskRegistry for HookedTasks<'_> {
    fn make(&self, name: &str) -> Result<Box<dyn Env>, EnvError> {
        self.make_shifted(name, &Default::default())
    }

    fn make_shifted(
        &self,
        name: &str,
        dynamics: &egtqc_core::env::dynamics::Dynamics,
    ) -> Result<Box<dyn Env>, EnvError> {
        let env = self.inner.make_shifted(name, dynamics)?;
        let copy = self.made.fetch_add(1, Ordering::Relaxed);
        Ok(match self.eval_pause {
            Some(at) if copy == self.eval_copy => Box::new(Wrapped::around(
                env,
                PauseAt {
                    at,
                    episode: 0,
                    step: 0,
                },
            )),
            _ => env,
        })
    }

    fn names(&self) -> Vec<String> {
        self.inner.names()
    }
}

/// What makes a task wait forever before step `at.1` of its episode `at.0`; everything else
/// is the task's ([`Wrapped`] forwards it).
struct PauseAt {
    at: (u64, u64),
    episode: u64,
    step: u64,
}

impl Layer for PauseAt {
    fn reset(&mut self, inner: &mut dyn Env, seed: u64) -> Vec<f64> {
        self.episode += 1;
        self.step = 0;
        inner.reset(seed)
    }

    fn step(&mut self, inner: &mut dyn Env, action: &[f64]) -> Result<StepResult, EnvError> {
        self.step += 1;
        if (self.episode, self.step) == self.at {
            let (e, s) = self.at;
            fault::pause(&format!("evaluation episode {e} step {s}"));
        }
        inner.step(action)
    }
}

/// A callback that logs the marked round and holds the saves [`Hooks`] names; it watches
/// nothing else (a [`egtqc_core::trainer::CallbackList`] puts it beside the others).
pub struct MarkedRounds {
    mark: Option<u64>,
    save_pause: Option<SavePause>,
}

impl MarkedRounds {
    /// The round mark and save pause of `hooks`.
    pub fn new(hooks: Hooks) -> Self {
        Self {
            mark: hooks.round_mark,
            save_pause: hooks.save_pause,
        }
    }
}

impl TrainCallback for MarkedRounds {
    fn on_round(&mut self, round: &RoundInfo) {
        if self.mark == Some(round.step) {
            tracing::warn!("{} round {} (not paused)", fault::MARKER, round.step);
        }
    }

    fn save_hook(&self) -> Option<&dyn SaveHook> {
        self.save_pause.as_ref().map(|p| p as &dyn SaveHook)
    }
}
