//! Training-loop throughput behind `egtqc bench train`: environment steps per second of a
//! real run (collection, replay sampling, one update per step, logging) after its warm-up,
//! to set beside the bare update's rate from [`crate::update`]. The gap between the two is
//! what the loop around the learner costs.

use std::path::Path;
use std::time::Instant;

use serde::Serialize;

use egtqc_core::run_config::{RunConfigError, ShippedRunFile};
use egtqc_core::trainer::{train, RoundInfo, TrainCallback, TrainError, TrainOptions};
use thiserror::Error;

/// Why the training bench could not run.
#[derive(Debug, Error)]
pub enum TrainBenchError {
    /// The task's shipped run file does not fit the task.
    #[error(transparent)]
    Config(#[from] RunConfigError),
    /// Training failed.
    #[error(transparent)]
    Train(#[from] TrainError),
    /// The run ended before any timed step.
    #[error("the run recorded no step after its warm-up")]
    NothingTimed,
}

/// Result of `egtqc bench train`.
#[derive(Clone, Debug, Serialize)]
pub struct TrainBench {
    /// Implementation name.
    #[serde(rename = "impl")]
    pub implementation: &'static str,
    /// Registry name of the task.
    pub task: String,
    /// Threads of the run.
    pub threads: usize,
    /// Random warm-up steps (not timed).
    pub warmup_steps: u64,
    /// Timed steps (one update each).
    pub timed_steps: u64,
    /// Environment steps per second over the timed steps, updates included.
    pub steps_per_s: f64,
}

/// Records when the run passes its warm-up and where it is at each later round.
struct Clock {
    warmup: u64,
    first: Option<(Instant, u64)>,
    last: Option<(Instant, u64)>,
}

impl TrainCallback for Clock {
    fn on_round(&mut self, round: &RoundInfo) {
        if round.step < self.warmup {
            return;
        }
        let now = (Instant::now(), round.step);
        if self.first.is_none() {
            self.first = Some(now);
        }
        self.last = Some(now);
    }
}

/// Trains `task` from its shipped run file for `warmup + steps` steps (updates start after
/// the warm-up, evaluation only at the end, no intermediate checkpoints) in `scratch`, and
/// times the steps after the warm-up.
///
/// # Errors
/// See [`TrainBenchError`].
pub fn bench_train(
    task: &str,
    warmup: u64,
    steps: u64,
    threads: usize,
    scratch: &Path,
) -> Result<TrainBench, TrainBenchError> {
    let mut config = ShippedRunFile::for_task(task).config_for(task)?;
    let tc = &mut config.train;
    tc.steps = warmup + steps;
    tc.learning_starts = warmup;
    tc.updates_per_step = 1;
    tc.eval_interval = tc.steps;
    tc.eval_episodes = 1;
    tc.log_interval = tc.steps;
    tc.checkpoint_interval = 0;
    tc.threads = threads;
    config.validate()?;
    let opts = TrainOptions {
        out: scratch.to_path_buf(),
        resume: false,
        host: Default::default(),
    };
    let mut clock = Clock {
        warmup,
        first: None,
        last: None,
    };
    train(config, &opts, &egtqc_tasks::Registry, &mut clock)?;
    let ((t0, s0), (t1, s1)) = clock
        .first
        .zip(clock.last)
        .ok_or(TrainBenchError::NothingTimed)?;
    if s1 <= s0 {
        return Err(TrainBenchError::NothingTimed);
    }
    Ok(TrainBench {
        implementation: "egtqc",
        task: task.to_string(),
        threads,
        warmup_steps: warmup,
        timed_steps: s1 - s0,
        steps_per_s: (s1 - s0) as f64 / (t1 - t0).as_secs_f64(),
    })
}
