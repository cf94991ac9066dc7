//! The training loop: collect with the stochastic policy, learn from replay, evaluate, save.
//!
//! Goal-conditioned tasks (Fetch) are trained with hindsight experience replay: the policy
//! sees the observation followed by the desired goal, and sampled goals are relabelled.
//!
//! Random actions fill the buffer for the first `learning_starts` steps; after that every
//! environment step is followed by `updates_per_step` gradient steps (sb3's `train_freq = 1`).
//! With `envs` copies of the task ([`Collector`]) a round steps every copy once, then runs the
//! gradient steps of all the new environment steps.
//! A [`TransitionSource`] (recorded sessions, `train --from-bag`) prefills the buffer before the
//! first step; with at least one batch of them the random phase is skipped, and `offline` runs
//! drop the environment steps altogether (each loop step is then `updates_per_step` updates).
//! Tasks come from a [`TaskRegistry`], and whoever watches the run (a progress bar, a sweep's
//! status) does so through a [`TrainCallback`]: the learner knows neither simulators, bags nor
//! terminals, and callbacks only observe, so a run's numbers never depend on who watches.
//! A run can start from another run's trained policy (`train.init`, `train --init`): fine-tuning,
//! usually on a shifted robot (`train.dynamics`, applied through
//! [`TaskRegistry::make_shifted`]). It keeps the checkpoint's networks, optimiser states and
//! γ_H, acts with that policy from the first step (no random phase) and starts updating after
//! `learning_starts` steps, into either the checkpoint's own replay buffer or an empty one.
//! Checkpoints are taken between episodes (of every copy), where the whole trainer state is
//! the learner, the replay buffer, the counters and one RNG — so `--resume` continues bit for
//! bit. (With several copies and tasks that terminate early, the copies may rarely be between
//! episodes together; the checkpoint then waits for that.)

use std::path::{Path, PathBuf};
use std::time::Instant;

use egtqc_summary::RunDir;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::checkpoint::{self, CheckpointError, Save, SaveHook, TrainerProgress};
use crate::collector::{uniform_action, CollectError, Collector};
use crate::env::{Env, EnvError, EnvSpec, GoalReward, ShiftedTasks, TaskInterface, TaskRegistry};
use crate::eval::evaluate;
use crate::memory::{Memory, MemoryError};
use crate::metrics::{EvalRecord, MetricsWriter, Record, TrainRecord};
use crate::nn::matmul::kernel_class;
use crate::normalize::ObsNormalizer;
use crate::rng::Rng;
use crate::run_config::{Init, RunConfig, TrainConfig};
use crate::tqc::{Batch, Learner, LearnerError, UpdateStats};

/// An error of a [`TransitionSource`], boxed so the learner does not know the source's types.
pub type SourceError = Box<dyn std::error::Error + Send + Sync>;

/// Why training stopped early.
#[derive(Debug, Error)]
pub enum TrainError {
    /// Task problems (unknown name, bad action).
    #[error(transparent)]
    Env(#[from] EnvError),
    /// Learner construction failed.
    #[error(transparent)]
    Learner(#[from] LearnerError),
    /// Checkpoint problems.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// A transition the buffer refused (NaN from the environment, for instance).
    #[error(transparent)]
    Replay(#[from] MemoryError),
    /// Output files.
    #[error("{path}")]
    Io {
        /// File.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// `--resume` without a resumable checkpoint, or with a different configuration.
    #[error("cannot resume: {0}")]
    Resume(String),
    /// An [`Init`] checkpoint that does not fit the run.
    #[error("cannot start from {path}: {reason}")]
    Init {
        /// The checkpoint.
        path: PathBuf,
        /// What does not fit.
        reason: String,
    },
    /// A request this trainer cannot carry out.
    #[error("{0}")]
    Unsupported(String),
    /// Recorded transitions that do not fit the task.
    #[error("recorded transitions: {0}")]
    Prefill(SourceError),
    /// The callback asked to stop ([`TrainCallback::stop_requested`]): the run ended early
    /// with a checkpoint at an episode end.
    #[error(
        "stopped at step {step} of {steps} (asked to stop); the checkpoint in {} continues \
         it (--resume)",
        checkpoint.display()
    )]
    Stopped {
        /// The step it stopped at.
        step: u64,
        /// The run's steps.
        steps: u64,
        /// Where its checkpoint is.
        checkpoint: PathBuf,
    },
}

impl From<CollectError> for TrainError {
    fn from(e: CollectError) -> Self {
        match e {
            CollectError::Env(e) => Self::Env(e),
            CollectError::Memory(e) => Self::Replay(e),
        }
    }
}

/// Whether a multiple of `interval` lies in `(before, after]`.
fn crossed(before: u64, after: u64, interval: u64) -> bool {
    after / interval != before / interval
}

/// Experience recorded elsewhere (a bag of a robot session, say) that a run starts from.
pub trait TransitionSource: Sync {
    /// Checks that the transitions fit the task and pushes them into `memory`, actions mapped
    /// to [−1, 1] through `spec`'s bounds, goal tasks (`goal_dim`) with their goals; returns
    /// how many were stored.
    ///
    /// # Errors
    /// Transitions that do not fit the task, or that the buffer refuses.
    fn fill(
        &self,
        memory: &mut Memory,
        spec: &EnvSpec,
        goal_dim: Option<usize>,
    ) -> Result<u64, SourceError>;
}

/// Recorded experience to start from (`train --from-bag`).
#[derive(Clone, Copy)]
pub struct Prefill<'a> {
    /// Where the transitions come from.
    pub source: &'a dyn TransitionSource,
    /// Learn from the recording only: no environment steps except evaluation.
    pub offline: bool,
}

/// Options that are not part of the run configuration.
#[derive(Clone, Debug)]
pub struct TrainOptions {
    /// Run directory (metrics.jsonl, summary.json, checkpoint/: its [`RunDir`]).
    pub out: PathBuf,
    /// Continue from `out/checkpoint`.
    pub resume: bool,
    /// What the caller knows of the machine and the binary, for the summary's
    /// [`Provenance`]; the default knows neither.
    pub host: HostInfo,
}

/// What only the program around the learner knows about where a run trains: the library
/// reads neither `/proc` nor git, so the CLI fills these in (`egtqc train`, and with it
/// `egtqc sweep`'s runs) and tests and benches may leave them out. They only describe the
/// run; no number of it depends on them.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct HostInfo {
    /// The CPU model (`model name` of `/proc/cpuinfo`).
    pub cpu: Option<String>,
    /// The commit the binary was built from (`git rev-parse --short=12 HEAD`, `-dirty` when
    /// tracked files differed from it).
    pub commit: Option<String>,
}

/// Where a run came from, as far as repeating it bit for bit goes: a run is bit-reproducible
/// with the same micro-kernel class and learner thread count (ARCHITECTURE.md, invariants),
/// from the same code and run file. Recorded in `summary.json`, and from there in a study's
/// `results.csv`, so that results say which machine made them and `egtqc sweep --rerun`
/// knows what to repeat.
///
/// It describes the invocation that finished the run: a run resumed on another machine
/// records that machine only.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Provenance {
    /// CPU model ([`HostInfo::cpu`]), `unknown` where the caller did not say.
    pub cpu: String,
    /// The class of `gemm` micro-kernels the matrix products ran on
    /// ([`crate::nn::matmul::kernel_class`]).
    pub kernels: String,
    /// The learner's thread count (minibatch shards) as it used it, after clamping to the
    /// batch ([`Learner::threads`]); not the run file's `train.threads` where that was larger.
    pub threads: usize,
    /// The binary's commit ([`HostInfo::commit`]), `unknown` where the caller did not say.
    pub commit: String,
    /// [`RunConfig::file_hash`] of the effective configuration (run file and overrides),
    /// `unknown` where the TOML writer refused it.
    pub run_file_hash: String,
}

/// Where a run stands after one round of collection and updates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RoundInfo {
    /// Environment steps so far.
    pub step: u64,
    /// Steps the run will take.
    pub total: u64,
    /// Mean return of the last evaluation (NaN before the first).
    pub last_eval: f64,
    /// γ_H now.
    pub gamma: f64,
    /// α now.
    pub alpha: f64,
}

/// Hooks into the training loop, in the manner of stable-baselines3's callbacks: progress
/// bars, status files and live plots attach here instead of inside the loop. Callbacks only
/// observe; every method has an empty default.
pub trait TrainCallback: Send {
    /// Before the first round: the step the run starts at (non-zero when resumed) and its end.
    fn on_start(&mut self, _start_step: u64, _total_steps: u64) {}
    /// After each round of collection and updates.
    fn on_round(&mut self, _round: &RoundInfo) {}
    /// After each evaluation.
    fn on_eval(&mut self, _eval: &EvalRecord) {}
    /// After a checkpoint was written to `dir` at `step`.
    fn on_checkpoint(&mut self, _step: u64, _dir: &Path) {}
    /// When the run has ended and `summary.json` is written.
    fn on_end(&mut self, _summary: &TrainSummary) {}
    /// What the run's checkpoint saves tell of their stages: the fault tests' hook
    /// (`egtqc train` holds a save there to be killed); none by default. It may hold the
    /// save, never change it.
    fn save_hook(&self) -> Option<&dyn SaveHook> {
        None
    }
    /// Asked after every round: whether to stop early (a signal came, say). The run then
    /// ends at its next episode end with a checkpoint, as a periodic one, and returns
    /// [`TrainError::Stopped`]; `resume` continues it bit for bit. A wrapper passes it on.
    fn stop_requested(&self) -> bool {
        false
    }
}

/// The callback that watches nothing.
impl TrainCallback for () {}

/// Several callbacks as one, as stable-baselines3's `CallbackList`: each event goes to every
/// callback in order; the save hook is the first one's that has one, and the run stops when
/// any asks it to. A concern (a progress bar, a signal, a fault test's marks) stays its own
/// callback instead of wrapping the others.
pub struct CallbackList<'a>(pub Vec<&'a mut dyn TrainCallback>);

impl TrainCallback for CallbackList<'_> {
    fn on_start(&mut self, start_step: u64, total_steps: u64) {
        for c in &mut self.0 {
            c.on_start(start_step, total_steps);
        }
    }

    fn on_round(&mut self, round: &RoundInfo) {
        for c in &mut self.0 {
            c.on_round(round);
        }
    }

    fn on_eval(&mut self, eval: &EvalRecord) {
        for c in &mut self.0 {
            c.on_eval(eval);
        }
    }

    fn on_checkpoint(&mut self, step: u64, dir: &Path) {
        for c in &mut self.0 {
            c.on_checkpoint(step, dir);
        }
    }

    fn on_end(&mut self, summary: &TrainSummary) {
        for c in &mut self.0 {
            c.on_end(summary);
        }
    }

    fn save_hook(&self) -> Option<&dyn SaveHook> {
        self.0.iter().find_map(|c| c.save_hook())
    }

    fn stop_requested(&self) -> bool {
        self.0.iter().any(|c| c.stop_requested())
    }
}

/// What `summary.json` holds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainSummary {
    /// Task name.
    pub task: String,
    /// `eg-tqc` or `tqc`.
    pub algo: String,
    /// Run seed.
    pub seed: u64,
    /// Environment steps.
    pub steps: u64,
    /// Gradient steps.
    pub updates: u64,
    /// Seconds of this invocation.
    #[serde(deserialize_with = "f64_or_nan")]
    pub wall_s: f64,
    /// Mean return of the last evaluation.
    #[serde(deserialize_with = "f64_or_nan")]
    pub final_eval_mean_return: f64,
    /// Success rate of the last evaluation (goal tasks).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub final_success_rate: Option<f64>,
    /// Best evaluation mean return.
    #[serde(deserialize_with = "f64_or_nan")]
    pub best_eval_mean_return: f64,
    /// γ_H at the end.
    #[serde(deserialize_with = "f64_or_nan")]
    pub final_gamma: f64,
    /// Transitions loaded from recordings before training (`--from-bag`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prefilled: Option<u64>,
    /// α at the end.
    #[serde(deserialize_with = "f64_or_nan")]
    pub final_alpha: f64,
    /// Where the run was trained (absent in summaries written before it was recorded).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub provenance: Option<Provenance>,
}

/// An `f64` of a summary that may be NaN (a run resumed at its last step has no evaluation of
/// its own): serde_json writes NaN as `null`, and `null` reads back as NaN, so a summary always
/// reads back as what was written.
fn f64_or_nan<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// Running means of update statistics over one logging window.
#[derive(Default)]
struct Window {
    n: usize,
    sum: [f64; 4],
    returns: Vec<f64>,
    last: UpdateStats,
    started: Option<Instant>,
    start_step: u64,
}

impl Window {
    fn starting_at(step: u64, last: UpdateStats) -> Self {
        Self {
            started: Some(Instant::now()),
            start_step: step,
            last,
            ..Self::default()
        }
    }

    fn add(&mut self, s: UpdateStats) {
        self.n += 1;
        for (acc, v) in
            self.sum
                .iter_mut()
                .zip([s.alpha_loss, s.entropy, s.critic_loss, s.actor_loss])
        {
            *acc += v;
        }
        self.last = s;
    }

    fn mean(&self, i: usize) -> f64 {
        if self.n == 0 {
            f64::NAN
        } else {
            self.sum[i] / self.n as f64
        }
    }
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> TrainError + '_ {
    move |source| TrainError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Trains according to `config` on a task of `tasks`, writing into `opts.out`.
///
/// # Errors
/// See [`TrainError`].
pub fn train(
    config: RunConfig,
    opts: &TrainOptions,
    tasks: &dyn TaskRegistry,
    callback: &mut dyn TrainCallback,
) -> Result<TrainSummary, TrainError> {
    train_with(config, opts, tasks, None, callback)
}

/// [`train`], starting from recorded transitions (see the module docs).
///
/// # Errors
/// See [`TrainError`]; [`TrainError::Prefill`] when the recording does not fit the task, and
/// [`TrainError::Unsupported`] for a prefill with `resume`, or `offline` without transitions.
pub fn train_with(
    config: RunConfig,
    opts: &TrainOptions,
    tasks: &dyn TaskRegistry,
    prefill: Option<Prefill<'_>>,
    callback: &mut dyn TrainCallback,
) -> Result<TrainSummary, TrainError> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(config.train.threads)
        .build()
        .map_err(|e| {
            TrainError::Unsupported(format!(
                "cannot start {} threads: {e}",
                config.train.threads
            ))
        })?;
    // Inside the pool this thread is one of its workers, so an update's shards run here and on
    // the other workers without a hand-off.
    pool.install(|| {
        let mut run = Run::open(config, opts, tasks, prefill)?;
        run.run(callback)
    })
}

/// The trainer state a run starts from: fresh, or restored from its checkpoint.
struct Start {
    learner: Learner,
    replay: Memory,
    rng: Rng,
    step: u64,
    episodes: u64,
    best: Option<f64>,
}

impl Start {
    /// A fresh run of `config` with `obs_dim`/`act_dim`-sized transitions on a task with
    /// `goal_dim`.
    fn fresh(
        config: &RunConfig,
        obs_dim: usize,
        act_dim: usize,
        goal_dim: Option<usize>,
    ) -> Result<Self, TrainError> {
        let tc = &config.train;
        let mut rng = Rng::seed_from_u64(tc.seed);
        let input = obs_dim + goal_dim.unwrap_or(0);
        let mut learner = Learner::new(config.learner.clone(), input, act_dim, &mut rng)?
            .with_threads(tc.threads);
        let normalizer = tc
            .normalize
            .map(|n| ObsNormalizer::new(n, obs_dim, goal_dim));
        learner.set_normalizer(normalizer)?;
        Ok(Self {
            learner,
            replay: Memory::new(
                tc.buffer_size,
                obs_dim,
                act_dim,
                goal_dim,
                tc.her.unwrap_or_default(),
            ),
            rng,
            step: 0,
            episodes: 0,
            best: None,
        })
    }

    /// The trained policy of `init`, for a new run of `config` (counters and RNG start afresh).
    fn init(
        config: &RunConfig,
        init: &Init,
        obs_dim: usize,
        act_dim: usize,
        goal_dim: Option<usize>,
    ) -> Result<Self, TrainError> {
        let unfit = |reason: String| TrainError::Init {
            path: init.checkpoint.clone(),
            reason,
        };
        let mut ckpt = checkpoint::load(&init.checkpoint)?;
        if ckpt.meta.config.learner != config.learner {
            return Err(unfit(
                "its [learner] table differs from the run's (leave out --config to use the \
                 checkpoint's, or copy it)"
                    .into(),
            ));
        }
        if ckpt.meta.config.train.normalize != config.train.normalize {
            return Err(unfit(
                "its [train.normalize] differs from the run's (a policy acts only on inputs \
                 normalized as in its training)"
                    .into(),
            ));
        }
        let input = obs_dim + goal_dim.unwrap_or(0);
        if (ckpt.learner.obs_dim(), ckpt.learner.act_dim()) != (input, act_dim) {
            return Err(unfit(format!(
                "its policy takes {} inputs and gives {} actions; {} has {input} and {act_dim}",
                ckpt.learner.obs_dim(),
                ckpt.learner.act_dim(),
                config.train.task
            )));
        }
        let tc = &config.train;
        let fresh = || {
            Memory::new(
                tc.buffer_size,
                obs_dim,
                act_dim,
                goal_dim,
                tc.her.unwrap_or_default(),
            )
        };
        let mut replay = if init.replay {
            kept_memory(ckpt.take_memory(), goal_dim).map_err(|why| {
                unfit(match why {
                    Unkept::OtherKind => {
                        "its replay buffer is of the other kind (plain vs hindsight)".into()
                    }
                    Unkept::Missing => {
                        "it has no replay buffer to keep (zoo checkpoints are saved without one)"
                            .into()
                    }
                })
            })?
        } else {
            fresh()
        };
        replay.abandon_episode();
        tracing::info!(
            updates = ckpt.learner.updates(),
            transitions = replay.len(),
            "starting from the trained policy of {}",
            init.checkpoint.display()
        );
        Ok(Self {
            learner: ckpt.learner.with_threads(tc.threads),
            replay,
            rng: Rng::seed_from_u64(tc.seed),
            step: 0,
            episodes: 0,
            best: None,
        })
    }

    /// The state of `ckpt_dir`, which must have been written by a run with `config` (up to
    /// `steps`) on a task with `goal_dim`.
    fn resume(
        config: &RunConfig,
        ckpt_dir: &Path,
        goal_dim: Option<usize>,
    ) -> Result<Self, TrainError> {
        let mut ckpt = checkpoint::load(ckpt_dir)?;
        let progress =
            ckpt.meta.progress.clone().ok_or_else(|| {
                TrainError::Resume("the checkpoint has no trainer progress".into())
            })?;
        let mut saved = ckpt.meta.config.clone();
        saved.train.steps = config.train.steps;
        if saved != *config {
            return Err(TrainError::Resume(
                "the configuration differs from the checkpoint's (only --steps may change)".into(),
            ));
        }
        let mut replay = kept_memory(ckpt.take_memory(), goal_dim).map_err(|why| {
            TrainError::Resume(
                match why {
                    Unkept::OtherKind => {
                        "the checkpoint's replay buffer is of the other kind (plain vs hindsight)"
                    }
                    Unkept::Missing => "the checkpoint has no replay buffer",
                }
                .into(),
            )
        })?;
        // A final checkpoint can fall inside an episode; the resumed run starts new ones.
        replay.abandon_episode();
        tracing::info!(step = progress.step, "resuming from {}", ckpt_dir.display());
        Ok(Self {
            learner: ckpt.learner.with_threads(config.train.threads),
            replay,
            rng: progress.rng,
            step: progress.step,
            episodes: progress.episodes,
            best: progress.best_eval_return,
        })
    }
}

/// Why a checkpoint's replay buffer cannot go on in a run.
enum Unkept {
    /// Plain replay for a goal task, or hindsight replay for one without goals.
    OtherKind,
    /// The checkpoint was saved without one.
    Missing,
}

/// A checkpoint's replay buffer, if it is of the kind the task needs (hindsight replay for goal
/// tasks, plain otherwise): what both resuming and fine-tuning with `--init-replay` keep.
fn kept_memory(memory: Option<Memory>, goal_dim: Option<usize>) -> Result<Memory, Unkept> {
    match memory {
        Some(m) if matches!(m, Memory::Her(_)) == goal_dim.is_some() => Ok(m),
        Some(_) => Err(Unkept::OtherKind),
        None => Err(Unkept::Missing),
    }
}

/// One training run in progress: its tasks, its state and its outputs.
struct Run {
    config: RunConfig,
    tc: TrainConfig,
    out: RunDir,
    collector: Collector,
    eval_env: Box<dyn Env>,
    /// The task's interface, recorded in every checkpoint.
    task: TaskInterface,
    learner: Learner,
    replay: Memory,
    rng: Rng,
    step: u64,
    episodes: u64,
    best: Option<f64>,
    prefilled: Option<u64>,
    /// The caller's part of the summary's provenance.
    host: HostInfo,
    offline: bool,
    learning_starts: u64,
    /// Steps acted uniformly at random (`learning_starts`, or none for a trained policy).
    random_steps: u64,
    metrics: MetricsWriter,
    batch: Batch,
    window: Window,
    started: Instant,
    last_eval: f64,
    last_success: Option<f64>,
    checkpoint_due: bool,
}

impl Run {
    /// Builds the tasks, restores or creates the state, and prefills the buffer.
    fn open(
        config: RunConfig,
        opts: &TrainOptions,
        tasks: &dyn TaskRegistry,
        prefill: Option<Prefill<'_>>,
    ) -> Result<Self, TrainError> {
        let tc = config.train.clone();
        let shifted = ShiftedTasks::for_run(tasks, &tc);
        let tasks: &dyn TaskRegistry = &shifted;
        let collector = Collector::new(tasks, &tc.task, tc.envs)?;
        let eval_env = tasks.make(&tc.task)?;
        let spec = collector.spec().clone();
        let goal_dim = collector.goal_dim();
        if prefill.is_some() && opts.resume {
            return Err(TrainError::Unsupported(
                "recorded transitions cannot be added to a resumed run (its buffer is restored \
                 from the checkpoint)"
                    .into(),
            ));
        }
        std::fs::create_dir_all(&opts.out).map_err(io(&opts.out))?;
        let out = RunDir::new(&opts.out);
        let start = if opts.resume {
            Start::resume(&config, &out.checkpoint(), goal_dim)?
        } else if let Some(init) = &config.train.init {
            Start::init(&config, init, spec.obs_dim, spec.act_dim(), goal_dim)?
        } else {
            Start::fresh(&config, spec.obs_dim, spec.act_dim(), goal_dim)?
        };
        let mut replay = start.replay;
        let prefilled = match prefill {
            Some(p) => {
                let n = p
                    .source
                    .fill(&mut replay, &spec, goal_dim)
                    .map_err(TrainError::Prefill)?;
                tracing::info!(transitions = n, "replay buffer prefilled from recordings");
                Some(n)
            }
            None => None,
        };
        let mut learner = start.learner;
        if let (Some(n), Some(_)) = (learner.normalizer_mut(), prefilled) {
            // Recorded steps teach the statistics as collected ones would.
            replay.for_each_seen(|input, achieved| n.observe(input, achieved));
        }
        let offline = prefill.is_some_and(|p| p.offline);
        if offline && !replay.ready() {
            return Err(TrainError::Unsupported(
                "--offline needs recorded transitions to learn from (and, for goal tasks, one \
                 complete episode)"
                    .into(),
            ));
        }
        // With a batch of recorded transitions, random exploration steps are not needed. A
        // trained policy acts from the first step; its updates still wait `learning_starts`
        // steps, so that the first minibatches are not drawn from a handful of transitions.
        let learning_starts = if prefilled.is_some_and(|n| n >= config.learner.batch_size as u64) {
            0
        } else {
            tc.learning_starts
        };
        let random_steps = if config.train.init.is_some() {
            0
        } else {
            learning_starts
        };
        let metrics_path = out.metrics();
        let metrics = if opts.resume {
            MetricsWriter::resume(&metrics_path, start.step)
        } else {
            MetricsWriter::create(&metrics_path)
        }
        .map_err(io(&metrics_path))?;
        let input = spec.obs_dim + goal_dim.unwrap_or(0);
        Ok(Self {
            batch: Batch::zeros(config.learner.batch_size, input, spec.act_dim()),
            window: Window::starting_at(start.step, UpdateStats::default()),
            config,
            tc,
            out,
            collector,
            task: TaskInterface::of(eval_env.as_ref()),
            eval_env,
            learner,
            replay,
            rng: start.rng,
            step: start.step,
            episodes: start.episodes,
            best: start.best,
            prefilled,
            host: opts.host.clone(),
            offline,
            learning_starts,
            random_steps,
            metrics,
            started: Instant::now(),
            last_eval: f64::NAN,
            last_success: None,
            checkpoint_due: false,
        })
    }

    /// Rounds until `steps`, then the final checkpoint and summary.
    fn run(&mut self, callback: &mut dyn TrainCallback) -> Result<TrainSummary, TrainError> {
        callback.on_start(self.step, self.tc.steps);
        while self.step < self.tc.steps {
            let before = self.step;
            self.collect()?;
            self.learn(before)?;
            if crossed(before, self.step, self.tc.log_interval) {
                self.log()?;
            }
            if crossed(before, self.step, self.tc.eval_interval) || self.step == self.tc.steps {
                callback.on_eval(&self.evaluate()?);
            }
            callback.on_round(&RoundInfo {
                step: self.step,
                total: self.tc.steps,
                last_eval: self.last_eval,
                gamma: self.learner.discount().gamma(),
                alpha: self.learner.temperature().alpha() as f64,
            });
            if self.tc.checkpoint_interval > 0
                && crossed(before, self.step, self.tc.checkpoint_interval)
            {
                self.checkpoint_due = true;
            }
            let stopping = callback.stop_requested();
            self.checkpoint_due |= stopping;
            if self.checkpoint_due && self.collector.between_episodes() && self.step < self.tc.steps
            {
                self.save_checkpoint(callback.save_hook())?;
                callback.on_checkpoint(self.step, &self.out.checkpoint());
                self.checkpoint_due = false;
                if stopping {
                    return Err(TrainError::Stopped {
                        step: self.step,
                        steps: self.tc.steps,
                        checkpoint: self.out.checkpoint(),
                    });
                }
            }
        }
        // The final checkpoint; if it falls mid-episode a resumed run starts a fresh episode.
        self.save_checkpoint(callback.save_hook())?;
        let summary = self.summary();
        let summary_path = self.out.summary();
        let json = serde_json::to_string_pretty(&summary).expect("summary serialises");
        std::fs::write(&summary_path, json).map_err(io(&summary_path))?;
        callback.on_end(&summary);
        Ok(summary)
    }

    /// One environment step of every copy (or, offline, one loop step without any).
    fn collect(&mut self) -> Result<(), TrainError> {
        if self.offline {
            self.step += 1;
            return Ok(());
        }
        let before = self.step;
        let k = self.collector.len().min((self.tc.steps - before) as usize);
        let (learner, random_steps) = (&mut self.learner, self.random_steps);
        let finished = self.collector.step(
            k,
            &mut self.rng,
            |seen, unit, rng| {
                if let Some(n) = learner.normalizer_mut() {
                    n.observe(seen.input, seen.achieved_goal);
                }
                if before + (seen.copy as u64) < random_steps {
                    uniform_action(seen, unit, rng);
                } else {
                    learner.act(seen.input, false, rng, unit);
                }
            },
            &mut self.replay,
        )?;
        self.step += k as u64;
        self.episodes += finished.len() as u64;
        self.window.returns.extend(finished);
        Ok(())
    }

    /// The gradient steps of the new environment steps past `learning_starts`.
    fn learn(&mut self, before: u64) -> Result<(), TrainError> {
        let fresh = self.step.saturating_sub(before.max(self.learning_starts));
        if fresh > 0 && self.replay.ready() {
            for _ in 0..fresh as usize * self.tc.updates_per_step {
                self.replay.sample_mixed_into(
                    &mut self.batch,
                    self.collector.goal_env().map(|g| g as &dyn GoalReward),
                    self.tc.recent_mix,
                    &mut self.rng,
                )?;
                self.learner.normalize_batch(&mut self.batch);
                self.window
                    .add(self.learner.update(&self.batch, &mut self.rng));
            }
        }
        Ok(())
    }

    /// Writes the logging window's means and starts a new window.
    fn log(&mut self) -> Result<(), TrainError> {
        let w = &self.window;
        let elapsed = w.started.map_or(0.0, |t| t.elapsed().as_secs_f64());
        let record = TrainRecord {
            step: self.step,
            updates: self.learner.updates(),
            episodes: self.episodes,
            episode_return: (!w.returns.is_empty())
                .then(|| w.returns.iter().sum::<f64>() / w.returns.len() as f64),
            gamma: self.learner.discount().gamma(),
            velocity: self.learner.discount().velocity(),
            j_alpha: w.mean(0),
            alpha: self.learner.temperature().alpha() as f64,
            entropy: w.mean(1),
            critic_loss: w.mean(2),
            actor_loss: w.mean(3),
            buffer: self.replay.len(),
            steps_per_s: (self.step - w.start_step) as f64 / elapsed.max(1e-9),
            wall_s: self.started.elapsed().as_secs_f64(),
        };
        self.write(&Record::Train(record))?;
        self.window = Window::starting_at(self.step, self.window.last);
        Ok(())
    }

    /// Evaluates the deterministic policy and records the result.
    fn evaluate(&mut self) -> Result<EvalRecord, TrainError> {
        let tc = &self.tc;
        let result = evaluate(
            &mut self.learner,
            self.eval_env.as_mut(),
            tc.eval_episodes,
            tc.seed,
        )?;
        self.last_eval = result.mean();
        self.last_success = result.success_rate();
        let last = self.last_eval;
        self.best = Some(self.best.map_or(last, |b: f64| b.max(last)));
        let record = EvalRecord {
            step: self.step,
            mean_return: self.last_eval,
            std_return: result.std(),
            success_rate: self.last_success,
            episodes: result.returns.len(),
            gamma: self.learner.discount().gamma(),
            alpha: self.learner.temperature().alpha() as f64,
            wall_s: self.started.elapsed().as_secs_f64(),
        };
        self.write(&Record::Eval(record.clone()))?;
        tracing::debug!(step = self.step, mean_return = last, "evaluation");
        Ok(record)
    }

    fn write(&mut self, record: &Record) -> Result<(), TrainError> {
        let path = self.out.metrics();
        self.metrics.write(record).map_err(io(&path))
    }

    fn save_checkpoint(&self, hook: Option<&dyn SaveHook>) -> Result<(), TrainError> {
        let progress = TrainerProgress {
            step: self.step,
            episodes: self.episodes,
            rng: self.rng.clone(),
            best_eval_return: self.best,
        };
        let dir = self.out.checkpoint();
        let save = Save {
            hook,
            ..Save::new(&dir, &self.config, &self.task, &self.learner)
                .with_memory(&self.replay)
                .with_progress(progress)
        };
        checkpoint::save(save)?;
        Ok(())
    }

    fn summary(&self) -> TrainSummary {
        TrainSummary {
            task: self.tc.task.clone(),
            algo: self.config.algo().name().to_string(),
            seed: self.tc.seed,
            steps: self.step,
            updates: self.learner.updates(),
            wall_s: self.started.elapsed().as_secs_f64(),
            final_eval_mean_return: self.last_eval,
            final_success_rate: self.last_success,
            best_eval_mean_return: self.best.unwrap_or(f64::NAN),
            final_gamma: self.learner.discount().gamma(),
            final_alpha: self.learner.temperature().alpha() as f64,
            prefilled: self.prefilled,
            provenance: Some(self.provenance()),
        }
    }

    fn provenance(&self) -> Provenance {
        let unknown = || "unknown".to_string();
        Provenance {
            cpu: self.host.cpu.clone().unwrap_or_else(unknown),
            kernels: kernel_class().to_string(),
            threads: self.learner.threads(),
            commit: self.host.commit.clone().unwrap_or_else(unknown),
            run_file_hash: self.config.file_hash().unwrap_or_else(unknown),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Counts the rounds it saw; asks to stop when told to.
    #[derive(Default)]
    struct Count {
        rounds: usize,
        stop: bool,
    }

    impl TrainCallback for Count {
        fn on_round(&mut self, _round: &RoundInfo) {
            self.rounds += 1;
        }
        fn stop_requested(&self) -> bool {
            self.stop
        }
    }

    #[test]
    fn a_callback_list_tells_every_callback_and_stops_when_any_asks() {
        let round = RoundInfo {
            step: 1,
            total: 2,
            last_eval: f64::NAN,
            gamma: 0.99,
            alpha: 1.0,
        };
        let (mut a, mut b) = (Count::default(), Count::default());
        {
            let mut list = CallbackList(vec![&mut a, &mut b]);
            list.on_round(&round);
            list.on_round(&round);
            assert!(!list.stop_requested());
            assert!(list.save_hook().is_none());
        }
        assert_eq!((a.rounds, b.rounds), (2, 2));
        b.stop = true;
        assert!(CallbackList(vec![&mut a, &mut b]).stop_requested());
    }

    fn summary(provenance: Option<Provenance>) -> TrainSummary {
        TrainSummary {
            task: "pendulum".into(),
            algo: "eg-tqc".into(),
            seed: 0,
            steps: 400,
            updates: 300,
            wall_s: 1.0,
            final_eval_mean_return: -150.0,
            final_success_rate: None,
            best_eval_mean_return: -150.0,
            final_gamma: 0.99,
            prefilled: None,
            final_alpha: 0.1,
            provenance,
        }
    }

    /// A source that notes the spec it is asked to fill for, then refuses.
    #[derive(Default)]
    struct SpecSpy(std::sync::Mutex<Option<(usize, usize)>>);

    impl TransitionSource for SpecSpy {
        fn fill(
            &self,
            _: &mut Memory,
            spec: &EnvSpec,
            _: Option<usize>,
        ) -> Result<u64, SourceError> {
            *self.0.lock().unwrap() = Some((spec.obs_dim, spec.max_episode_steps));
            Err("seen".into())
        }
    }

    /// Recordings fill a run with the time feature or action repeat at the policy's sizes:
    /// the source is handed the wrapped task's spec (the observation with the time left,
    /// ⌈T/k⌉ steps), and turns the robot's steps into those itself.
    #[test]
    fn a_prefill_source_fills_for_the_wrapped_task() {
        let tmp = tempfile::tempdir().unwrap();
        for (time_feature, action_repeat, expected) in [(true, 1, (4, 200)), (false, 3, (3, 67))] {
            let mut config =
                crate::run_config::RunConfig::parse(crate::run_config::PENDULUM_TOML, "p.toml")
                    .unwrap();
            config.train.time_feature = time_feature;
            config.train.action_repeat = action_repeat;
            let opts = TrainOptions {
                out: tmp.path().join(format!("{time_feature}-{action_repeat}")),
                resume: false,
                host: HostInfo::default(),
            };
            let spy = SpecSpy::default();
            let prefill = Prefill {
                source: &spy,
                offline: false,
            };
            let tasks = crate::env::BuiltinTasks;
            let err = train_with(config, &opts, &tasks, Some(prefill), &mut ())
                .err()
                .unwrap();
            assert!(matches!(err, TrainError::Prefill(_)), "{err}");
            assert_eq!(*spy.0.lock().unwrap(), Some(expected));
        }
    }

    #[test]
    fn summaries_without_provenance_still_read_and_new_ones_carry_it() {
        let old = serde_json::to_value(summary(None)).unwrap();
        assert!(old.get("provenance").is_none(), "{old}");
        let back: TrainSummary = serde_json::from_value(old).unwrap();
        assert_eq!(back, summary(None));

        let p = Provenance {
            cpu: "AMD EPYC".into(),
            kernels: kernel_class().into(),
            threads: 2,
            commit: "0123456789ab-dirty".into(),
            run_file_hash: "cbf29ce484222325".into(),
        };
        let new = serde_json::to_value(summary(Some(p.clone()))).unwrap();
        assert_eq!(new["provenance"]["threads"], 2);
        assert_eq!(new["provenance"]["kernels"], kernel_class());
        let back: TrainSummary = serde_json::from_value(new).unwrap();
        assert_eq!(back.provenance, Some(p));
    }

    /// A run resumed at its last step has no evaluation of its own: its NaN return is written
    /// as `null` and must read back (as NaN), or whoever reads the summary fails on it.
    #[test]
    fn a_summary_with_nan_reads_back() {
        let mut s = summary(None);
        s.final_eval_mean_return = f64::NAN;
        s.best_eval_mean_return = f64::NAN;
        let text = serde_json::to_string(&s).unwrap();
        assert!(text.contains("\"final_eval_mean_return\":null"), "{text}");
        let back: TrainSummary = serde_json::from_str(&text).unwrap();
        assert!(back.final_eval_mean_return.is_nan() && back.best_eval_mean_return.is_nan());
        assert_eq!(back.final_gamma, s.final_gamma);
    }
}
