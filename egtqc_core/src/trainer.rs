//! The training loop: collect with the stochastic policy, learn from replay, evaluate, save.
//!
//! Goal-conditioned tasks (Fetch) are trained with hindsight experience replay: the policy
//! sees the observation followed by the desired goal, and sampled goals are relabelled.
//!
//! Random actions fill the buffer for the first `learning_starts` steps; after that every
//! environment step is followed by `updates_per_step` gradient steps (sb3's `train_freq = 1`).
//! With `envs` copies of the task ([`Collector`]) a round steps every copy once, then runs the
//! gradient steps of all the new environment steps.
//! Recorded sessions (`train --from-bag`) prefill the buffer before the first step; with at
//! least one batch of them the random phase is skipped, and `offline` runs drop the
//! environment steps altogether (each loop step is then `updates_per_step` updates).
//! Checkpoints are taken between episodes (of every copy), where the whole trainer state is
//! the learner, the replay buffer, the counters and one RNG — so `--resume` continues bit for
//! bit. (With several copies and tasks that terminate early, the copies may rarely be between
//! episodes together; the checkpoint then waits for that.)

use std::path::{Path, PathBuf};
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::bag::episodes::{check_shape, unscale_action, Episode, SessionError, TaskShape};
use crate::checkpoint::{self, CheckpointError, TrainerProgress};
use crate::collector::{uniform_action, CollectError, Collector};
use crate::env::{self, EnvError};
use crate::eval::evaluate;
use crate::memory::{Memory, MemoryError, StepGoals};
use crate::metrics::{EvalRecord, MetricsWriter, Record, TrainRecord};
use crate::rng::Rng;
use crate::run_config::RunConfig;
use crate::tqc::{Batch, Learner, LearnerError, UpdateStats};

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
    #[error("{path}: {source}")]
    Io {
        /// File.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// `--resume` without a resumable checkpoint, or with a different configuration.
    #[error("cannot resume: {0}")]
    Resume(String),
    /// A request this trainer cannot carry out.
    #[error("{0}")]
    Unsupported(String),
    /// Recorded transitions that do not fit the task.
    #[error("recorded transitions: {0}")]
    Prefill(#[from] SessionError),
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

/// Recorded experience to start from (`train --from-bag`).
#[derive(Clone, Debug, Default)]
pub struct Prefill {
    /// Runs of consecutive recorded steps ([`crate::bag::episodes::split_episodes`]).
    pub episodes: Vec<Episode>,
    /// Learn from the recording only: no environment steps except evaluation.
    pub offline: bool,
}

/// Options that are not part of the run configuration.
#[derive(Clone, Debug)]
pub struct TrainOptions {
    /// Run directory (metrics.jsonl, summary.json, checkpoint/).
    pub out: PathBuf,
    /// Continue from `out/checkpoint`.
    pub resume: bool,
    /// Draw a progress bar on stderr.
    pub progress: bool,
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
    pub wall_s: f64,
    /// Mean return of the last evaluation.
    pub final_eval_mean_return: f64,
    /// Success rate of the last evaluation (goal tasks).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub final_success_rate: Option<f64>,
    /// Best evaluation mean return.
    pub best_eval_mean_return: f64,
    /// γ_H at the end.
    pub final_gamma: f64,
    /// Transitions loaded from recordings before training (`--from-bag`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prefilled: Option<u64>,
    /// α at the end.
    pub final_alpha: f64,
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

/// Trains according to `config`, writing into `opts.out`.
///
/// # Errors
/// See [`TrainError`].
pub fn train(config: RunConfig, opts: &TrainOptions) -> Result<TrainSummary, TrainError> {
    train_with(config, opts, None)
}

/// [`train`], starting from recorded transitions (see the module docs).
///
/// # Errors
/// See [`TrainError`]; [`TrainError::Prefill`] when the recording does not fit the task, and
/// [`TrainError::Unsupported`] for a prefill with `resume`, or `offline` without transitions.
pub fn train_with(
    config: RunConfig,
    opts: &TrainOptions,
    prefill: Option<&Prefill>,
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
    pool.install(|| train_in_pool(config, opts, prefill))
}

/// Pushes the recorded transitions into `memory`: (obs_t, applied_action_{t+1} mapped back
/// to [−1, 1], reward_{t+1}, obs_{t+1}, flags_{t+1}); goal tasks with their goals, and a run
/// that was cut before its end is abandoned (HER samples whole episodes only). Returns the
/// transitions stored.
fn push_recorded(
    memory: &mut Memory,
    episodes: &[Episode],
    spec: &env::EnvSpec,
    goal_dim: Option<usize>,
) -> Result<u64, TrainError> {
    check_shape(
        episodes,
        &TaskShape {
            task: spec.name.clone(),
            obs_dim: spec.obs_dim,
            act_dim: spec.act_dim(),
            goal_dim,
        },
    )?;
    let f32s = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<f32>>();
    let mut unit = vec![0.0f32; spec.act_dim()];
    let mut stored = 0u64;
    for e in episodes.iter().filter(|e| !e.is_empty()) {
        for w in e.steps.windows(2) {
            let (s, n) = (&w[0].msg, &w[1].msg);
            unscale_action(
                &n.applied_action,
                &spec.action_low,
                &spec.action_high,
                &mut unit,
            );
            let (obs, next) = (f32s(&s.observation), f32s(&n.observation));
            let (achieved, desired, next_achieved) = (
                f32s(&s.achieved_goal),
                f32s(&s.desired_goal),
                f32s(&n.achieved_goal),
            );
            let goals = goal_dim.map(|_| StepGoals {
                achieved: &achieved,
                desired: &desired,
                next_achieved: &next_achieved,
            });
            memory.push(
                &obs,
                &unit,
                n.reward as f32,
                &next,
                n.terminated,
                n.truncated,
                goals,
            )?;
            stored += 1;
        }
        if !e.is_done() {
            memory.abandon_episode();
        }
    }
    Ok(stored)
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
        let mut replay = match ckpt.take_memory() {
            Some(m @ Memory::Her(_)) if goal_dim.is_some() => m,
            Some(m @ Memory::Plain(_)) if goal_dim.is_none() => m,
            Some(_) => {
                return Err(TrainError::Resume(
                    "the checkpoint's replay buffer is of the other kind (plain vs hindsight)"
                        .into(),
                ))
            }
            None => {
                return Err(TrainError::Resume(
                    "the checkpoint has no replay buffer".into(),
                ))
            }
        };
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

fn train_in_pool(
    config: RunConfig,
    opts: &TrainOptions,
    prefill: Option<&Prefill>,
) -> Result<TrainSummary, TrainError> {
    let tc = config.train.clone();
    let mut collector = Collector::new(&tc.task, tc.envs)?;
    let mut eval_env = env::make(&tc.task)?;
    let spec = collector.spec().clone();
    let goal_dim = collector.goal_dim();
    if prefill.is_some() && opts.resume {
        return Err(TrainError::Unsupported(
            "recorded transitions cannot be added to a resumed run (its buffer is restored from \
             the checkpoint)"
                .into(),
        ));
    }
    let (env_obs, a) = (spec.obs_dim, spec.act_dim());
    // The policy of a goal task sees the observation followed by the desired goal.
    let o = env_obs + goal_dim.unwrap_or(0);
    std::fs::create_dir_all(&opts.out).map_err(io(&opts.out))?;
    let ckpt_dir = opts.out.join("checkpoint");

    let Start {
        mut learner,
        mut replay,
        mut rng,
        mut step,
        mut episodes,
        mut best,
    } = if opts.resume {
        Start::resume(&config, &ckpt_dir, goal_dim)?
    } else {
        let mut rng = Rng::seed_from_u64(tc.seed);
        Start {
            learner: Learner::new(config.learner.clone(), o, a, &mut rng)?.with_threads(tc.threads),
            replay: Memory::new(
                tc.buffer_size,
                env_obs,
                a,
                goal_dim,
                tc.her.unwrap_or_default(),
            ),
            rng,
            step: 0,
            episodes: 0,
            best: None,
        }
    };

    let prefilled = match prefill {
        Some(p) => {
            let n = push_recorded(&mut replay, &p.episodes, &spec, goal_dim)?;
            tracing::info!(transitions = n, "replay buffer prefilled from recordings");
            Some(n)
        }
        None => None,
    };
    let offline = prefill.is_some_and(|p| p.offline);
    if offline && !replay.ready() {
        return Err(TrainError::Unsupported(
            "--offline needs recorded transitions to learn from (and, for goal tasks, one \
             complete episode)"
                .into(),
        ));
    }
    // With a batch of recorded transitions, random exploration steps are not needed.
    let learning_starts = if prefilled.is_some_and(|n| n >= config.learner.batch_size as u64) {
        0
    } else {
        tc.learning_starts
    };

    let metrics_path = opts.out.join("metrics.jsonl");
    let mut metrics = MetricsWriter::open(&metrics_path, opts.resume).map_err(io(&metrics_path))?;
    let bar = if opts.progress {
        ProgressBar::new(tc.steps)
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} steps ({per_sec}) {msg}",
        )
        .expect("valid template"),
    );
    bar.set_position(step);

    let started = Instant::now();
    let mut batch = Batch::zeros(config.learner.batch_size, o, a);
    let mut window = Window {
        started: Some(Instant::now()),
        start_step: step,
        ..Window::default()
    };
    let mut last_eval = f64::NAN;
    let mut last_success: Option<f64> = None;
    let mut checkpoint_due = false;

    while step < tc.steps {
        let before = step;
        if offline {
            step += 1;
        } else {
            let k = collector.len().min((tc.steps - step) as usize);
            let finished = collector.step(
                k,
                &mut rng,
                |i, input, unit, rng| {
                    if before + (i as u64) < learning_starts {
                        uniform_action(i, input, unit, rng);
                    } else {
                        learner.act(input, false, rng, unit);
                    }
                },
                &mut replay,
            )?;
            step += k as u64;
            episodes += finished.len() as u64;
            window.returns.extend(finished);
        }

        // The gradient steps of the new environment steps past `learning_starts`.
        let fresh = step.saturating_sub(before.max(learning_starts));
        if fresh > 0 && replay.ready() {
            for _ in 0..fresh as usize * tc.updates_per_step {
                replay.sample_into(&mut batch, collector.goal_env(), &mut rng)?;
                window.add(learner.update(&batch, &mut rng));
            }
        }

        if crossed(before, step, tc.log_interval) {
            let elapsed = window.started.map_or(0.0, |t| t.elapsed().as_secs_f64());
            let record = TrainRecord {
                step,
                updates: learner.updates(),
                episodes,
                episode_return: (!window.returns.is_empty())
                    .then(|| window.returns.iter().sum::<f64>() / window.returns.len() as f64),
                gamma: learner.discount().gamma(),
                velocity: learner.discount().velocity(),
                j_alpha: window.mean(0),
                alpha: learner.temperature().alpha() as f64,
                entropy: window.mean(1),
                critic_loss: window.mean(2),
                actor_loss: window.mean(3),
                buffer: replay.len(),
                steps_per_s: (step - window.start_step) as f64 / elapsed.max(1e-9),
                wall_s: started.elapsed().as_secs_f64(),
            };
            metrics
                .write(&Record::Train(record))
                .map_err(io(&metrics_path))?;
            window = Window {
                started: Some(Instant::now()),
                start_step: step,
                last: window.last,
                ..Window::default()
            };
        }

        if crossed(before, step, tc.eval_interval) || step == tc.steps {
            let result = evaluate(&mut learner, eval_env.as_mut(), tc.eval_episodes, tc.seed)?;
            last_eval = result.mean();
            last_success = result.success_rate();
            best = Some(best.map_or(last_eval, |b: f64| b.max(last_eval)));
            let record = EvalRecord {
                step,
                mean_return: last_eval,
                std_return: result.std(),
                success_rate: last_success,
                episodes: result.returns.len(),
                gamma: learner.discount().gamma(),
                alpha: learner.temperature().alpha() as f64,
                wall_s: started.elapsed().as_secs_f64(),
            };
            metrics
                .write(&Record::Eval(record))
                .map_err(io(&metrics_path))?;
            tracing::debug!(step, mean_return = last_eval, "evaluation");
        }
        bar.set_position(step);
        bar.set_message(format!(
            "eval {last_eval:.1}  γ_H {:.5}  α {:.3}",
            learner.discount().gamma(),
            learner.temperature().alpha()
        ));

        if tc.checkpoint_interval > 0 && crossed(before, step, tc.checkpoint_interval) {
            checkpoint_due = true;
        }
        if checkpoint_due && collector.between_episodes() && step < tc.steps {
            let progress = TrainerProgress {
                step,
                episodes,
                rng: rng.clone(),
                best_eval_return: best,
            };
            checkpoint::save(&ckpt_dir, &config, &learner, Some(&replay), Some(progress))?;
            checkpoint_due = false;
        }
    }
    bar.finish_and_clear();

    // The final checkpoint; if it falls mid-episode a resumed run starts a fresh episode.
    let progress = TrainerProgress {
        step,
        episodes,
        rng,
        best_eval_return: best,
    };
    checkpoint::save(&ckpt_dir, &config, &learner, Some(&replay), Some(progress))?;
    let summary = TrainSummary {
        task: tc.task.clone(),
        algo: config.algo().name().to_string(),
        seed: tc.seed,
        steps: step,
        updates: learner.updates(),
        wall_s: started.elapsed().as_secs_f64(),
        final_eval_mean_return: last_eval,
        final_success_rate: last_success,
        best_eval_mean_return: best.unwrap_or(f64::NAN),
        final_gamma: learner.discount().gamma(),
        final_alpha: learner.temperature().alpha() as f64,
        prefilled,
    };
    let summary_path = opts.out.join("summary.json");
    let json = serde_json::to_string_pretty(&summary).expect("summary serialises");
    std::fs::write(&summary_path, json).map_err(io(&summary_path))?;
    Ok(summary)
}
