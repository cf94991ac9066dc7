//! [`ActionHistory`]: a task whose observation ends with the last `K` actions it received
//! (`train.action_history`).
//!
//! A robot whose commands take effect late (`train.dynamics = "action_delay=2"`, a real arm
//! behind a network) is not Markov in its sensors alone: the commands still in flight decide
//! what happens next. Appending them makes it Markov again. The layout is the robot file's
//! `action_history` term (`egtqc_robot`), so a policy trained through this wrapper is served
//! by a robot file whose last observation term is `{type: action_history, length: K}`: the
//! actions in task units (what the node sends), newest first, zeros before the episode's first
//! step. For goal tasks the history ends the observation, before the desired goal the policy
//! input appends, and the goals themselves are the task's.
//!
//! The history is not part of the simulator state: [`Env::restore`] starts an episode (as
//! [`Env::reset`] does), so it starts with zeros, and [`Env::snapshot`] is the task's.

use std::collections::VecDeque;

use super::{Env, EnvError, EnvSpec, GoalEnv, SimState, StepResult};

/// A task whose observation is the task's followed by its last `length` actions (see the
/// module docs).
pub struct ActionHistory {
    inner: Box<dyn Env>,
    spec: EnvSpec,
    length: usize,
    /// Newest first; at most `length`, shorter early in an episode (the rest reads as zeros).
    history: VecDeque<Vec<f64>>,
}

impl ActionHistory {
    /// `inner` with its last `length` actions appended to every observation. `length = 0`
    /// is allowed and changes nothing but the type; callers skip the wrapper then.
    pub fn new(inner: Box<dyn Env>, length: usize) -> Self {
        let mut spec = inner.spec().clone();
        spec.obs_dim += length * spec.act_dim();
        Self {
            inner,
            spec,
            length,
            history: VecDeque::with_capacity(length),
        }
    }

    /// `inner` wrapped when `length > 0`, `inner` itself otherwise (so a run without the key
    /// steps exactly the task it always did).
    pub fn wrap(inner: Box<dyn Env>, length: usize) -> Box<dyn Env> {
        if length == 0 {
            inner
        } else {
            Box::new(Self::new(inner, length))
        }
    }

    /// The wrapped task.
    pub fn inner(&self) -> &dyn Env {
        self.inner.as_ref()
    }

    /// `obs` followed by the history, zero-padded to `length` actions.
    fn extend(&self, mut obs: Vec<f64>) -> Vec<f64> {
        let act_dim = self.spec.act_dim();
        obs.reserve(self.length * act_dim);
        for k in 0..self.length {
            match self.history.get(k) {
                Some(a) => obs.extend_from_slice(a),
                None => obs.extend(std::iter::repeat_n(0.0, act_dim)),
            }
        }
        obs
    }
}

impl Env for ActionHistory {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: u64) -> Vec<f64> {
        self.history.clear();
        let obs = self.inner.reset(seed);
        self.extend(obs)
    }

    /// Steps the task; the action joins the history only once the task has taken it (a
    /// refused action leaves the state, history included, unchanged).
    fn step(&mut self, action: &[f64]) -> Result<StepResult, EnvError> {
        let mut result = self.inner.step(action)?;
        self.history.push_front(action.to_vec());
        self.history.truncate(self.length);
        result.obs = self.extend(std::mem::take(&mut result.obs));
        Ok(result)
    }

    /// The task's own goal view: goals, rewards and success do not depend on the history.
    /// (Its [`Env`] half is the unwrapped task; callers read only goals through it.)
    fn as_goal_env(&self) -> Option<&dyn GoalEnv> {
        self.inner.as_goal_env()
    }

    fn control_timestep(&self) -> f64 {
        self.inner.control_timestep()
    }

    forward_readouts!(inner);

    /// Starts an episode from `state`: the history starts with zeros, as after a reset.
    fn restore(&mut self, state: &SimState) -> Result<Vec<f64>, EnvError> {
        let obs = self.inner.restore(state)?;
        self.history.clear();
        Ok(self.extend(obs))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::pendulum::Pendulum;

    fn pendulum(length: usize) -> ActionHistory {
        ActionHistory::new(Box::new(Pendulum::new()), length)
    }

    #[test]
    fn the_observation_is_the_tasks_then_the_actions_newest_first() {
        let mut plain = Pendulum::new();
        let mut wrapped = pendulum(2);
        assert_eq!(wrapped.spec().obs_dim, 3 + 2);
        assert_eq!(wrapped.spec().action_low, plain.spec().action_low);
        let obs = wrapped.reset(7);
        assert_eq!(obs, [plain.reset(7), vec![0.0, 0.0]].concat());
        let mut sent = Vec::new();
        for a in [0.5, -1.25, 2.0, 0.0] {
            sent.insert(0, a);
            let want = plain.step(&[a]).unwrap();
            let got = wrapped.step(&[a]).unwrap();
            let mut history = sent.clone();
            history.resize(2, 0.0);
            assert_eq!(got.obs, [want.obs, history].concat());
            assert_eq!(got.reward.to_bits(), want.reward.to_bits());
            assert_eq!(
                (got.terminated, got.truncated),
                (want.terminated, want.truncated)
            );
        }
    }

    #[test]
    fn reset_and_restore_start_with_zeros_and_refused_actions_are_not_kept() {
        let mut wrapped = pendulum(3);
        wrapped.reset(1);
        wrapped.step(&[1.0]).unwrap();
        assert!(wrapped.step(&[f64::NAN]).is_err());
        let obs = wrapped.step(&[-1.0]).unwrap().obs;
        assert_eq!(&obs[3..], &[-1.0, 1.0, 0.0]);
        assert_eq!(&wrapped.reset(2)[3..], &[0.0; 3]);
        wrapped.step(&[0.5]).unwrap();
        let state = wrapped.snapshot().unwrap();
        let restored = wrapped.restore(&state).unwrap();
        assert_eq!(restored.len(), 6);
        assert_eq!(&restored[3..], &[0.0; 3]);
        let mut plain = Pendulum::new();
        assert_eq!(&restored[..3], plain.restore(&state).unwrap().as_slice());
    }

    #[test]
    fn zero_length_is_the_task_itself_and_plain_tasks_have_no_goal_view() {
        let env = ActionHistory::wrap(Box::new(Pendulum::new()), 0);
        assert_eq!(env.spec().obs_dim, 3);
        assert!(pendulum(2).as_goal_env().is_none());
        let iface = super::super::TaskInterface::of(&pendulum(4));
        assert_eq!(iface.obs_dim, 7);
    }
}
