//! The robot's observations, checked at the robot's sizes, as the steps of a policy trained
//! with `train.time_feature` or `train.action_repeat` ([`egtqc_robot::policy_steps`], which
//! says how: holds inside a repeated action, blocks summed, the time left appended).
//!
//! The check comes first because the robot's observation is not the policy's: it is one
//! shorter with the time feature, and its episodes k times longer
//! ([`TrainConfig::robot_interface`]), so a robot observation of the policy's size is the
//! wrong one and is rejected here, before anything is appended.
//!
//! `get_action` needs none of it: a request is one policy input, so a caller of a policy
//! trained with the time feature appends the time left itself.

use egtqc_core::env::TaskInterface;
use egtqc_core::run_config::{NotServable, TrainConfig};
use egtqc_msgs::Observation;
use egtqc_robot::policy_steps::{PolicySteps, RobotStep};

use crate::transitions::{ObservationError, TransitionBuilder};

/// The stream of robot observations, checked, turned into the policy's.
pub struct PolicyStream {
    /// Checks robot observations against the robot's interface (before anything is added).
    robot: TransitionBuilder,
    steps: PolicySteps,
}

impl PolicyStream {
    /// The stream for a checkpoint trained with `train` on `policy` (its task interface);
    /// `None` when neither key is set: the node then uses the robot's stream as it is, as
    /// it always did.
    ///
    /// # Errors
    /// [`NotServable`] for a combination the node cannot serve.
    pub fn for_run(
        policy: &TaskInterface,
        train: &TrainConfig,
    ) -> Result<Option<Self>, NotServable> {
        let Some(steps) = PolicySteps::for_run(train, policy.max_episode_steps)? else {
            return Ok(None);
        };
        let robot = train.robot_interface(policy);
        Ok(Some(Self {
            robot: TransitionBuilder::new(robot.spec(), robot.goal_dim().unwrap_or(0)),
            steps,
        }))
    }

    /// Forgets the block in progress (the node paused, or the stream was cut): the next
    /// observation is a policy step.
    pub fn forget(&mut self) {
        self.steps.forget();
    }

    /// Feeds the next robot observation.
    ///
    /// # Errors
    /// It does not fit the robot's interface (lengths, non-finite values); the block in
    /// progress is then forgotten.
    pub fn observe(&mut self, msg: &Observation) -> Result<RobotStep, ObservationError> {
        if let Err(e) = self.robot.check(msg) {
            self.steps.forget();
            return Err(e);
        }
        Ok(self.steps.observe(msg))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A plain task of 2 observations, 1 action, 3 policy steps per episode.
    fn policy_interface(time_feature: bool, repeat: usize) -> (TaskInterface, TrainConfig) {
        let run = format!(
            "[train]\ntask = \"pendulum\"\nsteps = 10\ntime_feature = {time_feature}\n\
             action_repeat = {repeat}\n"
        );
        let train = egtqc_core::run_config::RunConfig::parse(&run, "t.toml")
            .unwrap()
            .train;
        let interface = TaskInterface {
            name: "pendulum".into(),
            obs_dim: 2 + usize::from(time_feature),
            action_low: vec![-2.0],
            action_high: vec![2.0],
            max_episode_steps: 3,
            control_timestep: 0.05 * repeat as f64,
            goal: None,
        };
        (interface, train)
    }

    #[test]
    fn neither_key_leaves_the_robot_stream_alone() {
        let (interface, train) = policy_interface(false, 1);
        assert!(PolicyStream::for_run(&interface, &train).unwrap().is_none());
        assert_eq!(train.robot_interface(&interface), interface);
    }

    #[test]
    fn the_robot_interface_is_the_trained_task_unwrapped() {
        let (interface, train) = policy_interface(true, 2);
        let robot = train.robot_interface(&interface);
        assert_eq!((robot.obs_dim, robot.max_episode_steps), (2, 6));
        assert!((robot.control_timestep - 0.05).abs() < 1e-15);
    }

    /// Robot observations are checked against the robot's sizes, not the policy's; a good
    /// one after a bad one starts a block afresh.
    #[test]
    fn robot_observations_are_checked_at_the_robot_size() {
        let (interface, train) = policy_interface(true, 2);
        let mut s = PolicyStream::for_run(&interface, &train).unwrap().unwrap();
        let msg = Observation {
            observation: vec![0.5, -0.5],
            ..Observation::default()
        };
        let mut long = msg.clone();
        long.observation.push(1.0);
        let err = s.observe(&long).unwrap_err();
        assert_eq!(
            err,
            ObservationError::Length {
                field: "observation",
                got: 3,
                expected: 2
            }
        );
        let RobotStep::Policy { msg: out, .. } = s.observe(&msg).unwrap() else {
            panic!("an episode's first observation is a policy step");
        };
        assert_eq!(out.observation, [0.5, -0.5, 1.0]);
    }
}
