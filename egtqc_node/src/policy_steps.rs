//! From the robot's control steps to the policy's: what `train.time_feature` and
//! `train.action_repeat` put between the task a checkpoint was trained on and the robot the
//! node reads.
//!
//! In training those keys wrap the task ([`egtqc_core::env::time_feature`],
//! [`egtqc_core::env::action_repeat`]), so the checkpoint's task interface is the wrapped
//! one: an observation one longer (the time left), episodes of ⌈T/k⌉ policy steps of k
//! control periods each. The robot (sim_bridge, or a robot file) knows nothing of them: it
//! shows every control period's observation, with its own step counter, and takes a command
//! for each. [`PolicySteps`] is the wrapper again, on the message stream, so everything after
//! it (transitions, scores, the policy) sees what the trainer saw:
//!
//! - **action repeat k**: the policy decides at an episode's first observation and then every
//!   k robot steps; in between the node commands the same action again
//!   ([`RobotStep::Hold`]). The observation that closes a block of k (or the episode, earlier)
//!   is one policy step: its reward is the block's rewards summed in order (as the wrapper sums
//!   them), its step number the policy's (⌈s / k⌉ of robot step s), its applied action the
//!   one the robot applied throughout. A block the robot broke — a step missing, another
//!   applied action in it (a watchdog's zeros, a bridge that held an older command, a human's
//!   take-over, which the node commands at once, inside a block too) — is not one action's k
//!   steps: its policy step is marked `broken`, and the caller learns nothing across it.
//! - **time feature**: each policy step's observation gets `1 − p / ⌈T/k⌉` appended, `p` its
//!   policy step number, as [`egtqc_core::env::time_feature::TimeFeature`] computes it (after
//!   an action history, which a robot file's last term already holds).
//!
//! `get_action` needs none of it: a request is one policy input, so a caller of a policy
//! trained with the time feature appends the time left itself.
//!
//! The robot's own interface ([`TrainConfig::robot_interface`]) is the checkpoint's
//! unwrapped: what a robot file's terms must add up to, its episode length and control
//! period.

use egtqc_core::env::time_feature::TimeFeature;
use egtqc_core::env::TaskInterface;
use egtqc_core::run_config::{NotServable, TrainConfig};
use egtqc_msgs::Observation;

use crate::transitions::{ObservationError, TransitionBuilder};

/// What one robot observation is for the node.
#[derive(Clone, Debug, PartialEq)]
pub enum RobotStep {
    /// A policy step: learn from it and, unless it ends the episode, decide. `broken`: the
    /// block of repeated actions it closes was not one action's k steps, so no transition
    /// may end here.
    Policy {
        /// The observation as the trained policy saw its task's.
        msg: Observation,
        /// See above.
        broken: bool,
    },
    /// Inside a repeated action: command the same action again, learn nothing.
    Hold,
}

/// The block of repeated actions in progress.
#[derive(Clone, Debug)]
struct Block {
    episode: u32,
    /// The robot step of the last observation taken into the block.
    last_step: u32,
    /// The robot step the block began at (its decision).
    start: u32,
    /// Rewards of its steps so far, summed in order.
    reward: f64,
    /// The applied action of its first step (empty until then).
    action: Vec<f64>,
    /// A step was missing or applied another action.
    broken: bool,
}

impl Block {
    /// The block a decision at `msg` begins.
    fn at(msg: &Observation) -> Self {
        Self {
            episode: msg.episode,
            last_step: msg.step,
            start: msg.step,
            reward: 0.0,
            action: Vec::new(),
            broken: false,
        }
    }
}

/// The stream of robot observations turned into the policy's (see the module docs).
pub struct PolicySteps {
    /// Checks robot observations against the robot's interface (before anything is added).
    robot: TransitionBuilder,
    time_feature: bool,
    repeat: u32,
    /// The policy's episode length ⌈T/k⌉ (the time feature's denominator).
    policy_steps: usize,
    block: Option<Block>,
}

impl PolicySteps {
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
        train.servable()?;
        let repeat = train.action_repeat.max(1);
        if repeat == 1 && !train.time_feature {
            return Ok(None);
        }
        let robot = train.robot_interface(policy);
        Ok(Some(Self {
            robot: TransitionBuilder::new(robot.spec(), robot.goal_dim().unwrap_or(0)),
            time_feature: train.time_feature,
            repeat: repeat as u32,
            policy_steps: policy.max_episode_steps,
            block: None,
        }))
    }

    /// Forgets the block in progress (the node paused, or the stream was cut): the next
    /// observation is a policy step.
    pub fn forget(&mut self) {
        self.block = None;
    }

    /// Feeds the next robot observation.
    ///
    /// # Errors
    /// It does not fit the robot's interface (lengths, non-finite values); the block in
    /// progress is then forgotten.
    pub fn observe(&mut self, msg: &Observation) -> Result<RobotStep, ObservationError> {
        if let Err(e) = self.robot.check(msg) {
            self.block = None;
            return Err(e);
        }
        Ok(self.step(msg))
    }

    fn step(&mut self, msg: &Observation) -> RobotStep {
        let ended = msg.terminated || msg.truncated;
        let k = self.repeat;
        let block = match self.block.as_mut() {
            Some(b)
                if msg.step != 0
                    && b.episode == msg.episode
                    && msg.step == b.last_step.wrapping_add(1) =>
            {
                b
            }
            _ => {
                // An episode's first observation, or the first after a break (a step
                // missing, the node started or paused mid-episode): decide at once, as a
                // lockstep robot waits for a command, and begin a block here. After a break
                // no transition may end here: the policy step numbers on both sides could
                // still look consecutive.
                self.block = (!ended).then(|| Block::at(msg));
                let out = Observation {
                    step: msg.step.div_ceil(k),
                    ..msg.clone()
                };
                return self.policy_step(out, msg.step != 0);
            }
        };
        block.last_step = msg.step;
        block.reward += msg.reward;
        if block.action.is_empty() {
            block.action.clone_from(&msg.applied_action);
        } else if block.action != msg.applied_action {
            block.broken = true;
        }
        if msg.step - block.start < k && !ended {
            return RobotStep::Hold;
        }
        let closed = std::mem::replace(block, Block::at(msg));
        if ended {
            self.block = None;
        }
        let out = Observation {
            step: msg.step.div_ceil(k),
            reward: closed.reward,
            applied_action: closed.action,
            ..msg.clone()
        };
        self.policy_step(out, closed.broken)
    }

    fn policy_step(&self, mut msg: Observation, broken: bool) -> RobotStep {
        if self.time_feature {
            let feature = TimeFeature::feature(msg.step as usize, self.policy_steps);
            msg.observation.push(feature);
        }
        RobotStep::Policy { msg, broken }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A plain task of 2 observations, 1 action, 3 policy steps per episode.
    fn policy_interface(time_feature: bool, repeat: usize) -> (TaskInterface, TrainConfig) {
        let run = "[train]\ntask = \"pendulum\"\nsteps = 10\n";
        let mut train = egtqc_core::run_config::RunConfig::parse(run, "t.toml")
            .unwrap()
            .train;
        train.time_feature = time_feature;
        train.action_repeat = repeat;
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

    fn steps(time_feature: bool, repeat: usize) -> PolicySteps {
        let (interface, train) = policy_interface(time_feature, repeat);
        PolicySteps::for_run(&interface, &train).unwrap().unwrap()
    }

    /// Robot step `step` of episode 0: observation `[step, −step]`, reward `step`, applied
    /// action `action` (none at step 0).
    fn robot(step: u32, action: f64) -> Observation {
        let x = f64::from(step);
        Observation {
            observation: vec![x, -x],
            applied_action: if step == 0 { vec![] } else { vec![action] },
            reward: if step == 0 { 0.0 } else { x },
            step,
            ..Observation::default()
        }
    }

    fn policy(step: RobotStep) -> (Observation, bool) {
        match step {
            RobotStep::Policy { msg, broken } => (msg, broken),
            RobotStep::Hold => panic!("a hold where a policy step was due"),
        }
    }

    #[test]
    fn neither_key_leaves_the_robot_stream_alone() {
        let (interface, train) = policy_interface(false, 1);
        assert!(PolicySteps::for_run(&interface, &train).unwrap().is_none());
        assert_eq!(train.robot_interface(&interface), interface);
    }

    #[test]
    fn the_robot_interface_is_the_trained_task_unwrapped() {
        let (interface, train) = policy_interface(true, 2);
        let robot = train.robot_interface(&interface);
        assert_eq!((robot.obs_dim, robot.max_episode_steps), (2, 6));
        assert!((robot.control_timestep - 0.05).abs() < 1e-15);
    }

    /// The time feature of each step is the wrapper's, appended last.
    #[test]
    fn the_time_feature_counts_down_the_policy_steps() {
        let mut s = steps(true, 1);
        for step in 0..=3 {
            let (msg, broken) = policy(s.observe(&robot(step, 0.5)).unwrap());
            let feature = TimeFeature::feature(step as usize, 3);
            assert_eq!(
                msg.observation,
                [f64::from(step), -f64::from(step), feature]
            );
            assert_eq!(
                (msg.step, msg.reward, broken),
                (step, robot(step, 0.5).reward, false)
            );
        }
        assert_eq!(TimeFeature::feature(3, 3), 0.0);
    }

    /// Action repeat 2 over an episode of 6 robot steps: decisions at 0, 2, 4; holds between;
    /// each policy step sums its block's rewards, numbered as the policy's steps, and the
    /// time feature counts those.
    #[test]
    fn repeated_actions_are_held_and_their_steps_summed() {
        let mut s = steps(true, 2);
        let (first, _) = policy(s.observe(&robot(0, 0.0)).unwrap());
        assert_eq!((first.step, first.observation[2]), (0, 1.0));
        for (held, closing, p) in [(1, 2, 1u32), (3, 4, 2), (5, 6, 3)] {
            assert_eq!(s.observe(&robot(held, 0.5)).unwrap(), RobotStep::Hold);
            let mut last = robot(closing, 0.5);
            last.truncated = closing == 6;
            let (msg, broken) = policy(s.observe(&last).unwrap());
            assert!(!broken);
            assert_eq!((msg.step, msg.truncated), (p, closing == 6));
            assert_eq!(msg.reward, f64::from(held) + f64::from(closing));
            assert_eq!(msg.applied_action, [0.5]);
            let feature = TimeFeature::feature(p as usize, 3);
            assert_eq!(
                msg.observation,
                [f64::from(closing), -f64::from(closing), feature]
            );
        }
    }

    /// An episode that ends inside a block ends the policy's step there, with what it summed.
    #[test]
    fn an_episode_ending_inside_a_block_ends_its_policy_step() {
        let mut s = steps(false, 3);
        policy(s.observe(&robot(0, 0.0)).unwrap());
        assert_eq!(s.observe(&robot(1, 0.5)).unwrap(), RobotStep::Hold);
        let mut end = robot(2, 0.5);
        end.terminated = true;
        let (msg, broken) = policy(s.observe(&end).unwrap());
        assert_eq!(
            (msg.step, msg.reward, msg.terminated, broken),
            (1, 3.0, true, false)
        );
        // The next episode starts afresh.
        let next = Observation {
            episode: 1,
            ..robot(0, 0.0)
        };
        assert_eq!(policy(s.observe(&next).unwrap()).0.step, 0);
    }

    /// A step missing, or another action applied, inside a block: its policy step is broken,
    /// and the blocks go on from there.
    #[test]
    fn a_block_the_robot_broke_is_marked() {
        let mut s = steps(false, 2);
        policy(s.observe(&robot(0, 0.0)).unwrap());
        assert_eq!(s.observe(&robot(1, 0.5)).unwrap(), RobotStep::Hold);
        // Step 2 lost: 3 decides at once, broken; its block closes at 5.
        let (msg, broken) = policy(s.observe(&robot(3, 0.5)).unwrap());
        assert!(broken);
        assert_eq!(msg.step, 2);
        assert_eq!(s.observe(&robot(4, 0.5)).unwrap(), RobotStep::Hold);
        let (msg, broken) = policy(s.observe(&robot(5, 0.5)).unwrap());
        assert_eq!((msg.step, msg.reward, broken), (3, 9.0, false));
        // Zeros (a watchdog) applied inside the next block.
        assert_eq!(s.observe(&robot(6, 0.5)).unwrap(), RobotStep::Hold);
        let (_, broken) = policy(s.observe(&robot(7, 0.0)).unwrap());
        assert!(broken, "two applied actions in one block");
        // After forget (a pause), the next observation decides.
        s.forget();
        assert!(policy(s.observe(&robot(8, 0.5)).unwrap()).1);
    }

    /// Robot observations are checked against the robot's sizes, not the policy's.
    #[test]
    fn robot_observations_are_checked_at_the_robot_size() {
        let mut s = steps(true, 1);
        let mut long = robot(0, 0.0);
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
    }

    #[test]
    fn an_action_history_over_repeated_actions_is_refused() {
        let (interface, mut train) = policy_interface(false, 2);
        train.action_history = 1;
        let err = PolicySteps::for_run(&interface, &train).err().unwrap();
        assert_eq!(
            err,
            NotServable::HistoryOverRepeat {
                history: 1,
                repeat: 2
            }
        );
    }
}
