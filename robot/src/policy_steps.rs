//! From the robot's control steps to the policy's: what `train.time_feature` and
//! `train.action_repeat` put between the task a checkpoint was trained on and the robot that
//! was (or is being) commanded.
//!
//! In training those keys wrap the task (`egtqc_core::env::time_feature`,
//! `egtqc_core::env::action_repeat`), so the checkpoint's task interface is the wrapped
//! one: an observation one longer (the time left), episodes of ⌈T/k⌉ policy steps of k
//! control periods each. The robot (sim_bridge, or a robot file) knows nothing of them: it
//! shows every control period's observation, with its own step counter, and takes a command
//! for each, and a recording of it holds those. [`PolicySteps`] is the wrapper again, on the
//! message stream, so everything after it (transitions, scores, the policy's inputs) sees
//! what the trainer saw. The policy node runs it live (it decides, or holds, at each robot
//! step); `bag eval --policy` and `train --from-bag` run it over recorded episodes.
//!
//! - **action repeat k**: the policy decides at an episode's first observation and then every
//!   k robot steps; in between the same action is commanded again ([`RobotStep::Hold`]). The
//!   observation that closes a block of k (or the episode, earlier) is one policy step: its
//!   reward is the block's rewards summed in order (as the wrapper sums them), its step
//!   number the policy's (⌈s / k⌉ of robot step s), its applied action the one the robot
//!   applied throughout. A block the robot broke — a step missing, another applied action in
//!   it (a watchdog's zeros, a bridge that held an older command, a human's take-over) — is
//!   not one action's k steps: its policy step is marked `broken`, and no transition may end
//!   there.
//! - **time feature**: each policy step's observation gets `1 − p / ⌈T/k⌉` appended, `p` its
//!   policy step number, as `egtqc_core::env::time_feature::TimeFeature` computes it (after
//!   an action history, which a robot file's last term already holds).
//!
//! The robot's own interface (`TrainConfig::robot_interface`) is the checkpoint's
//! unwrapped: what the robot's observations are checked against before they come here.
//! Nothing here checks sizes or values: callers do, at the robot's sizes, with their own
//! errors.

use egtqc_core::env::time_feature::TimeFeature;
use egtqc_core::run_config::{NotServable, TrainConfig};
use egtqc_msgs::Observation;

/// What one robot observation is for the policy.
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
#[derive(Clone, Debug)]
pub struct PolicySteps {
    time_feature: bool,
    repeat: u32,
    /// The policy's episode length ⌈T/k⌉ (the time feature's denominator).
    policy_steps: usize,
    block: Option<Block>,
}

impl PolicySteps {
    /// The stream for a checkpoint trained with `train`, whose episodes are
    /// `policy_episode_steps` policy steps long (its task interface's `max_episode_steps`,
    /// ⌈T/k⌉); `None` when neither key is set: the robot's stream is then the policy's as
    /// it is.
    ///
    /// # Errors
    /// [`NotServable`] for a combination no robot can be served (or recorded) with.
    pub fn for_run(
        train: &TrainConfig,
        policy_episode_steps: usize,
    ) -> Result<Option<Self>, NotServable> {
        train.servable()?;
        let repeat = train.action_repeat.max(1);
        if repeat == 1 && !train.time_feature {
            return Ok(None);
        }
        Ok(Some(Self {
            time_feature: train.time_feature,
            repeat: u32::try_from(repeat).unwrap_or(u32::MAX),
            policy_steps: policy_episode_steps,
            block: None,
        }))
    }

    /// Forgets the block in progress (the node paused, or the stream was cut): the next
    /// observation is a policy step.
    pub fn forget(&mut self) {
        self.block = None;
    }

    /// Feeds the next robot observation, checked at the robot's sizes by the caller.
    pub fn observe(&mut self, msg: &Observation) -> RobotStep {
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

    /// The run of a plain task with these wrappers.
    fn train(time_feature: bool, repeat: usize) -> TrainConfig {
        let run = format!(
            "[train]\ntask = \"pendulum\"\nsteps = 10\ntime_feature = {time_feature}\n\
             action_repeat = {repeat}\n"
        );
        egtqc_core::run_config::RunConfig::parse(&run, "t.toml")
            .unwrap()
            .train
    }

    /// Episodes of 3 policy steps.
    fn steps(time_feature: bool, repeat: usize) -> PolicySteps {
        PolicySteps::for_run(&train(time_feature, repeat), 3)
            .unwrap()
            .unwrap()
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
        assert!(PolicySteps::for_run(&train(false, 1), 3).unwrap().is_none());
    }

    /// The time feature of each step is the wrapper's, appended last.
    #[test]
    fn the_time_feature_counts_down_the_policy_steps() {
        let mut s = steps(true, 1);
        for step in 0..=3 {
            let (msg, broken) = policy(s.observe(&robot(step, 0.5)));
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
        let (first, _) = policy(s.observe(&robot(0, 0.0)));
        assert_eq!((first.step, first.observation[2]), (0, 1.0));
        for (held, closing, p) in [(1, 2, 1u32), (3, 4, 2), (5, 6, 3)] {
            assert_eq!(s.observe(&robot(held, 0.5)), RobotStep::Hold);
            let mut last = robot(closing, 0.5);
            last.truncated = closing == 6;
            let (msg, broken) = policy(s.observe(&last));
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
        policy(s.observe(&robot(0, 0.0)));
        assert_eq!(s.observe(&robot(1, 0.5)), RobotStep::Hold);
        let mut end = robot(2, 0.5);
        end.terminated = true;
        let (msg, broken) = policy(s.observe(&end));
        assert_eq!(
            (msg.step, msg.reward, msg.terminated, broken),
            (1, 3.0, true, false)
        );
        // The next episode starts afresh.
        let next = Observation {
            episode: 1,
            ..robot(0, 0.0)
        };
        assert_eq!(policy(s.observe(&next)).0.step, 0);
    }

    /// A step missing, or another action applied, inside a block: its policy step is broken,
    /// and the blocks go on from there.
    #[test]
    fn a_block_the_robot_broke_is_marked() {
        let mut s = steps(false, 2);
        policy(s.observe(&robot(0, 0.0)));
        assert_eq!(s.observe(&robot(1, 0.5)), RobotStep::Hold);
        // Step 2 lost: 3 decides at once, broken; its block closes at 5.
        let (msg, broken) = policy(s.observe(&robot(3, 0.5)));
        assert!(broken);
        assert_eq!(msg.step, 2);
        assert_eq!(s.observe(&robot(4, 0.5)), RobotStep::Hold);
        let (msg, broken) = policy(s.observe(&robot(5, 0.5)));
        assert_eq!((msg.step, msg.reward, broken), (3, 9.0, false));
        // Zeros (a watchdog) applied inside the next block.
        assert_eq!(s.observe(&robot(6, 0.5)), RobotStep::Hold);
        let (_, broken) = policy(s.observe(&robot(7, 0.0)));
        assert!(broken, "two applied actions in one block");
        // After forget (a pause), the next observation decides.
        s.forget();
        assert!(policy(s.observe(&robot(8, 0.5))).1);
    }

    #[test]
    fn an_action_history_over_repeated_actions_is_refused() {
        let mut train = train(false, 2);
        train.action_history = 1;
        let err = PolicySteps::for_run(&train, 3).err().unwrap();
        assert_eq!(
            err,
            NotServable::HistoryOverRepeat {
                history: 1,
                repeat: 2
            }
        );
    }
}
