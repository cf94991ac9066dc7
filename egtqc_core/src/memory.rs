//! Where the trainer stores experience: plain replay for ordinary tasks, hindsight replay for
//! goal-conditioned ones. One type so the training loop reads the same for both.

use thiserror::Error;

use crate::env::GoalReward;
use crate::her::{HerConfig, HerError, HerReplayBuffer, HerStep};
use crate::replay::{RecentMix, ReplayBuffer, ReplayError, Transition};
use crate::rng::Rng;
use crate::tqc::Batch;

/// Errors of storing or sampling experience.
#[derive(Debug, Error)]
pub enum MemoryError {
    /// Plain replay.
    #[error("replay buffer")]
    Replay(#[from] ReplayError),
    /// Hindsight replay.
    #[error("HER buffer")]
    Her(#[from] HerError),
    /// A sampling scheme the storage kind does not have.
    #[error("{0} is not available with hindsight replay")]
    Unsupported(&'static str),
}

/// Goals around one step of a goal-conditioned task.
#[derive(Clone, Copy, Debug)]
pub struct StepGoals<'a> {
    /// Goal achieved before the step.
    pub achieved: &'a [f32],
    /// The episode's goal.
    pub desired: &'a [f32],
    /// Goal achieved after the step.
    pub next_achieved: &'a [f32],
}

/// Experience storage of a run.
#[derive(Debug)]
pub enum Memory {
    /// Uniform replay of (s, a, r, s′) (policy input = observation).
    Plain(ReplayBuffer),
    /// Goal relabelling (policy input = observation ‖ goal).
    Her(HerReplayBuffer),
}

impl Memory {
    /// Storage for a task: HER when `goal_dim` is given.
    pub fn new(
        capacity: usize,
        obs_dim: usize,
        act_dim: usize,
        goal_dim: Option<usize>,
        her: HerConfig,
    ) -> Self {
        match goal_dim {
            Some(g) => Self::Her(HerReplayBuffer::new(capacity, obs_dim, g, act_dim, her)),
            None => Self::Plain(ReplayBuffer::new(capacity, obs_dim, act_dim)),
        }
    }

    /// Stored transitions.
    pub fn len(&self) -> usize {
        match self {
            Self::Plain(r) => r.len(),
            Self::Her(h) => h.len(),
        }
    }

    /// Whether nothing is stored.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Stores one environment step; `goals` must be given exactly for HER storage.
    ///
    /// # Errors
    /// Invalid values (nothing is stored), or goals missing/present against the storage kind.
    #[allow(clippy::too_many_arguments)]
    pub fn push(
        &mut self,
        obs: &[f32],
        action: &[f32],
        reward: f32,
        next_obs: &[f32],
        terminated: bool,
        truncated: bool,
        goals: Option<StepGoals<'_>>,
    ) -> Result<(), MemoryError> {
        match (self, goals) {
            (Self::Plain(r), None) => Ok(r.push(Transition {
                obs,
                action,
                reward,
                next_obs,
                terminated,
            })?),
            (Self::Her(h), Some(g)) => Ok(h.push(HerStep {
                obs,
                achieved_goal: g.achieved,
                desired_goal: g.desired,
                action,
                reward,
                next_obs,
                next_achieved_goal: g.next_achieved,
                terminated,
                truncated,
            })?),
            (Self::Plain(_), Some(_)) => Err(ReplayError::Length {
                field: "goals",
                got: 1,
                expected: 0,
            }
            .into()),
            (Self::Her(_), None) => Err(HerError::Length {
                field: "goals",
                got: 0,
                expected: 1,
            }
            .into()),
        }
    }

    /// Drops the steps of the episode in progress (HER only: relabelling needs whole
    /// episodes, so one with a gap, e.g. lost messages, must not be sampled). Plain replay
    /// keeps its transitions: each stands alone.
    pub fn abandon_episode(&mut self) {
        if let Self::Her(h) = self {
            h.abandon_episode();
        }
    }

    /// Whether a batch can be drawn (HER needs one complete episode).
    pub fn ready(&self) -> bool {
        match self {
            Self::Plain(r) => !r.is_empty(),
            Self::Her(h) => h.episodes() > 0,
        }
    }

    /// Fills `batch`; HER recomputes relabelled rewards with `goal_reward` (the task, or the
    /// goal rule of its checkpoint).
    ///
    /// # Errors
    /// Empty storage, or a HER sample without a goal task.
    pub fn sample_into(
        &self,
        batch: &mut Batch,
        goal_reward: Option<&dyn GoalReward>,
        rng: &mut Rng,
    ) -> Result<(), MemoryError> {
        match self {
            Self::Plain(r) => Ok(r.sample_into(batch, rng)?),
            Self::Her(h) => {
                let g = goal_reward.ok_or(HerError::Length {
                    field: "goal task",
                    got: 0,
                    expected: 1,
                })?;
                let reward = |achieved: &[f32], desired: &[f32]| {
                    let a: Vec<f64> = achieved.iter().map(|&x| x as f64).collect();
                    let d: Vec<f64> = desired.iter().map(|&x| x as f64).collect();
                    g.compute_reward(&a, &d) as f32
                };
                h.sample_into(batch, &reward, rng)?;
                Ok(())
            }
        }
    }

    /// [`Memory::sample_into`] with part of the batch from the newest transitions (see
    /// [`ReplayBuffer::sample_mixed_into`]); `None` is exactly `sample_into`.
    ///
    /// # Errors
    /// Those of `sample_into`; [`MemoryError::Unsupported`] for a mix with hindsight replay.
    pub fn sample_mixed_into(
        &self,
        batch: &mut Batch,
        goal_reward: Option<&dyn GoalReward>,
        mix: Option<RecentMix>,
        rng: &mut Rng,
    ) -> Result<(), MemoryError> {
        match (mix, self) {
            (None, _) => self.sample_into(batch, goal_reward, rng),
            (Some(mix), Self::Plain(r)) => Ok(r.sample_mixed_into(batch, mix, rng)?),
            (Some(_), Self::Her(_)) => Err(MemoryError::Unsupported("train.recent_mix")),
        }
    }

    /// Calls `f(input, achieved_goal)` for every stored step, oldest first, with the policy
    /// input it was acted on (`concat(obs, desired goal)` for goal tasks) and the goal it had
    /// achieved: what observation normalization learns its statistics from when a run starts
    /// with recorded experience.
    pub fn for_each_seen(&self, mut f: impl FnMut(&[f32], Option<&[f32]>)) {
        match self {
            Self::Plain(r) => {
                for t in (0..r.len()).filter_map(|i| r.get(i)) {
                    f(t.obs, None);
                }
            }
            Self::Her(h) => {
                let snap = h.snapshot();
                let (o, g, _) = h.dims();
                let mut input = vec![0.0f32; o + g];
                for k in 0..snap.rows() {
                    input[..o].copy_from_slice(&snap.obs[k * o..(k + 1) * o]);
                    input[o..].copy_from_slice(&snap.desired_goal[k * g..(k + 1) * g]);
                    f(&input, Some(&snap.achieved_goal[k * g..(k + 1) * g]));
                }
            }
        }
    }

    /// The plain replay buffer, when that is the storage kind.
    pub fn plain(&self) -> Option<&ReplayBuffer> {
        match self {
            Self::Plain(r) => Some(r),
            Self::Her(_) => None,
        }
    }
}
