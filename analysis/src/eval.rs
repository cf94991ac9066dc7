//! `egtqc bag eval`: what a recorded session says about the run — per-episode returns and
//! success, the applied actions, the learner's γ_H/α trace — and, given a checkpoint, how its
//! deterministic policy and its critic relate to the recorded behaviour.
//!
//! The critic's prediction is the mean of the truncated atom pool of Z(s, a_recorded) (the
//! smallest `kept_atoms` of the N·M atoms, the quantity TQC bootstraps on). It estimates the
//! *soft* return under the checkpoint's own policy and γ, so against the recorded discounted
//! return it measures calibration, not a bug: off-policy data and the entropy bonus bias it,
//! and on truncated episodes the recording stops before the value it predicts does.
//!
//! A checkpoint trained with a time feature or action repeat saw its task's steps, not the
//! robot's: the recording is checked at the robot's sizes, and the policy and critic are
//! judged on its policy steps ([`policy_episodes`]: blocks of k robot steps, rewards summed,
//! the time left appended), as the policy node served and learned them. The episodes' rows
//! stay the robot's.

use std::path::{Path, PathBuf};

use serde::Serialize;
use thiserror::Error;

use crate::episodes::{
    check_shape, intervened_steps, load_session, policy_episodes, split_episodes, unscale_action,
    Episode, Session, SessionError, TaskShape,
};
use egtqc_core::checkpoint::{self, Checkpoint, CheckpointError};
use egtqc_core::critic;
use egtqc_core::env::{EnvError, GoalRule, TaskInterface};
use egtqc_core::nn::Workspace;
use egtqc_core::rng::Rng;
use egtqc_core::run_config::TrainConfig;
use egtqc_core::tqc::Learner;
use egtqc_msgs::LearnerStatus;
use egtqc_robot::policy_steps::PolicySteps;

/// Why an evaluation failed.
#[derive(Debug, Error)]
pub enum EvalError {
    /// Reading the session.
    #[error(transparent)]
    Session(#[from] SessionError),
    /// The task named by `--task` or the checkpoint.
    #[error("task")]
    Env(#[from] EnvError),
    /// The checkpoint.
    #[error("checkpoint {path}")]
    Checkpoint {
        /// Checkpoint directory.
        path: PathBuf,
        /// Cause.
        #[source]
        source: CheckpointError,
    },
    /// Inputs that do not fit together (checkpoint vs task vs bag).
    #[error("{0}")]
    Mismatch(String),
}

/// What to evaluate against.
#[derive(Clone, Debug, Default)]
pub struct EvalOptions {
    /// A checkpoint directory (or the run directory holding `checkpoint/`).
    pub policy: Option<PathBuf>,
    /// The task, when no checkpoint names it (success rule, size checks).
    pub task: Option<String>,
    /// Discount of the actual returns; default the checkpoint's γ_H.
    pub gamma: Option<f64>,
    /// The policy node's `intervention_timeout` in that session (seconds; `None`: its
    /// default), which says how long a take-over message commands.
    pub intervention_timeout: Option<f64>,
}

/// The policy node's default `intervention_timeout`, seconds.
pub const DEFAULT_INTERVENTION_TIMEOUT: f64 = 0.5;

/// One recorded episode (a maximal run of consecutive steps).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EpisodeRow {
    /// Simulator episode counter.
    pub episode: u32,
    /// Step index of the first recorded observation (0 unless the recording started late).
    pub first_step: u32,
    /// When its first observation was logged, seconds since the session's first message.
    pub start_s: f64,
    /// The learner's gradient updates at that time (its last status before), where the
    /// session recorded LearnerStatus.
    pub updates_at_start: Option<u64>,
    /// The version of the weights serving actions at that time (from the same status): the
    /// policy this episode mostly ran (a new version may arrive within the episode).
    pub policy_version_at_start: Option<u64>,
    /// Transitions recorded.
    pub length: usize,
    /// Sum of rewards.
    #[serde(rename = "return")]
    pub ret: f64,
    /// Discounted return from the first step, where a γ is known.
    pub discounted_return: Option<f64>,
    /// Success at the last step (goal tasks).
    pub success: Option<bool>,
    /// `terminated`, `truncated` or `cut` (the recording stopped or lost a message).
    pub end: &'static str,
    /// Transitions a human commanded (`~/intervention`), where the session recorded the
    /// policy node's take-over topic.
    pub interventions: Option<usize>,
}

/// Per-dimension statistics of the recorded applied actions (task units).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DimStats {
    /// Action dimension.
    pub dim: usize,
    /// Samples.
    pub count: usize,
    /// Mean.
    pub mean: f64,
    /// Population standard deviation.
    pub std: f64,
    /// Minimum.
    pub min: f64,
    /// Maximum.
    pub max: f64,
}

/// One LearnerStatus sample.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StatusPoint {
    /// Seconds since the first recorded message of the session.
    pub t_s: f64,
    /// γ_H.
    pub gamma_h: f64,
    /// α.
    pub alpha: f64,
    /// Policy entropy estimate.
    pub entropy: f64,
    /// Gradient updates.
    pub updates: u64,
}

/// Summary of the status trace (the statuses from the learner's first update on).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StatusSummary {
    /// Messages in the trace.
    pub count: usize,
    /// Messages published before the learner's first update (`updates` = 0: γ_H and α not
    /// yet set), left out of the trace.
    pub before_first_update: usize,
    /// First γ_H.
    pub gamma_first: f64,
    /// Last γ_H.
    pub gamma_last: f64,
    /// Last α.
    pub alpha_last: f64,
    /// Last update count.
    pub updates_last: u64,
}

/// Mean |a_policy − a_recorded| in task units.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Divergence {
    /// Transitions compared.
    pub samples: usize,
    /// Per action dimension.
    pub per_dim: Vec<f64>,
    /// Over all dimensions.
    pub overall: f64,
    /// Largest single difference.
    pub max: f64,
}

/// Critic prediction against the recorded discounted return.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Calibration {
    /// The discount of the actual returns.
    pub gamma: f64,
    /// Transitions compared.
    pub samples: usize,
    /// Mean predicted return.
    pub mean_predicted: f64,
    /// Mean actual discounted return.
    pub mean_actual: f64,
    /// Mean of (predicted − actual).
    pub mean_error: f64,
    /// Mean |predicted − actual|.
    pub mean_abs_error: f64,
    /// Pearson correlation (NaN when either side is constant).
    pub correlation: f64,
    /// (actual, predicted) per transition, for the plot.
    #[serde(skip)]
    pub points: Vec<(f64, f64)>,
}

/// The checkpoint part of a report.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PolicyReport {
    /// Checkpoint directory.
    pub checkpoint: String,
    /// Its gradient updates.
    pub updates: u64,
    /// Its γ_H.
    pub gamma_h: f64,
    /// What a sample is when it is not one recorded step: the checkpoint was trained with a
    /// time feature or action repeat, and is judged on its own steps (see the module docs).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub policy_steps: Option<String>,
    /// Action divergence.
    pub divergence: Divergence,
    /// Value calibration.
    pub calibration: Calibration,
}

/// Whole-session numbers.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Summary {
    /// Observation messages.
    pub observations: usize,
    /// Recorded episodes (runs).
    pub episodes: usize,
    /// Of which recorded whole (step 0 to the end).
    pub complete_episodes: usize,
    /// Transitions.
    pub transitions: usize,
    /// Mean return of the complete episodes (all episodes if none is complete).
    pub mean_return: f64,
    /// Population std of the same.
    pub std_return: f64,
    /// Mean length of the same.
    pub mean_length: f64,
    /// Success rate (goal tasks).
    pub success_rate: Option<f64>,
    /// LearnerStatus messages.
    pub status_messages: usize,
}

/// Everything `bag eval` reports.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EvalReport {
    /// The session path.
    pub bag: String,
    /// The bags read.
    pub bags: Vec<String>,
    /// The task, where known.
    pub task: Option<String>,
    /// How success was decided.
    pub success_rule: String,
    /// γ used for discounted returns, where known.
    pub gamma: Option<f64>,
    /// Whole-session numbers.
    pub summary: Summary,
    /// Per recorded episode.
    pub episodes: Vec<EpisodeRow>,
    /// Per action dimension.
    pub actions: Vec<DimStats>,
    /// The status trace summary (none when no status follows a first update).
    pub status_summary: Option<StatusSummary>,
    /// The status trace, from the learner's first update on.
    #[serde(skip)]
    pub status: Vec<StatusPoint>,
    /// With `--policy`.
    pub policy: Option<PolicyReport>,
    /// Reader warnings (damaged chunks, missing metadata).
    pub warnings: Vec<String>,
}

fn mean_std(v: &[f64]) -> (f64, f64) {
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    (
        m,
        (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n).sqrt(),
    )
}

/// Pearson correlation of paired samples; NaN when fewer than two or a side is constant.
pub fn correlation(pairs: &[(f64, f64)]) -> f64 {
    if pairs.len() < 2 {
        return f64::NAN;
    }
    let n = pairs.len() as f64;
    let (mx, my) = pairs
        .iter()
        .fold((0.0, 0.0), |(a, b), &(x, y)| (a + x / n, b + y / n));
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for &(x, y) in pairs {
        sxy += (x - mx) * (y - my);
        sxx += (x - mx).powi(2);
        syy += (y - my).powi(2);
    }
    if sxx <= 0.0 || syy <= 0.0 {
        f64::NAN
    } else {
        sxy / (sxx * syy).sqrt()
    }
}

/// Per-dimension statistics of every applied action after a run's first step.
///
/// # Errors
/// [`EvalError::Mismatch`] when the action length changes within the session.
fn action_stats(episodes: &[Episode]) -> Result<Vec<DimStats>, EvalError> {
    let mut dims: Option<usize> = None;
    let mut cols: Vec<Vec<f64>> = Vec::new();
    for e in episodes {
        for s in e.steps.iter().skip(1) {
            let a = &s.msg.applied_action;
            match dims {
                None => {
                    dims = Some(a.len());
                    cols = vec![Vec::new(); a.len()];
                }
                Some(d) if d != a.len() => {
                    return Err(EvalError::Mismatch(format!(
                        "episode {} step {}: applied_action has {} values, earlier steps had {d}",
                        s.msg.episode,
                        s.msg.step,
                        a.len()
                    )))
                }
                Some(_) => {}
            }
            for (c, &v) in cols.iter_mut().zip(a) {
                c.push(v);
            }
        }
    }
    Ok(cols
        .iter()
        .enumerate()
        .map(|(dim, c)| {
            let (mean, std) = mean_std(c);
            DimStats {
                dim,
                count: c.len(),
                mean,
                std,
                min: c.iter().copied().fold(f64::INFINITY, f64::min),
                max: c.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            }
        })
        .collect())
}

/// What the actor pass leaves for the critic: one row per recorded transition.
struct CriticInputs {
    /// Observations (with the goal for goal tasks), `obs_dim` per row.
    obs: Vec<f32>,
    /// Recorded actions in the actor's [-1, 1] units, `act_dim` per row.
    act: Vec<f32>,
    /// Recorded discounted return from each transition's observation.
    actual: Vec<f64>,
}

/// The deterministic actor on every recorded transition against the recorded action, and
/// the critic's inputs for the same transitions.
fn actor_pass(
    learner: &mut Learner,
    task: &TaskInterface,
    episodes: &[Episode],
    gamma: f64,
) -> (Divergence, CriticInputs) {
    let spec = task.spec();
    let goal = task.goal.is_some();
    let (o, a) = (learner.obs_dim(), learner.act_dim());
    let mut rng = Rng::seed_from_u64(0); // deterministic actions draw nothing
    let (mut input, mut unit) = (vec![0.0f32; o], vec![0.0f32; a]);
    let (mut act, mut diff_sum) = (vec![0.0f64; a], vec![0.0f64; a]);
    let mut max_diff = 0.0f64;
    let mut rows = CriticInputs {
        obs: Vec::new(),
        act: Vec::new(),
        actual: Vec::new(),
    };
    for e in episodes {
        let g = e.returns_to_go(gamma);
        for (w, &g_t) in e.steps.windows(2).zip(&g) {
            let (s, next) = (&w[0].msg, &w[1].msg);
            for (d, &v) in input.iter_mut().zip(&s.observation) {
                *d = v as f32;
            }
            if goal {
                for (d, &v) in input[s.observation.len()..].iter_mut().zip(&s.desired_goal) {
                    *d = v as f32;
                }
            }
            learner.act(&input, true, &mut rng, &mut unit);
            spec.scale_action(&unit, &mut act);
            for ((acc, &p), &r) in diff_sum.iter_mut().zip(&act).zip(&next.applied_action) {
                let d = (p - r).abs();
                *acc += d;
                max_diff = max_diff.max(d);
            }
            rows.obs.extend_from_slice(&input);
            let mut rec = vec![0.0f32; a];
            unscale_action(
                &next.applied_action,
                &spec.action_low,
                &spec.action_high,
                &mut rec,
            );
            rows.act.extend_from_slice(&rec);
            rows.actual.push(g_t);
        }
    }
    let samples = rows.actual.len();
    let per_dim: Vec<f64> = diff_sum.iter().map(|s| s / samples.max(1) as f64).collect();
    let overall = per_dim.iter().sum::<f64>() / per_dim.len().max(1) as f64;
    let divergence = Divergence {
        samples,
        per_dim,
        overall,
        max: max_diff,
    };
    (divergence, rows)
}

/// The critic's prediction per row: the mean of the truncated atom pool of Z(s, a).
fn critic_predictions(learner: &Learner, rows: &CriticInputs) -> Vec<f64> {
    let (o, a) = (learner.obs_dim(), learner.act_dim());
    let samples = rows.actual.len();
    let kept = learner.config().kept_atoms();
    let net = learner.critic();
    const CHUNK: usize = 256;
    let mut ws = Workspace::new(net.shape(), CHUNK);
    let mut predicted = Vec::with_capacity(samples);
    let mut pool: Vec<f32> = Vec::new();
    for start in (0..samples).step_by(CHUNK) {
        let n = CHUNK.min(samples - start);
        critic::evaluate(
            net,
            &mut ws,
            &rows.obs[start * o..(start + n) * o],
            &rows.act[start * a..(start + n) * a],
            n,
            o,
        );
        let out = ws.output();
        let width = out.len() / n;
        for r in 0..n {
            pool.clear();
            pool.extend_from_slice(&out[r * width..(r + 1) * width]);
            pool.sort_unstable_by(f32::total_cmp);
            let k = kept.min(pool.len()).max(1);
            predicted.push(pool[..k].iter().map(|&z| f64::from(z)).sum::<f64>() / k as f64);
        }
    }
    predicted
}

/// Predicted against actual returns.
fn calibration(gamma: f64, actual: &[f64], predicted: Vec<f64>) -> Calibration {
    let points: Vec<(f64, f64)> = actual.iter().copied().zip(predicted).collect();
    let samples = actual.len();
    let n = samples.max(1) as f64;
    Calibration {
        gamma,
        samples,
        mean_predicted: points.iter().map(|p| p.1).sum::<f64>() / n,
        mean_actual: points.iter().map(|p| p.0).sum::<f64>() / n,
        mean_error: points.iter().map(|p| p.1 - p.0).sum::<f64>() / n,
        mean_abs_error: points.iter().map(|p| (p.1 - p.0).abs()).sum::<f64>() / n,
        correlation: correlation(&points),
        points,
    }
}

/// The checkpoint's actor and critic on every recorded transition.
fn policy_report(
    learner: &mut Learner,
    task: &TaskInterface,
    episodes: &[Episode],
    gamma: f64,
    checkpoint: &Path,
) -> PolicyReport {
    let (divergence, rows) = actor_pass(learner, task, episodes, gamma);
    let predicted = critic_predictions(learner, &rows);
    PolicyReport {
        checkpoint: checkpoint.display().to_string(),
        updates: learner.updates(),
        gamma_h: learner.discount().gamma(),
        policy_steps: None,
        divergence,
        calibration: calibration(gamma, &rows.actual, predicted),
    }
}

/// [`policy_report`] after checking that the checkpoint's sizes fit the task.
///
/// # Errors
/// [`EvalError::Mismatch`] when they do not.
fn checked_policy_report(
    mut learner: Learner,
    task: &TaskInterface,
    episodes: &[Episode],
    gamma: Option<f64>,
    dir: &Path,
) -> Result<PolicyReport, EvalError> {
    let spec = task.spec();
    let expected = task.policy_input_dim();
    if learner.obs_dim() != expected || learner.act_dim() != spec.act_dim() {
        return Err(EvalError::Mismatch(format!(
            "checkpoint {} takes {} inputs and {} actions, task {} has {expected} and {}",
            dir.display(),
            learner.obs_dim(),
            learner.act_dim(),
            spec.name,
            spec.act_dim()
        )));
    }
    let g = gamma.unwrap_or_else(|| learner.discount().gamma());
    Ok(policy_report(&mut learner, task, episodes, g, dir))
}

/// The checkpoint named by `--policy`, with its directory.
///
/// # Errors
/// [`EvalError::Checkpoint`] when it does not load.
fn load_checkpoint(policy: Option<&Path>) -> Result<Option<(PathBuf, Checkpoint)>, EvalError> {
    let Some(p) = policy else {
        return Ok(None);
    };
    let dir = checkpoint::locate(p);
    let c = checkpoint::load(&dir).map_err(|source| EvalError::Checkpoint {
        path: dir.clone(),
        source,
    })?;
    Ok(Some((dir, c)))
}

/// For a checkpoint trained with a time feature or action repeat, the robot's interface
/// (what the recording must fit) and the turning of its steps into the policy's; `None`
/// for one trained on the robot's own steps.
///
/// # Errors
/// [`EvalError::Mismatch`] when no robot can have been served the checkpoint, or when the
/// task is not the one it was trained on (the wrappers' sizes are known for that one only).
fn robot_side(
    dir: &Path,
    c: &Checkpoint,
    interface: &TaskInterface,
) -> Result<Option<(TaskInterface, PolicySteps)>, EvalError> {
    let train = &c.meta.config.train;
    let steps = PolicySteps::for_run(train, interface.max_episode_steps)
        .map_err(|e| EvalError::Mismatch(format!("--policy {}: {e}", dir.display())))?;
    let Some(steps) = steps else {
        return Ok(None);
    };
    if c.task_interface() != Some(interface) {
        return Err(EvalError::Mismatch(format!(
            "--policy {} was trained with a time feature or action repeat on `{}`: a recording \
             is judged against that task only (leave out --task, or pass --task {})",
            dir.display(),
            train.task,
            train.task
        )));
    }
    Ok(Some((train.robot_interface(interface), steps)))
}

/// What one sample of a policy report is for a checkpoint of `train`'s wrappers.
fn describe_policy_steps(train: &TrainConfig) -> String {
    let mut parts = Vec::new();
    if train.action_repeat > 1 {
        parts.push(format!(
            "one per {k} recorded steps (train.action_repeat = {k}: the first step's \
             observation, the {k} rewards summed)",
            k = train.action_repeat
        ));
    }
    if train.time_feature {
        parts.push("the time left appended to the observation (train.time_feature)".to_string());
    }
    format!("the checkpoint's own steps: {}", parts.join("; "))
}

/// The interface of the task to judge success and sizes by: the checkpoint's own when it
/// records one for that task (no simulator needed), else the live task's. Without a
/// checkpoint a task that cannot be built is only a warning (success then falls back to the
/// reward).
///
/// # Errors
/// [`EvalError::Env`] when a checkpoint needs the task and it cannot be built.
fn task_interface(
    task: Option<&str>,
    ckpt: Option<&Checkpoint>,
) -> Result<Option<TaskInterface>, EvalError> {
    let Some(t) = task else {
        return Ok(None);
    };
    let recorded = ckpt
        .filter(|c| c.meta.config.train.task == t)
        .and_then(Checkpoint::task_interface);
    if let Some(interface) = recorded {
        return Ok(Some(interface.clone()));
    }
    match egtqc_tasks::make(t) {
        Ok(e) => Ok(Some(TaskInterface::of(e.as_ref()))),
        Err(e) if ckpt.is_some() => Err(e.into()),
        Err(e) => {
            tracing::warn!("cannot build task {t} ({e}); success falls back to reward == 0");
            Ok(None)
        }
    }
}

/// The recorded sizes against the task's.
///
/// # Errors
/// [`EvalError::Session`] for the first vector of the wrong size.
fn check_task_shape(task: &TaskInterface, episodes: &[Episode]) -> Result<(), EvalError> {
    let shape = TaskShape {
        task: task.name.clone(),
        obs_dim: task.obs_dim,
        act_dim: task.act_dim(),
        goal_dim: task.goal_dim(),
    };
    Ok(check_shape(episodes, &shape)?)
}

/// How an episode's success is decided.
enum SuccessRule {
    /// The task's `is_success` on the last step's goals.
    Task(GoalRule),
    /// Goals were recorded but the task is unknown: Fetch's 0 reward at the last step.
    ZeroReward,
    /// Not a goal task.
    None,
}

impl SuccessRule {
    fn describe(&self) -> String {
        match self {
            Self::Task(_) => "the task's is_success on the last step's achieved/desired goal",
            Self::ZeroReward => {
                "reward == 0 at the last step (Fetch's −1/0 rewards; pass --task for is_success)"
            }
            Self::None => "none (not a goal task)",
        }
        .to_string()
    }

    fn of(&self, e: &Episode) -> Option<bool> {
        let last = &e.steps[e.steps.len() - 1].msg;
        match self {
            Self::Task(g) => Some(g.is_success(&last.achieved_goal, &last.desired_goal)),
            Self::ZeroReward if !e.is_empty() => Some(last.reward == 0.0),
            _ => None,
        }
    }
}

/// The log time every `t_s` and `start_s` counts from: the session's first message.
fn session_start(session: &Session) -> u64 {
    session
        .steps
        .first()
        .map(|s| s.log_time)
        .into_iter()
        .chain(session.status.first().map(|s| s.0))
        .min()
        .unwrap_or(0)
}

/// One row per recorded episode.
fn episode_rows(
    episodes: &[Episode],
    session: &Session,
    success: &SuccessRule,
    gamma: Option<f64>,
    intervention_timeout: f64,
) -> Vec<EpisodeRow> {
    let (status, t0) = (&session.status, session_start(session));
    episodes
        .iter()
        .map(|e| {
            let last = &e.steps[e.steps.len() - 1].msg;
            let start = e.steps[0].log_time;
            // The last status logged at or before the episode's first observation.
            let before = status.partition_point(|(t, _)| *t <= start);
            let at_start = |f: fn(&LearnerStatus) -> u64| {
                (!status.is_empty()).then(|| before.checked_sub(1).map_or(0, |i| f(&status[i].1)))
            };
            EpisodeRow {
                episode: e.episode,
                first_step: e.steps[0].msg.step,
                start_s: start.saturating_sub(t0) as f64 * 1e-9,
                updates_at_start: at_start(|s| s.updates),
                policy_version_at_start: at_start(|s| s.policy_version),
                length: e.len(),
                ret: e.undiscounted_return(),
                discounted_return: gamma
                    .map(|g| e.returns_to_go(g).first().copied().unwrap_or(0.0)),
                success: success.of(e),
                end: if last.terminated {
                    "terminated"
                } else if last.truncated {
                    "truncated"
                } else {
                    "cut"
                },
                interventions: session
                    .interventions
                    .as_ref()
                    .map(|times| intervened_steps(e, times, intervention_timeout)),
            }
        })
        .collect()
}

/// Whole-session numbers: means over the complete episodes (all of them if none is).
fn summarize(session: &Session, episodes: &[Episode], rows: &[EpisodeRow]) -> Summary {
    let complete: Vec<&EpisodeRow> = episodes
        .iter()
        .zip(rows)
        .filter(|(e, _)| e.is_complete())
        .map(|(_, r)| r)
        .collect();
    let basis: Vec<&EpisodeRow> = if complete.is_empty() {
        rows.iter().collect()
    } else {
        complete.clone()
    };
    let (mean_return, std_return) = mean_std(&basis.iter().map(|r| r.ret).collect::<Vec<_>>());
    let successes: Vec<bool> = basis.iter().filter_map(|r| r.success).collect();
    Summary {
        observations: session.steps.len(),
        episodes: rows.len(),
        complete_episodes: complete.len(),
        transitions: episodes.iter().map(Episode::len).sum(),
        mean_return,
        std_return,
        mean_length: basis.iter().map(|r| r.length as f64).sum::<f64>() / basis.len().max(1) as f64,
        success_rate: (!successes.is_empty())
            .then(|| successes.iter().filter(|&&s| s).count() as f64 / successes.len() as f64),
        status_messages: session.status.len(),
    }
}

/// The learner's trace from its first update on, and its summary. A status published before
/// the first update (`updates` = 0) holds no learned γ_H or α yet (both read 0), so it is left
/// out, only counted.
pub fn status_trace(
    status: &[(u64, LearnerStatus)],
    t0: u64,
) -> (Vec<StatusPoint>, Option<StatusSummary>) {
    let trace: Vec<StatusPoint> = status
        .iter()
        .filter(|(_, s)| s.updates > 0)
        .map(|(t, s)| StatusPoint {
            t_s: t.saturating_sub(t0) as f64 * 1e-9,
            gamma_h: s.gamma_h,
            alpha: s.alpha,
            entropy: s.entropy,
            updates: s.updates,
        })
        .collect();
    let summary = match (trace.first(), trace.last()) {
        (Some(f), Some(l)) => Some(StatusSummary {
            count: trace.len(),
            before_first_update: status.len() - trace.len(),
            gamma_first: f.gamma_h,
            gamma_last: l.gamma_h,
            alpha_last: l.alpha,
            updates_last: l.updates,
        }),
        _ => None,
    };
    (trace, summary)
}

/// Evaluates the session at `bag` (see the module docs).
///
/// # Errors
/// See [`EvalError`]: an unreadable session, a task that cannot be built when a checkpoint
/// needs it, a checkpoint that does not fit the task, or recorded sizes that do not fit it.
pub fn evaluate_bag(bag: &Path, opts: &EvalOptions) -> Result<EvalReport, EvalError> {
    let session = load_session(bag)?;
    let episodes = split_episodes(&session.steps);
    let ckpt = load_checkpoint(opts.policy.as_deref())?;
    let task = opts
        .task
        .clone()
        .or_else(|| ckpt.as_ref().map(|(_, c)| c.meta.config.train.task.clone()));
    let interface = task_interface(task.as_deref(), ckpt.as_ref().map(|(_, c)| c))?;
    let robot = match (&ckpt, &interface) {
        (Some((dir, c)), Some(interface)) => robot_side(dir, c, interface)?,
        _ => None,
    };
    if let Some(interface) = robot.as_ref().map(|r| &r.0).or(interface.as_ref()) {
        check_task_shape(interface, &episodes)?;
    }
    let gamma = opts
        .gamma
        .or_else(|| ckpt.as_ref().map(|(_, c)| c.learner.discount().gamma()));
    let success = match interface.as_ref().and_then(|i| i.goal) {
        Some(g) => SuccessRule::Task(g),
        None if session.steps.iter().any(|s| !s.msg.desired_goal.is_empty()) => {
            SuccessRule::ZeroReward
        }
        None => SuccessRule::None,
    };
    let t0 = session_start(&session);
    let timeout = opts
        .intervention_timeout
        .unwrap_or(DEFAULT_INTERVENTION_TIMEOUT);
    let rows = episode_rows(&episodes, &session, &success, gamma, timeout);
    let summary = summarize(&session, &episodes, &rows);
    let (status, status_summary) = status_trace(&session.status, t0);
    let policy = match (ckpt, &interface) {
        (Some((dir, c)), Some(interface)) => {
            let policy_steps = robot.map(|(_, mut steps)| policy_episodes(&episodes, &mut steps));
            let seen = policy_steps.as_deref().unwrap_or(&episodes);
            let described = policy_steps
                .is_some()
                .then(|| describe_policy_steps(&c.meta.config.train));
            let mut report = checked_policy_report(c.learner, interface, seen, gamma, &dir)?;
            report.policy_steps = described;
            Some(report)
        }
        _ => None,
    };
    Ok(EvalReport {
        bag: bag.display().to_string(),
        bags: session
            .bags
            .iter()
            .map(|b| b.display().to_string())
            .collect(),
        task,
        success_rule: success.describe(),
        gamma,
        summary,
        episodes: rows,
        actions: action_stats(&episodes)?,
        status_summary,
        status,
        policy,
        warnings: session
            .warnings
            .iter()
            .map(|(b, w)| format!("{}: {w}", b.display()))
            .collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn correlation_of_lines_and_constants() {
        let up: Vec<(f64, f64)> = (0..5).map(|i| (i as f64, 2.0 * i as f64 + 1.0)).collect();
        assert!((correlation(&up) - 1.0).abs() < 1e-12);
        let down: Vec<(f64, f64)> = (0..5).map(|i| (i as f64, -(i as f64))).collect();
        assert!((correlation(&down) + 1.0).abs() < 1e-12);
        assert!(correlation(&[(0.0, 1.0), (1.0, 1.0)]).is_nan());
    }

    #[test]
    fn the_status_trace_starts_at_the_first_update() {
        let st = |t: u64, updates: u64, gamma_h: f64| {
            (
                t,
                LearnerStatus {
                    gamma_h,
                    alpha: gamma_h / 10.0,
                    updates,
                    ..LearnerStatus::default()
                },
            )
        };
        let status = [
            st(1_500_000_000, 0, 0.0),
            st(2_000_000_000, 0, 0.0),
            st(2_500_000_000, 40, 0.99),
            st(3_000_000_000, 90, 0.985),
        ];
        let (trace, summary) = status_trace(&status, 1_000_000_000);
        assert_eq!(trace.len(), 2);
        assert_eq!((trace[0].t_s, trace[0].updates), (1.5, 40));
        let summary = summary.unwrap();
        assert_eq!((summary.count, summary.before_first_update), (2, 2));
        assert_eq!((summary.gamma_first, summary.gamma_last), (0.99, 0.985));
        assert_eq!(summary.updates_last, 90);
        // Before any update there is no trace at all.
        assert_eq!(status_trace(&status[..2], 0), (Vec::new(), None));
    }
}
