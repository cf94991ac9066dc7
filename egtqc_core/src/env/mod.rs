//! Tasks: the [`Env`] trait the trainer drives, and the registry of named tasks.

pub mod mujoco;
pub mod pendulum;

use thiserror::Error;

/// Errors of environments.
#[derive(Debug, Error, PartialEq)]
pub enum EnvError {
    /// The action has the wrong number of components.
    #[error("action has {got} components, the task expects {expected}")]
    ActionDimension {
        /// Given.
        got: usize,
        /// Expected.
        expected: usize,
    },
    /// NaN or infinite action.
    #[error("action component {index} is not finite ({value})")]
    NonFiniteAction {
        /// Component.
        index: usize,
        /// Value.
        value: f64,
    },
    /// `step` after the episode ended, without `reset`.
    #[error("the episode has ended; call reset first")]
    NeedsReset,
    /// No task of that name.
    #[error("unknown task {name:?}; known tasks: {known}")]
    UnknownTask {
        /// Requested name.
        name: String,
        /// Comma-separated known names.
        known: String,
    },
}

/// Static facts about a task.
#[derive(Clone, Debug, PartialEq)]
pub struct EnvSpec {
    /// Registry name, e.g. `pendulum`.
    pub name: String,
    /// Flat observation size.
    pub obs_dim: usize,
    /// Lower action bounds (the policy's [−1, 1] maps onto [low, high]).
    pub action_low: Vec<f64>,
    /// Upper action bounds.
    pub action_high: Vec<f64>,
    /// Steps after which an episode is truncated.
    pub max_episode_steps: usize,
}

impl EnvSpec {
    /// Action size.
    pub fn act_dim(&self) -> usize {
        self.action_low.len()
    }

    /// Maps a policy action in [−1, 1] onto the task's bounds (as Gymnasium wrappers and
    /// Stable-Baselines3 do): `low + (a + 1)/2 · (high − low)`.
    pub fn scale_action(&self, unit: &[f32], out: &mut [f64]) {
        for (((o, &u), &lo), &hi) in out
            .iter_mut()
            .zip(unit)
            .zip(&self.action_low)
            .zip(&self.action_high)
        {
            *o = lo + 0.5 * (u as f64 + 1.0) * (hi - lo);
        }
    }

    /// Checks an action's length and finiteness.
    ///
    /// # Errors
    /// [`EnvError::ActionDimension`] or [`EnvError::NonFiniteAction`].
    pub fn check_action(&self, action: &[f64]) -> Result<(), EnvError> {
        if action.len() != self.act_dim() {
            return Err(EnvError::ActionDimension {
                got: action.len(),
                expected: self.act_dim(),
            });
        }
        if let Some((index, &value)) = action.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(EnvError::NonFiniteAction { index, value });
        }
        Ok(())
    }
}

/// The result of one step.
#[derive(Clone, Debug, PartialEq)]
pub struct StepResult {
    /// Observation after the step.
    pub obs: Vec<f64>,
    /// Reward of the step.
    pub reward: f64,
    /// The task reached a terminal state (no bootstrapping past it).
    pub terminated: bool,
    /// The episode was cut by the time limit (bootstrapping continues).
    pub truncated: bool,
}

/// An episodic control task with a continuous, box-bounded action space.
///
/// Episodes end by termination or by truncation at `max_episode_steps`; either way the next
/// call must be `reset`.
pub trait Env: Send {
    /// Facts about the task.
    fn spec(&self) -> &EnvSpec;

    /// Starts an episode from the seeded initial-state distribution; returns the observation.
    fn reset(&mut self, seed: u64) -> Vec<f64>;

    /// Applies an action in the task's own units.
    ///
    /// # Errors
    /// Wrong dimension, non-finite components, or a finished episode; the state is unchanged.
    fn step(&mut self, action: &[f64]) -> Result<StepResult, EnvError>;
}

/// Names of the tasks [`make`] knows.
pub fn task_names() -> &'static [&'static str] {
    &["pendulum"]
}

/// Builds a task by registry name.
///
/// # Errors
/// [`EnvError::UnknownTask`] listing the known names.
pub fn make(name: &str) -> Result<Box<dyn Env>, EnvError> {
    match name {
        "pendulum" | "Pendulum-v1" => Ok(Box::new(pendulum::Pendulum::new())),
        _ => Err(EnvError::UnknownTask {
            name: name.to_string(),
            known: task_names().join(", "),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_tasks_list_the_known_ones() {
        let err = make("dmc:walker-fly").err().unwrap();
        assert!(err.to_string().contains("pendulum"), "{err}");
    }

    #[test]
    fn actions_are_scaled_onto_the_bounds() {
        let spec = EnvSpec {
            name: "t".into(),
            obs_dim: 1,
            action_low: vec![-2.0, 0.0],
            action_high: vec![2.0, 10.0],
            max_episode_steps: 1,
        };
        let mut out = [0.0; 2];
        spec.scale_action(&[1.0, -1.0], &mut out);
        assert_eq!(out, [2.0, 0.0]);
        spec.scale_action(&[0.0, 0.5], &mut out);
        assert_eq!(out, [0.0, 7.5]);
    }
}
