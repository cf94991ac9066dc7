//! [`ActionRepeat`]: a task whose every step applies the policy's action for `k` steps of the
//! task (`train.action_repeat`), as the DeepMind Control baselines do.
//!
//! The SAC and BRO results on DMC that hopper-stand is compared with (≥ 800 by 300–400k
//! steps) act with action repeat 2: the policy decides half as often, each decision's effect
//! is larger and easier to credit, and the effective horizon halves. This wrapper gives the
//! same task to the learner, so a run can be compared with them like for like.
//!
//! One step of the wrapper steps the task `k` times with the same action and returns the
//! last observation and the sum of the `k` rewards, so the return of an episode is the
//! task's own (every task reward counted once) and evaluations with and without action
//! repeat are on one scale. It stops early when the task's episode ends (terminated or
//! truncated) and reports that end. The task's time limit of `T` steps becomes `⌈T / k⌉`
//! steps of the wrapper, and its control period `k` times the task's.
//!
//! Goal tasks are refused ([`ActionRepeat::wrap`]): hindsight relabelling recomputes a
//! step's reward from the achieved goal after it ([`GoalEnv::compute_reward`]), one task
//! step's reward, which a sum of `k` rewards would not match.

use super::{Env, EnvError, EnvSpec, GoalEnv, SimState, StepResult};

/// A task stepped `repeat` times per action (see the module docs).
pub struct ActionRepeat {
    inner: Box<dyn Env>,
    spec: EnvSpec,
    repeat: usize,
}

impl ActionRepeat {
    /// `inner` stepped `repeat` times per action; `repeat` must be at least 1 (1 changes
    /// nothing but the type; callers skip the wrapper then).
    ///
    /// # Panics
    /// If `repeat` is 0 (run-file validation refuses it first).
    pub fn new(inner: Box<dyn Env>, repeat: usize) -> Self {
        assert!(repeat >= 1, "action repeat must be at least 1");
        let mut spec = inner.spec().clone();
        spec.max_episode_steps = spec.max_episode_steps.div_ceil(repeat);
        Self {
            inner,
            spec,
            repeat,
        }
    }

    /// `inner` wrapped when `repeat > 1`, `inner` itself for 1 (so a run without the key
    /// steps exactly the task it always did).
    ///
    /// # Errors
    /// [`EnvError::Unwrappable`] for a goal task with `repeat > 1` (see the module docs) or
    /// for `repeat = 0`.
    pub fn wrap(inner: Box<dyn Env>, repeat: usize) -> Result<Box<dyn Env>, EnvError> {
        let refuse = |reason: &str| EnvError::Unwrappable {
            task: inner.spec().name.clone(),
            key: format!("train.action_repeat = {repeat}"),
            reason: reason.into(),
        };
        match repeat {
            0 => Err(refuse("an action is applied at least once")),
            1 => Ok(inner),
            _ if inner.as_goal_env().is_some() => Err(refuse(
                "a goal task's reward is recomputed by hindsight relabelling from the goal \
                 achieved after one task step, which a sum of repeated steps' rewards would not \
                 match",
            )),
            _ => Ok(Box::new(Self::new(inner, repeat))),
        }
    }

    /// The wrapped task.
    pub fn inner(&self) -> &dyn Env {
        self.inner.as_ref()
    }

    /// Task steps per action.
    pub fn repeat(&self) -> usize {
        self.repeat
    }
}

impl Env for ActionRepeat {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: u64) -> Vec<f64> {
        self.inner.reset(seed)
    }

    /// Steps the task up to `repeat` times with `action`, summing the rewards in order and
    /// stopping at the end of its episode. The first task step checks the action, so a
    /// refused action leaves the state unchanged, as the task does; the later ones take
    /// the same action in an episode that has not ended, which a task does not refuse.
    fn step(&mut self, action: &[f64]) -> Result<StepResult, EnvError> {
        let mut result = self.inner.step(action)?;
        for _ in 1..self.repeat {
            if result.terminated || result.truncated {
                break;
            }
            let next = self.inner.step(action)?;
            result = StepResult {
                reward: result.reward + next.reward,
                ..next
            };
        }
        Ok(result)
    }

    /// The task's own goal view (never reached: [`ActionRepeat::wrap`] refuses goal tasks).
    fn as_goal_env(&self) -> Option<&dyn GoalEnv> {
        self.inner.as_goal_env()
    }

    /// `repeat` task periods: one action per this many seconds.
    fn control_timestep(&self) -> f64 {
        self.repeat as f64 * self.inner.control_timestep()
    }

    forward_readouts!(inner);

    fn restore(&mut self, state: &SimState) -> Result<Vec<f64>, EnvError> {
        self.inner.restore(state)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::pendulum::Pendulum;
    use crate::env::JointReadout;

    fn pendulum(repeat: usize) -> ActionRepeat {
        ActionRepeat::new(Box::new(Pendulum::new()), repeat)
    }

    fn bits(v: &[f64]) -> Vec<u64> {
        v.iter().map(|x| x.to_bits()).collect()
    }

    #[test]
    fn a_step_is_k_task_steps_with_their_rewards_summed() {
        let mut plain = Pendulum::new();
        let mut wrapped = pendulum(2);
        assert_eq!(wrapped.spec().obs_dim, 3);
        assert_eq!(wrapped.spec().max_episode_steps, 100);
        assert_eq!(wrapped.control_timestep(), 2.0 * plain.control_timestep());
        assert_eq!(bits(&wrapped.reset(3)), bits(&plain.reset(3)));
        for n in 1..=100usize {
            let a = [(n as f64 * 0.61).cos() * 2.0];
            let first = plain.step(&a).unwrap();
            let second = plain.step(&a).unwrap();
            let got = wrapped.step(&a).unwrap();
            assert_eq!(bits(&got.obs), bits(&second.obs), "step {n}");
            assert_eq!(
                got.reward.to_bits(),
                (first.reward + second.reward).to_bits()
            );
            assert_eq!((got.terminated, got.truncated), (false, n == 100));
        }
        assert_eq!(wrapped.step(&[0.0]), Err(EnvError::NeedsReset));
    }

    #[test]
    fn the_last_step_stops_at_the_tasks_time_limit() {
        // 200 task steps in steps of 3: 66 full ones, then one of 2 that ends the episode.
        let mut plain = Pendulum::new();
        plain.reset(5);
        let task: Vec<StepResult> = (0..200).map(|_| plain.step(&[0.75]).unwrap()).collect();
        let mut wrapped = pendulum(3);
        assert_eq!(wrapped.spec().max_episode_steps, 67);
        wrapped.reset(5);
        let episode: Vec<StepResult> = (0..67).map(|_| wrapped.step(&[0.75]).unwrap()).collect();
        for (n, (got, want)) in episode.iter().zip(task.chunks(3)).enumerate() {
            let reward = want.iter().map(|r| r.reward).reduce(|a, b| a + b).unwrap();
            let last = want.last().unwrap();
            assert_eq!(bits(&got.obs), bits(&last.obs), "step {n}");
            assert_eq!(got.reward.to_bits(), reward.to_bits(), "step {n}");
            assert_eq!(got.truncated, n == 66, "step {n}");
        }
        assert_eq!(task.chunks(3).last().unwrap().len(), 2);
        assert_eq!(wrapped.step(&[0.75]), Err(EnvError::NeedsReset));
    }

    /// A task that terminates after `end` steps: observation the step count, reward 1.
    struct Countdown {
        spec: EnvSpec,
        steps: usize,
        end: usize,
    }

    impl Env for Countdown {
        fn spec(&self) -> &EnvSpec {
            &self.spec
        }
        fn reset(&mut self, _seed: u64) -> Vec<f64> {
            self.steps = 0;
            vec![0.0]
        }
        fn step(&mut self, action: &[f64]) -> Result<StepResult, EnvError> {
            self.spec.check_action(action)?;
            if self.steps >= self.end {
                return Err(EnvError::NeedsReset);
            }
            self.steps += 1;
            Ok(StepResult {
                obs: vec![self.steps as f64],
                reward: 1.0,
                terminated: self.steps == self.end,
                truncated: false,
            })
        }
        fn control_timestep(&self) -> f64 {
            0.01
        }
        fn joint_states(&self) -> JointReadout {
            JointReadout::default()
        }
    }

    #[test]
    fn a_terminal_state_ends_the_step_early_and_refused_actions_change_nothing() {
        let spec = EnvSpec {
            name: "countdown".into(),
            obs_dim: 1,
            action_low: vec![-1.0],
            action_high: vec![1.0],
            max_episode_steps: 100,
        };
        let task = Countdown {
            spec,
            steps: 0,
            end: 5,
        };
        let mut wrapped = ActionRepeat::new(Box::new(task), 4);
        assert_eq!(wrapped.spec().max_episode_steps, 25);
        wrapped.reset(0);
        assert!(wrapped.step(&[f64::NAN]).is_err());
        assert!(wrapped.step(&[0.0, 0.0]).is_err());
        let first = wrapped.step(&[0.0]).unwrap();
        assert_eq!(
            (first.obs, first.reward, first.terminated),
            (vec![4.0], 4.0, false)
        );
        // One task step is left: the wrapper takes it and reports the terminal state.
        let last = wrapped.step(&[0.0]).unwrap();
        assert_eq!(
            (last.obs, last.reward, last.terminated),
            (vec![5.0], 1.0, true)
        );
        assert_eq!(wrapped.step(&[0.0]), Err(EnvError::NeedsReset));
        assert_eq!(wrapped.reset(1), vec![0.0]);
        assert_eq!(wrapped.step(&[0.0]).unwrap().obs, vec![4.0]);
    }

    #[test]
    fn one_is_the_task_itself_and_zero_is_refused() {
        let env = ActionRepeat::wrap(Box::new(Pendulum::new()), 1).unwrap();
        assert_eq!(env.spec().max_episode_steps, 200);
        assert_eq!(env.control_timestep(), Pendulum::new().control_timestep());
        let err = ActionRepeat::wrap(Box::new(Pendulum::new()), 0)
            .err()
            .unwrap();
        assert!(err.to_string().contains("train.action_repeat = 0"), "{err}");
        let iface = super::super::TaskInterface::of(&pendulum(4));
        assert_eq!((iface.obs_dim, iface.max_episode_steps), (3, 50));
        assert_eq!(
            iface.control_timestep,
            4.0 * Pendulum::new().control_timestep()
        );
    }
}
