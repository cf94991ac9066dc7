//! One forwarding [`Env`] wrapper for every task wrapper: [`Wrapped`] holds a boxed task and
//! a [`Layer`], forwards every method of [`Env`] to the task, and lets the layer step in on
//! the three that move the episode on (`reset`, `step`, `restore`).
//!
//! Wrappers used to be written out in full (the dynamics shift's signals, the CLI's fault
//! hooks), each forwarding all eight methods by hand to change one or two; a method added to
//! [`Env`] had to be forwarded in each, and one that was forgotten silently fell back to the
//! trait's default (no goal view, no snapshot) instead of the task's. Here it is forwarded
//! once, and a layer writes only what it changes.
//!
//! The methods a layer cannot change are those that read the task through a shared
//! reference: `spec`, `control_timestep`, `joint_states`, `snapshot` and `as_goal_env`. They
//! report the wrapped task exactly, and `as_goal_env` hands out the task's own [`GoalEnv`]
//! view, so no [`GoalEnv`] method needs forwarding: goals, rewards and success stay the
//! task's. (A wrapper that must change what those report implements [`Env`] itself.)

use egtqc_core::env::{
    BaseReadout, Env, EnvError, EnvSpec, GoalEnv, JointReadout, SensorReadout, SimState, StepResult,
};

/// What a [`Wrapped`] task does differently from the task it wraps. Each method gets the
/// wrapped task and does its work through it; the defaults pass straight through.
pub trait Layer: Send {
    /// [`Env::reset`]; the default resets the task.
    fn reset(&mut self, inner: &mut dyn Env, seed: u64) -> Vec<f64> {
        inner.reset(seed)
    }

    /// [`Env::step`]; the default steps the task.
    ///
    /// # Errors
    /// As [`Env::step`].
    fn step(&mut self, inner: &mut dyn Env, action: &[f64]) -> Result<StepResult, EnvError> {
        inner.step(action)
    }

    /// [`Env::restore`]; the default restores the task.
    ///
    /// # Errors
    /// As [`Env::restore`].
    fn restore(&mut self, inner: &mut dyn Env, state: &SimState) -> Result<Vec<f64>, EnvError> {
        inner.restore(state)
    }
}

/// A task seen through a [`Layer`] (see the module docs).
pub struct Wrapped<L> {
    inner: Box<dyn Env>,
    layer: L,
}

impl<L: Layer> Wrapped<L> {
    /// `inner` behind `layer`.
    pub fn around(inner: Box<dyn Env>, layer: L) -> Self {
        Self { inner, layer }
    }

    /// The wrapped task.
    pub fn inner(&self) -> &dyn Env {
        self.inner.as_ref()
    }

    /// The layer.
    pub fn layer(&self) -> &L {
        &self.layer
    }
}

impl<L: Layer> Env for Wrapped<L> {
    fn spec(&self) -> &EnvSpec {
        self.inner.spec()
    }

    fn reset(&mut self, seed: u64) -> Vec<f64> {
        self.layer.reset(self.inner.as_mut(), seed)
    }

    fn step(&mut self, action: &[f64]) -> Result<StepResult, EnvError> {
        self.layer.step(self.inner.as_mut(), action)
    }

    /// The wrapped task's own goal view (see the module docs).
    fn as_goal_env(&self) -> Option<&dyn GoalEnv> {
        self.inner.as_goal_env()
    }

    fn control_timestep(&self) -> f64 {
        self.inner.control_timestep()
    }

    fn joint_states(&self) -> JointReadout {
        self.inner.joint_states()
    }

    fn sensors(&self) -> Vec<SensorReadout> {
        self.inner.sensors()
    }

    fn floating_base(&self) -> Option<BaseReadout> {
        self.inner.floating_base()
    }

    fn snapshot(&self) -> Option<SimState> {
        self.inner.snapshot()
    }

    fn restore(&mut self, state: &SimState) -> Result<Vec<f64>, EnvError> {
        self.layer.restore(self.inner.as_mut(), state)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Counts what passes through and doubles every reward.
    #[derive(Default)]
    struct Doubling {
        resets: usize,
    }

    impl Layer for Doubling {
        fn reset(&mut self, inner: &mut dyn Env, seed: u64) -> Vec<f64> {
            self.resets += 1;
            inner.reset(seed)
        }

        fn step(&mut self, inner: &mut dyn Env, action: &[f64]) -> Result<StepResult, EnvError> {
            let mut r = inner.step(action)?;
            r.reward *= 2.0;
            Ok(r)
        }
    }

    #[test]
    fn everything_not_overridden_is_the_tasks() {
        let mut plain = crate::make("pendulum").unwrap();
        let mut wrapped = Wrapped::around(crate::make("pendulum").unwrap(), Doubling::default());
        assert_eq!(wrapped.spec(), plain.spec());
        assert_eq!(wrapped.control_timestep(), plain.control_timestep());
        assert_eq!(wrapped.reset(3), plain.reset(3));
        assert_eq!(wrapped.layer().resets, 1);
        let (a, b) = (plain.step(&[0.5]).unwrap(), wrapped.step(&[0.5]).unwrap());
        assert_eq!((b.obs, b.reward), (a.obs, 2.0 * a.reward));
        assert_eq!(wrapped.joint_states(), plain.joint_states());
        assert_eq!(wrapped.snapshot(), plain.snapshot());
        let state = plain.snapshot().unwrap();
        assert_eq!(wrapped.restore(&state), plain.restore(&state));
        assert!(wrapped.as_goal_env().is_none());
        assert_eq!(
            wrapped.step(&[0.0; 2]),
            plain.step(&[0.0; 2]),
            "errors pass through"
        );
    }

    #[test]
    fn goal_tasks_keep_their_goal_view() {
        let mut wrapped = Wrapped::around(crate::make("fetch:reach").unwrap(), Doubling::default());
        wrapped.reset(1);
        let goal = wrapped.as_goal_env().expect("the task's goal view");
        assert_eq!(goal.goal_rule(), crate::fetch::GOAL_RULE);
        assert_eq!(goal.desired_goal().len(), crate::fetch::GOAL_DIM);
    }
}
