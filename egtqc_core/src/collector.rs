//! Experience collection from one or several copies of a task.
//!
//! With several environments every copy has its own `MjData`, and the copies step on their own
//! threads while the learner waits: MuJoCo stepping is the only per-step cost that grows with
//! the number of copies. Everything random is drawn on the calling thread in copy order
//! (reset seeds, then actions), and the steps are stored in copy order, so a run does not
//! depend on thread timing; with one environment the order of draws is that of a plain loop
//! (reset, act, step, store).
//!
//! Hindsight relabelling needs each episode's steps contiguous in the buffer, and interleaved
//! copies would break that, so the steps of goal tasks wait in their copy until the episode
//! ends and then go to the buffer together. (The buffer samples complete episodes only, so
//! nothing becomes visible later than it would otherwise.) Plain tasks store each step at once.

use rayon::prelude::*;

use crate::env::{Env, EnvError, EnvSpec, GoalEnv, StepResult, TaskRegistry};
use crate::her::HerError;
use crate::memory::{Memory, MemoryError, StepGoals};
use crate::rng::Rng;

/// What a call to [`Collector::step`] can fail with.
#[derive(Debug, thiserror::Error)]
pub enum CollectError {
    /// An environment refused a step.
    #[error(transparent)]
    Env(#[from] EnvError),
    /// The buffer refused a step (a non-finite observation, say).
    #[error(transparent)]
    Memory(#[from] MemoryError),
}

/// The steps of a goal task's episode in progress, column by column.
#[derive(Default)]
struct PendingEpisode {
    obs: Vec<f32>,
    achieved: Vec<f32>,
    desired: Vec<f32>,
    action: Vec<f32>,
    reward: Vec<f32>,
    next_obs: Vec<f32>,
    next_achieved: Vec<f32>,
    ends: Vec<(bool, bool)>,
}

impl PendingEpisode {
    fn clear(&mut self) {
        for col in [
            &mut self.obs,
            &mut self.achieved,
            &mut self.desired,
            &mut self.action,
            &mut self.reward,
            &mut self.next_obs,
            &mut self.next_achieved,
        ] {
            col.clear();
        }
        self.ends.clear();
    }

    /// Pushes the episode into `memory` step by step, then forgets it.
    ///
    /// # Errors
    /// A step the buffer refuses (an episode longer than its capacity, say); the steps already
    /// pushed are abandoned, so relabelling never sees part of an episode.
    fn flush(
        &mut self,
        memory: &mut Memory,
        obs_dim: usize,
        act_dim: usize,
        goal_dim: usize,
    ) -> Result<(), MemoryError> {
        let result = (0..self.ends.len()).try_for_each(|t| {
            let (o, a, g) = (t * obs_dim, t * act_dim, t * goal_dim);
            let (terminated, truncated) = self.ends[t];
            memory.push(
                &self.obs[o..o + obs_dim],
                &self.action[a..a + act_dim],
                self.reward[t],
                &self.next_obs[o..o + obs_dim],
                terminated,
                truncated,
                Some(StepGoals {
                    achieved: &self.achieved[g..g + goal_dim],
                    desired: &self.desired[g..g + goal_dim],
                    next_achieved: &self.next_achieved[g..g + goal_dim],
                }),
            )
        });
        self.clear();
        if result.is_err() {
            memory.abandon_episode();
        }
        result
    }
}

/// One copy of the task and its episode in progress.
struct Slot {
    env: Box<dyn Env>,
    /// The observation to act on; `None` between episodes.
    obs: Option<Vec<f64>>,
    /// What the policy sees: the observation, then the desired goal for goal tasks.
    input: Vec<f32>,
    /// The action in [−1, 1] (what the buffer stores) and in the task's units.
    unit: Vec<f32>,
    action: Vec<f64>,
    /// Goals of a goal task, as f32: achieved before the step and desired.
    achieved: Vec<f32>,
    desired: Vec<f32>,
    episode_return: f64,
    /// Seed of the reset this round needs, drawn before the resets run.
    reset_seed: Option<u64>,
    outcome: Option<Result<StepResult, EnvError>>,
    pending: PendingEpisode,
}

/// What one copy's policy is shown when it chooses an action.
#[derive(Clone, Copy, Debug)]
pub struct Seen<'a> {
    /// Which copy of the task.
    pub copy: usize,
    /// The raw policy input: the observation, then the desired goal for goal tasks.
    pub input: &'a [f32],
    /// The goal achieved at this observation (goal tasks): what, with the desired goal,
    /// updates the goal statistic of observation normalization.
    pub achieved_goal: Option<&'a [f32]>,
}

/// A uniformly random action in [−1, 1] (the warm-up policy), in the shape
/// [`Collector::step`]'s `choose` takes.
pub fn uniform_action(_seen: Seen<'_>, unit: &mut [f32], rng: &mut Rng) {
    for u in unit {
        *u = rng.uniform_range(-1.0, 1.0) as f32;
    }
}

fn to_f32(v: &[f64], out: &mut Vec<f32>) {
    out.clear();
    out.extend(v.iter().map(|&x| x as f32));
}

/// Several copies of one task stepped in lockstep, feeding one replay buffer.
pub struct Collector {
    slots: Vec<Slot>,
    spec: EnvSpec,
    goal_dim: Option<usize>,
    /// Threads that step the copies; `None` with a single copy.
    pool: Option<rayon::ThreadPool>,
}

impl Collector {
    /// `n` copies of the task `task`, built by `tasks`.
    ///
    /// # Errors
    /// The task cannot be built ([`TaskRegistry::make`]), or `n` is 0 or its threads cannot
    /// start ([`EnvError::State`]).
    pub fn new(tasks: &dyn TaskRegistry, task: &str, n: usize) -> Result<Self, EnvError> {
        if n == 0 {
            return Err(EnvError::State("at least one environment is needed".into()));
        }
        let envs = (0..n)
            .map(|_| tasks.make(task))
            .collect::<Result<Vec<_>, _>>()?;
        let spec = envs[0].spec().clone();
        let goal_dim = envs[0].as_goal_env().map(|g| g.goal_dim());
        let input_dim = spec.obs_dim + goal_dim.unwrap_or(0);
        let pool = if n > 1 {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .thread_name(|i| format!("env-{i}"))
                .build()
                .map_err(|e| EnvError::State(format!("cannot start {n} env threads: {e}")))?;
            Some(pool)
        } else {
            None
        };
        let slots = envs
            .into_iter()
            .map(|env| Slot {
                env,
                obs: None,
                input: vec![0.0; input_dim],
                unit: vec![0.0; spec.act_dim()],
                action: vec![0.0; spec.act_dim()],
                achieved: Vec::new(),
                desired: Vec::new(),
                episode_return: 0.0,
                reset_seed: None,
                outcome: None,
                pending: PendingEpisode::default(),
            })
            .collect();
        Ok(Self {
            slots,
            spec,
            goal_dim,
            pool,
        })
    }

    /// Number of copies.
    pub fn len(&self) -> usize {
        self.slots.len()
    }

    /// Always false: there is at least one copy.
    pub fn is_empty(&self) -> bool {
        self.slots.is_empty()
    }

    /// The task's facts.
    pub fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    /// Goal size of a goal task.
    pub fn goal_dim(&self) -> Option<usize> {
        self.goal_dim
    }

    /// The goal view of the first copy, for relabelled rewards (they do not depend on the state).
    pub fn goal_env(&self) -> Option<&dyn GoalEnv> {
        self.slots[0].env.as_goal_env()
    }

    /// Whether no copy is inside an episode: where a checkpoint holds the whole state.
    pub fn between_episodes(&self) -> bool {
        self.slots.iter().all(|s| s.obs.is_none())
    }

    /// Runs `f` on each of the first `k` copies: on the copies' threads when there are
    /// several and `parallel`, else here.
    fn each(&mut self, k: usize, parallel: bool, f: impl Fn(&mut Slot) + Send + Sync) {
        match &self.pool {
            Some(pool) if parallel => pool.install(|| self.slots[..k].par_iter_mut().for_each(f)),
            _ => self.slots[..k].iter_mut().for_each(f),
        }
    }

    /// Steps the first `k` copies once each and stores their steps in `memory`.
    ///
    /// The copies between episodes get reset seeds from `rng` (in copy order) and are reset;
    /// then, for each copy in order, `choose(i, input, unit, rng)` writes the action in
    /// [−1, 1] for copy `i` from the policy input. Then the copies step, and the steps are
    /// stored in copy order. Resets and steps run on the copies' threads when there are
    /// several. Returns the returns of the episodes that ended.
    ///
    /// # Errors
    /// The first refused step or transition, in copy order; the copies after it are not
    /// stored, and a copy whose step failed starts a new episode next time.
    pub fn step(
        &mut self,
        k: usize,
        rng: &mut Rng,
        mut choose: impl FnMut(Seen<'_>, &mut [f32], &mut Rng),
        memory: &mut Memory,
    ) -> Result<Vec<f64>, CollectError> {
        let k = k.min(self.slots.len());
        let obs_dim = self.spec.obs_dim;
        // Resets (Fetch's settles the gripper for 10 sub-steps) run in parallel too; their
        // seeds are drawn first, in copy order.
        let mut resets = 0;
        for slot in &mut self.slots[..k] {
            if slot.obs.is_none() {
                slot.reset_seed = Some(rng.next_u64());
                resets += 1;
            }
        }
        let reset_one = |slot: &mut Slot| {
            if let Some(seed) = slot.reset_seed.take() {
                slot.obs = Some(slot.env.reset(seed));
                if let Some(g) = slot.env.as_goal_env() {
                    to_f32(g.achieved_goal(), &mut slot.achieved);
                    to_f32(g.desired_goal(), &mut slot.desired);
                }
                slot.episode_return = 0.0;
                slot.pending.clear();
            }
        };
        if resets > 0 {
            self.each(k, resets > 1, reset_one);
        }

        for (i, slot) in self.slots[..k].iter_mut().enumerate() {
            let current = slot.obs.take().expect("reset above");
            for (d, s) in slot.input.iter_mut().zip(&current) {
                *d = *s as f32;
            }
            slot.input[obs_dim..].copy_from_slice(&slot.desired);
            let seen = Seen {
                copy: i,
                input: &slot.input,
                achieved_goal: self.goal_dim.map(|_| &slot.achieved[..]),
            };
            choose(seen, &mut slot.unit, rng);
            self.spec.scale_action(&slot.unit, &mut slot.action);
        }

        self.each(k, true, |slot: &mut Slot| {
            slot.outcome = Some(slot.env.step(&slot.action));
        });

        let dims = (obs_dim, self.spec.act_dim(), self.goal_dim);
        let mut finished = Vec::new();
        for slot in &mut self.slots[..k] {
            let result = slot.outcome.take().expect("stepped above")?;
            finished.extend(slot.record(result, memory, dims)?);
        }
        Ok(finished)
    }
}

impl Slot {
    /// Stores the step just taken (goal tasks: into the pending episode, flushed at its end)
    /// and advances the episode; returns its return if it ended.
    fn record(
        &mut self,
        result: StepResult,
        memory: &mut Memory,
        (obs_dim, act_dim, goal_dim): (usize, usize, Option<usize>),
    ) -> Result<Option<f64>, CollectError> {
        let next: Vec<f32> = result.obs.iter().map(|&x| x as f32).collect();
        let over = result.terminated || result.truncated;
        match (self.env.as_goal_env(), goal_dim) {
            (Some(g), Some(goal_dim)) => {
                let next_achieved: Vec<f32> = g.achieved_goal().iter().map(|&x| x as f32).collect();
                // The buffer would refuse these only at the episode's end; refuse them now.
                let reward = [result.reward as f32];
                for (field, col) in [
                    ("obs", &self.input[..obs_dim]),
                    ("action", &self.unit[..]),
                    ("reward", &reward[..]),
                    ("next_obs", &next[..]),
                    ("next_achieved_goal", &next_achieved[..]),
                ] {
                    if col.iter().any(|x| !x.is_finite()) {
                        return Err(MemoryError::from(HerError::NonFinite { field }).into());
                    }
                }
                let p = &mut self.pending;
                p.obs.extend_from_slice(&self.input[..obs_dim]);
                p.achieved.extend_from_slice(&self.achieved);
                p.desired.extend_from_slice(&self.desired);
                p.action.extend_from_slice(&self.unit);
                p.reward.push(reward[0]);
                p.next_obs.extend_from_slice(&next);
                p.next_achieved.extend_from_slice(&next_achieved);
                p.ends.push((result.terminated, result.truncated));
                self.achieved.copy_from_slice(&next_achieved);
                if over {
                    p.flush(memory, obs_dim, act_dim, goal_dim)?;
                }
            }
            _ => memory.push(
                &self.input[..obs_dim],
                &self.unit,
                result.reward as f32,
                &next,
                result.terminated,
                result.truncated,
                None,
            )?,
        }
        self.episode_return += result.reward;
        if over {
            Ok(Some(self.episode_return))
        } else {
            self.obs = Some(result.obs);
            Ok(None)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::BuiltinTasks;
    use crate::her::HerConfig;

    fn memory_for(c: &Collector, capacity: usize) -> Memory {
        Memory::new(
            capacity,
            c.spec().obs_dim,
            c.spec().act_dim(),
            c.goal_dim(),
            HerConfig::default(),
        )
    }

    /// Runs `rounds` rounds of `n` pendulum copies from seed 3; the buffer's rows.
    fn pendulum_rows(n: usize, rounds: usize) -> (Vec<f64>, Vec<f32>) {
        let mut c = Collector::new(&BuiltinTasks, "pendulum", n).unwrap();
        let mut memory = memory_for(&c, 10_000);
        let mut rng = Rng::seed_from_u64(3);
        let mut returns = Vec::new();
        for _ in 0..rounds {
            returns.extend(c.step(n, &mut rng, uniform_action, &mut memory).unwrap());
        }
        let (columns, _) = memory.plain().unwrap().columns();
        (returns, columns.concat())
    }

    #[test]
    fn copies_step_in_lockstep_and_store_every_step() {
        // Pendulum episodes are 200 steps: after 250 rounds three episodes have ended.
        let (returns, rows) = pendulum_rows(3, 250);
        assert_eq!(returns.len(), 3);
        // obs (3) + action (1) + reward (1) + next_obs (3) + terminated (1) per step.
        assert_eq!(rows.len(), 750 * 9, "all 750 steps stored");
        assert!(returns.iter().all(|r| r.is_finite() && *r < 0.0));
        // The copies were reset with different seeds, so their episodes differ.
        assert_ne!(returns[0], returns[1]);
    }

    #[test]
    fn parallel_collection_does_not_depend_on_thread_timing() {
        assert_eq!(pendulum_rows(4, 120), pendulum_rows(4, 120));
    }

    #[test]
    fn zero_copies_are_refused() {
        assert!(matches!(
            Collector::new(&BuiltinTasks, "pendulum", 0),
            Err(EnvError::State(_))
        ));
    }
}
