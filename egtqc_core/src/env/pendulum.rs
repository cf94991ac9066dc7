//! Gymnasium's `Pendulum-v1`: swing a pendulum up and balance it, 200 steps per episode.
//!
//! Dynamics, reward, bounds and the initial-state distribution are Gymnasium's: θ, θ̇ ~ U(±π),
//! U(±1); torque clipped to ±2; θ̇ clipped to ±8 after a semi-implicit Euler step with
//! dt = 0.05, g = 10, m = l = 1; reward −(norm(θ)² + 0.1·θ̇² + 0.001·u²) with the pre-step
//! state; observation (cos θ, sin θ, θ̇).

use std::f64::consts::PI;

use super::{Env, EnvError, EnvSpec, JointReadout, SimState, StepResult};
use crate::rng::Rng;

const MAX_SPEED: f64 = 8.0;
const MAX_TORQUE: f64 = 2.0;
const DT: f64 = 0.05;
const G: f64 = 10.0;
const MASS: f64 = 1.0;
const LENGTH: f64 = 1.0;

/// The pendulum task.
#[derive(Clone, Debug)]
pub struct Pendulum {
    spec: EnvSpec,
    theta: f64,
    theta_dot: f64,
    steps: usize,
    done: bool,
    torque: f64,
}

impl Default for Pendulum {
    fn default() -> Self {
        Self::new()
    }
}

fn angle_normalize(x: f64) -> f64 {
    (x + PI).rem_euclid(2.0 * PI) - PI
}

impl Pendulum {
    /// A pendulum that must be reset before stepping.
    pub fn new() -> Self {
        Self {
            spec: EnvSpec {
                name: "pendulum".into(),
                obs_dim: 3,
                action_low: vec![-MAX_TORQUE],
                action_high: vec![MAX_TORQUE],
                max_episode_steps: 200,
            },
            theta: 0.0,
            theta_dot: 0.0,
            steps: 0,
            done: true,
            torque: 0.0,
        }
    }

    /// Sets the state directly (θ, θ̇), starting a fresh episode.
    pub fn set_state(&mut self, theta: f64, theta_dot: f64) -> Vec<f64> {
        self.theta = theta;
        self.theta_dot = theta_dot;
        self.steps = 0;
        self.done = false;
        self.torque = 0.0;
        self.observation()
    }

    fn observation(&self) -> Vec<f64> {
        vec![self.theta.cos(), self.theta.sin(), self.theta_dot]
    }
}

impl Env for Pendulum {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn control_timestep(&self) -> f64 {
        DT
    }

    fn joint_states(&self) -> JointReadout {
        JointReadout {
            name: vec!["pendulum".into()],
            position: vec![self.theta],
            velocity: vec![self.theta_dot],
            effort: vec![self.torque],
        }
    }

    fn reset(&mut self, seed: u64) -> Vec<f64> {
        let mut rng = Rng::seed_from_u64(seed);
        let theta = rng.uniform_range(-PI, PI);
        let theta_dot = rng.uniform_range(-1.0, 1.0);
        self.set_state(theta, theta_dot)
    }

    fn step(&mut self, action: &[f64]) -> Result<StepResult, EnvError> {
        self.spec.check_action(action)?;
        if self.done {
            return Err(EnvError::NeedsReset);
        }
        let u = action[0].clamp(-MAX_TORQUE, MAX_TORQUE);
        let (th, thdot) = (self.theta, self.theta_dot);
        let cost = angle_normalize(th).powi(2) + 0.1 * thdot * thdot + 0.001 * u * u;
        let new_thdot = (thdot
            + (3.0 * G / (2.0 * LENGTH) * th.sin() + 3.0 / (MASS * LENGTH * LENGTH) * u) * DT)
            .clamp(-MAX_SPEED, MAX_SPEED);
        self.theta = th + new_thdot * DT;
        self.theta_dot = new_thdot;
        self.torque = u;
        self.steps += 1;
        let truncated = self.steps >= self.spec.max_episode_steps;
        self.done = truncated;
        Ok(StepResult {
            obs: self.observation(),
            reward: -cost,
            terminated: false,
            truncated,
        })
    }

    fn snapshot(&self) -> Option<SimState> {
        Some(SimState {
            qpos: vec![self.theta],
            qvel: vec![self.theta_dot],
            ..SimState::default()
        })
    }

    fn restore(&mut self, state: &SimState) -> Result<Vec<f64>, EnvError> {
        state.check(1, 1)?;
        Ok(self.set_state(state.qpos[0], state.qvel[0]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_step_matches_gymnasium_by_hand() {
        // Gymnasium Pendulum-v1 from state (θ, θ̇) = (1.0, 0.5) with u = 1.5:
        // θ̇' = 0.5 + (15·sin 1 + 3·1.5)·0.05, θ' = 1 + θ̇'·0.05.
        let mut env = Pendulum::new();
        env.set_state(1.0, 0.5);
        let step = env.step(&[1.5]).unwrap();
        let thdot: f64 = 0.5 + (15.0 * 1.0f64.sin() + 4.5) * 0.05;
        let th = 1.0 + thdot * 0.05;
        assert!((step.obs[2] - thdot).abs() < 1e-15);
        assert!((step.obs[0] - th.cos()).abs() < 1e-15 && (step.obs[1] - th.sin()).abs() < 1e-15);
        assert!((step.reward + (1.0 + 0.1 * 0.25 + 0.001 * 2.25)).abs() < 1e-15);
    }

    #[test]
    fn torque_and_speed_are_clipped() {
        let mut env = Pendulum::new();
        env.set_state(PI / 2.0, 7.9);
        let step = env.step(&[100.0]).unwrap();
        assert_eq!(step.obs[2], MAX_SPEED);
        assert!((step.reward + ((PI / 2.0).powi(2) + 0.1 * 7.9 * 7.9 + 0.001 * 4.0)).abs() < 1e-12);
    }

    #[test]
    fn episodes_truncate_after_200_steps_and_need_reset() {
        let mut env = Pendulum::new();
        let obs = env.reset(3);
        assert_eq!(obs.len(), 3);
        for i in 0..200 {
            let s = env.step(&[0.0]).unwrap();
            assert!(!s.terminated);
            assert_eq!(s.truncated, i == 199);
        }
        assert_eq!(env.step(&[0.0]), Err(EnvError::NeedsReset));
        assert_eq!(env.reset(3), obs, "same seed, same start");
    }

    #[test]
    fn snapshots_restore_the_same_trajectory() {
        let mut env = Pendulum::new();
        env.reset(9);
        env.step(&[0.3]).unwrap();
        let state = env.snapshot().unwrap();
        let a = env.step(&[-1.0]).unwrap();
        let mut other = Pendulum::new();
        other.restore(&state).unwrap();
        assert_eq!(other.step(&[-1.0]).unwrap(), a);
        let bad = SimState {
            qpos: vec![0.0, 1.0],
            ..state
        };
        assert!(matches!(other.restore(&bad), Err(EnvError::State(_))));
    }

    #[test]
    fn bad_actions_are_errors() {
        let mut env = Pendulum::new();
        env.reset(0);
        assert!(matches!(
            env.step(&[0.0, 1.0]),
            Err(EnvError::ActionDimension {
                got: 2,
                expected: 1
            })
        ));
        assert!(matches!(
            env.step(&[f64::NAN]),
            Err(EnvError::NonFiniteAction { index: 0, .. })
        ));
    }
}
