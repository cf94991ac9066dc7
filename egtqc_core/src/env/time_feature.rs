//! [`TimeFeature`]: a task whose observation ends with the time left in the episode
//! (`train.time_feature`), as sb3-contrib's `TimeFeatureWrapper` gives it.
//!
//! An episode cut by a time limit is not Markov in the task's observation alone: the same
//! state is worth less one step before the limit than at the start, and a critic that cannot
//! see the difference averages the two (Pardo et al., "Time Limits in Reinforcement
//! Learning", 2018). The RL Zoo's TQC + HER agents for Fetch, which published Fetch results
//! are compared with, train with sb3-contrib's wrapper; this is the same feature, so a run can
//! be compared with them like for like.
//!
//! The feature is `1 − t / max_episode_steps`, `t` the steps taken in the episode: 1 after
//! [`Env::reset`], decreasing by `1 / max_episode_steps` per step, 0 at the time limit. It is
//! the observation's last component (after an action history when both are on), as sb3
//! appends it last; for goal tasks it ends the observation, before the desired goal the
//! policy input appends, and the goals themselves are the task's (sb3 adds it to the
//! `observation` entry of a goal task's dict, not to its goals).
//!
//! The step count is not part of the simulator state: [`Env::restore`] starts an episode (as
//! [`Env::reset`] does), so the feature is 1 again, and [`Env::snapshot`] is the task's.

use super::{Env, EnvError, EnvSpec, GoalEnv, SimState, StepResult};

/// A task whose observation is the task's followed by the time left (see the module docs).
pub struct TimeFeature {
    inner: Box<dyn Env>,
    spec: EnvSpec,
    /// Steps taken in the episode (refused actions not counted).
    steps: usize,
}

impl TimeFeature {
    /// `inner` with the time feature appended to every observation.
    pub fn new(inner: Box<dyn Env>) -> Self {
        let mut spec = inner.spec().clone();
        spec.obs_dim += 1;
        Self {
            inner,
            spec,
            steps: 0,
        }
    }

    /// `inner` wrapped when `on`, `inner` itself otherwise (so a run without the key steps
    /// exactly the task it always did).
    pub fn wrap(inner: Box<dyn Env>, on: bool) -> Box<dyn Env> {
        if on {
            Box::new(Self::new(inner))
        } else {
            inner
        }
    }

    /// The wrapped task.
    pub fn inner(&self) -> &dyn Env {
        self.inner.as_ref()
    }

    /// The feature after `steps` steps of an episode of at most `max_episode_steps`: 1 at the
    /// start, 0 at the limit (a task without a limit, `max_episode_steps = 0`, reads 1).
    pub fn feature(steps: usize, max_episode_steps: usize) -> f64 {
        if max_episode_steps == 0 {
            return 1.0;
        }
        1.0 - steps as f64 / max_episode_steps as f64
    }

    /// `obs` followed by the feature of the current step.
    fn extend(&self, mut obs: Vec<f64>) -> Vec<f64> {
        obs.push(Self::feature(self.steps, self.spec.max_episode_steps));
        obs
    }
}

impl Env for TimeFeature {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: u64) -> Vec<f64> {
        self.steps = 0;
        let obs = self.inner.reset(seed);
        self.extend(obs)
    }

    /// Steps the task; the step counts only once the task has taken it (a refused action
    /// leaves the state, the count included, unchanged).
    fn step(&mut self, action: &[f64]) -> Result<StepResult, EnvError> {
        let mut result = self.inner.step(action)?;
        self.steps += 1;
        result.obs = self.extend(std::mem::take(&mut result.obs));
        Ok(result)
    }

    /// The task's own goal view: goals, rewards and success do not depend on the time.
    /// (Its [`Env`] half is the unwrapped task; callers read only goals through it.)
    fn as_goal_env(&self) -> Option<&dyn GoalEnv> {
        self.inner.as_goal_env()
    }

    fn control_timestep(&self) -> f64 {
        self.inner.control_timestep()
    }

    forward_readouts!(inner);

    /// Starts an episode from `state`: the feature is 1, as after a reset.
    fn restore(&mut self, state: &SimState) -> Result<Vec<f64>, EnvError> {
        let obs = self.inner.restore(state)?;
        self.steps = 0;
        Ok(self.extend(obs))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::pendulum::Pendulum;

    fn pendulum() -> TimeFeature {
        TimeFeature::new(Box::new(Pendulum::new()))
    }

    #[test]
    fn the_observation_is_the_tasks_then_the_time_left() {
        let mut plain = Pendulum::new();
        let mut wrapped = pendulum();
        assert_eq!(wrapped.spec().obs_dim, 3 + 1);
        assert_eq!(wrapped.spec().max_episode_steps, 200);
        assert_eq!(wrapped.spec().action_low, plain.spec().action_low);
        assert_eq!(wrapped.reset(7), [plain.reset(7), vec![1.0]].concat());
        for k in 1..=200usize {
            let a = [(k as f64 * 0.37).sin() * 2.0];
            let want = plain.step(&a).unwrap();
            let got = wrapped.step(&a).unwrap();
            let feature = 1.0 - k as f64 / 200.0;
            assert_eq!(got.obs, [want.obs, vec![feature]].concat(), "step {k}");
            assert_eq!(got.reward.to_bits(), want.reward.to_bits());
            assert_eq!(
                (got.terminated, got.truncated),
                (want.terminated, want.truncated)
            );
        }
        // At the time limit the feature is 0 exactly, and the episode is over.
        assert_eq!(TimeFeature::feature(200, 200), 0.0);
        assert_eq!(TimeFeature::feature(0, 0), 1.0);
        assert_eq!(wrapped.step(&[0.0]), Err(EnvError::NeedsReset));
    }

    #[test]
    fn reset_and_restore_start_at_one_and_refused_actions_are_not_counted() {
        let mut wrapped = pendulum();
        wrapped.reset(1);
        wrapped.step(&[1.0]).unwrap();
        assert!(wrapped.step(&[f64::NAN]).is_err());
        assert!(wrapped.step(&[1.0, 2.0]).is_err());
        let obs = wrapped.step(&[-1.0]).unwrap().obs;
        assert_eq!(obs[3], 1.0 - 2.0 / 200.0);
        assert_eq!(wrapped.reset(2)[3], 1.0);
        wrapped.step(&[0.5]).unwrap();
        let state = wrapped.snapshot().unwrap();
        let restored = wrapped.restore(&state).unwrap();
        assert_eq!(restored.len(), 4);
        assert_eq!(restored[3], 1.0);
        let mut plain = Pendulum::new();
        assert_eq!(&restored[..3], plain.restore(&state).unwrap().as_slice());
        assert_eq!(wrapped.step(&[0.5]).unwrap().obs[3], 1.0 - 1.0 / 200.0);
    }

    #[test]
    fn off_is_the_task_itself_and_plain_tasks_have_no_goal_view() {
        let env = TimeFeature::wrap(Box::new(Pendulum::new()), false);
        assert_eq!(env.spec().obs_dim, 3);
        assert!(pendulum().as_goal_env().is_none());
        let iface = super::super::TaskInterface::of(&pendulum());
        assert_eq!(iface.obs_dim, 4);
        assert_eq!(iface.control_timestep, Pendulum::new().control_timestep());
    }
}
