//! A robot described by a robot file (standard interfaces) as the serving core sees it,
//! without I/O: every message of the robot's pacing topic (its `/joint_states`, which a
//! ros2_control robot publishes once per control cycle) closes one control step, whose input
//! [`RobotInput::observe`] assembles into the same `egtqc_msgs/Observation` that sim_bridge
//! publishes on the custom path. From there on nothing differs: the serving core decides,
//! limits and guards the command, and [`RobotInput::commands`] turns it into the messages of
//! the robot's controllers.
//!
//! Episodes follow the task's time limit: a robot that runs the task resets after
//! `max_episode_steps` commands (sim_bridge does), so the step after the last one opens the
//! next episode. A robot shows no observation of the state its last command led to (it has
//! reset by then), so the last observation it shows of an episode, after
//! `max_episode_steps − 1` commands, is the one marked `truncated`: hindsight replay closes
//! the episode on it, and the serving core still answers it (the robot needs that command).
//!
//! A node that joins a robot mid-episode (sim_bridge free-runs until its first command; a
//! real robot's task node resets when it decides) counts its steps from a point that is not
//! the robot's episode start, and the finite-difference terms and the action history would
//! then span the robot's reset. A goal task's goal is fixed within an episode (what hindsight
//! replay relies on), so a new desired goal before the count's end also opens a new episode:
//! from the first reset the node sees on, its episodes are the robot's.
//!
//! A robot file's `terminated` term ends an episode before its time limit: the observation it
//! marks is the episode's last (`terminated`: no bootstrapping from it), the next one opens a
//! new episode.
//!
//! A robot that resets on request (`robot.reset`, [`egtqc_robot::file::ResetService`]) holds
//! at an episode's end instead, so the node ends its episodes: the observation after
//! `max_episode_steps` commands (or one the `terminated` term marks) is the episode's last,
//! observed as in simulation and not answered; the node then asks the robot to reset
//! ([`RobotInput::reset_request`]), drops the pacing messages of the held robot until it
//! answers ([`RobotInput::reset_answered`]; counted as `held_steps`), and the first one after
//! the answer opens the next episode. Unanswered requests are repeated every
//! `robot.reset.timeout` seconds; refused ones too.
//!
//! A goal task's reward is its goal rule's, as in the node's hindsight replay (a file's
//! `reward` term is refused there); a task without one takes the robot file's `reward` term
//! (what the robot side publishes, e.g. sim_bridge's `/reward`); without that its steps carry
//! reward 0 and the node warns that online learning would learn nothing.

use std::time::{Duration, Instant};

use egtqc_core::env::{GoalReward, TaskInterface};
use egtqc_msgs::{Float64MultiArray, Header, Observation, Time};
use egtqc_robot::{commands, Addressed, Assembler, RobotError, RobotFile};

/// The pacing topic and its step bookkeeping; see the module docs.
#[derive(Debug)]
pub struct RobotInput {
    assembler: Assembler,
    interface: TaskInterface,
    trigger: String,
    episode: u32,
    /// The step the next observation has (0: the first of an episode).
    step: u32,
    /// The last observation ended its episode in a terminal state (the file's `terminated`
    /// term): the next one opens a new episode.
    ended: bool,
    /// The command sent after the previous observation (empty before the episode's first).
    applied: Vec<f64>,
    /// The desired goal of the previous observation (goal tasks; empty before the first).
    goal: Vec<f64>,
    /// Episodes opened by a new goal before the step count's end (the robot reset first).
    pub goal_resets: u64,
    /// A pacing message whose step waits for the other topics: its stamp, and when it came.
    pending: Option<(Time, Instant)>,
    /// Steps assembled at the deadline, before every stamped source had caught up.
    pub late_steps: u64,
    /// Pacing messages overtaken by the next before their step could be assembled.
    pub skipped_steps: u64,
    /// Where the robot's reset stands (`robot.reset`; always [`Reset::Running`] without).
    reset: Reset,
    /// Pacing messages of a robot held at an episode's end, dropped.
    pub held_steps: u64,
    /// Resets asked for (`robot.reset`), answered with success, refused, and asked again
    /// because no answer came in time.
    pub resets: ResetCounts,
}

/// Where a robot that resets on request stands (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Reset {
    /// Within an episode.
    Running,
    /// The episode's last observation was handed on: the robot is to be asked.
    Due,
    /// Asked at this instant; no step until it answers.
    Asked(Instant),
    /// It refused at this instant (`success: false`): asked again after the timeout.
    Refused(Instant),
    /// It answered: the next pacing message opens the next episode.
    Answered,
}

/// The counts of [`RobotInput::resets`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ResetCounts {
    /// Requests sent (repeats included).
    pub requested: u64,
    /// Answers with `success: true`.
    pub done: u64,
    /// Answers with `success: false`.
    pub refused: u64,
    /// Requests repeated because no answer came within the timeout.
    pub timed_out: u64,
}

impl RobotInput {
    /// The robot of `file` serving a policy of `interface`.
    ///
    /// # Errors
    /// [`RobotError`]: terms or outputs that do not add up to the policy's sizes, or a file
    /// without a `joint_*` term (its JointState topic paces the steps).
    pub fn new(file: RobotFile, interface: &TaskInterface) -> Result<Self, RobotError> {
        let trigger = file
            .terms()
            .find_map(|t| match &t.source {
                egtqc_robot::file::Source::Joints { topic, .. } => Some(topic.clone()),
                _ => None,
            })
            .ok_or_else(|| RobotError::Missing {
                key: "robot.observation".into(),
                hint: ": a joint_position/velocity/effort term, whose JointState topic paces \
                       the control steps"
                    .into(),
            })?;
        if interface.goal.is_some() && !file.reward.is_empty() {
            return Err(RobotError::Invalid {
                key: "robot.reward".into(),
                message: "this task's reward is its goal rule's; remove the reward term".into(),
            });
        }
        let goal = interface.goal_dim().unwrap_or(0);
        let file_resets = file.reset.is_some();
        let assembler = Assembler::new(
            file,
            interface.obs_dim,
            goal,
            interface.action_low.len(),
            interface.control_timestep,
        )?;
        Ok(Self {
            assembler,
            interface: interface.clone(),
            trigger,
            episode: 0,
            step: 0,
            ended: false,
            applied: Vec::new(),
            goal: Vec::new(),
            goal_resets: 0,
            pending: None,
            late_steps: 0,
            skipped_steps: 0,
            // A robot that resets on request is reset first: the node's first episode is
            // then a whole one, not the rest of whatever the robot was doing.
            reset: if file_resets {
                Reset::Due
            } else {
                Reset::Running
            },
            held_steps: 0,
            resets: ResetCounts::default(),
        })
    }

    /// The topic whose messages close a control step.
    pub fn trigger(&self) -> &str {
        &self.trigger
    }

    /// Where the robot's messages go between steps.
    pub fn assembler_mut(&mut self) -> &mut Assembler {
        &mut self.assembler
    }

    /// The robot file.
    pub fn file(&self) -> &RobotFile {
        self.assembler.file()
    }

    /// Whether the steps carry a reward to learn from: a goal task's rule, or the robot
    /// file's `reward` term.
    pub fn has_reward(&self) -> bool {
        self.interface.goal.is_some() || !self.assembler.file().reward.is_empty()
    }

    /// A message of the pacing topic, stamped `stamp`, arrived at `now` (after it was given
    /// to the assembler): its step is assembled by [`RobotInput::poll`] once the other
    /// topics have caught up with it.
    pub fn paced(&mut self, stamp: Time, now: Instant) {
        if matches!(self.reset, Reset::Due | Reset::Asked(_) | Reset::Refused(_)) {
            self.held_steps += 1;
            return;
        }
        if self.pending.replace((stamp, now)).is_some() {
            self.skipped_steps += 1;
        }
    }

    /// Whether no step waits for its topics.
    pub fn is_idle(&self) -> bool {
        self.pending.is_none()
    }

    /// The observation of the pending step, once every stamped source has caught up with its
    /// pacing message, or one control period after it came (then counted as late); `None`
    /// while it waits or when no step is pending.
    pub fn poll(&mut self, now: Instant) -> Option<Result<Observation, RobotError>> {
        let (stamp, since) = self.pending?;
        let caught_up = self.assembler.caught_up(stamp);
        let deadline = Duration::from_secs_f64(self.interface.control_timestep);
        if !caught_up && now.saturating_duration_since(since) < deadline {
            return None;
        }
        self.late_steps += u64::from(!caught_up);
        self.pending = None;
        Some(self.observe(stamp))
    }

    /// The observation of the control step that the pacing message just closed, at `now`.
    ///
    /// # Errors
    /// [`RobotError::NotReady`]/[`RobotError::Stale`] naming the term; the step is not
    /// counted then (no command is owed for it).
    pub fn observe(&mut self, now: Time) -> Result<Observation, RobotError> {
        let limit = self.interface.max_episode_steps;
        if self.resets_on_request() {
            if self.reset == Reset::Answered {
                self.reset = Reset::Running;
                self.start_episode();
            }
        } else if self.ended || self.step as usize >= limit {
            self.start_episode();
        }
        let mut inputs = self.assembler.assemble(now)?;
        let new_goal = self.interface.goal.is_some() && inputs.desired_goal != self.goal;
        if new_goal && self.step > 0 {
            // The robot reset before the count said so (see the module docs): assembled
            // again from the reset, so no velocity or past action spans it.
            self.goal_resets += 1;
            self.start_episode();
            inputs = self.assembler.assemble(now)?;
        }
        self.goal.clone_from(&inputs.desired_goal);
        // An episode's first observation follows a reset: it ends nothing.
        let terminated = inputs.terminated && self.step > 0;
        // A step's reward is that of the step that led to it; an episode's first has none.
        let reward = match (&self.interface.goal, self.step) {
            (_, 0) => 0.0,
            (Some(rule), _) => rule.compute_reward(&inputs.achieved_goal, &inputs.desired_goal),
            (None, _) => inputs.reward.unwrap_or(0.0),
        };
        let msg = Observation {
            header: Header::new(now, ""),
            observation: inputs.observation,
            achieved_goal: inputs.achieved_goal,
            desired_goal: inputs.desired_goal,
            applied_action: std::mem::take(&mut self.applied),
            reward,
            terminated,
            truncated: !terminated && self.step as usize + self.last_offset() == limit,
            episode: self.episode,
            step: self.step,
        };
        self.ended = terminated;
        self.step += 1;
        if self.resets_on_request() && (msg.terminated || msg.truncated) {
            self.reset = Reset::Due;
        }
        Ok(msg)
    }

    /// Whether the robot holds at an episode's end until asked to reset (`robot.reset`).
    pub fn resets_on_request(&self) -> bool {
        self.assembler.file().reset.is_some()
    }

    /// The last observation of an episode is step `max_episode_steps − offset`: a robot
    /// that resets itself shows none after the last command (offset 1), one held for its
    /// reset shows that one (offset 0, as in simulation).
    fn last_offset(&self) -> usize {
        usize::from(!self.resets_on_request())
    }

    /// Where the reset stands.
    pub fn reset_state(&self) -> Reset {
        self.reset
    }

    /// Whether to send the robot a reset request at `now`: at the start (the node's first
    /// episode is then a whole one), once an episode's last observation was handed on, and
    /// again when the last request went unanswered for `robot.reset.timeout` seconds (or was
    /// refused that long ago). Sending is taken as done.
    pub fn reset_request(&mut self, now: Instant) -> bool {
        let Some(service) = &self.assembler.file().reset else {
            return false;
        };
        let timeout = Duration::from_secs_f64(service.timeout);
        match self.reset {
            Reset::Due => {}
            Reset::Asked(at) if now.saturating_duration_since(at) >= timeout => {
                self.resets.timed_out += 1;
            }
            Reset::Refused(at) if now.saturating_duration_since(at) >= timeout => {}
            _ => return false,
        }
        self.reset = Reset::Asked(now);
        self.resets.requested += 1;
        true
    }

    /// The robot answered a reset request: on success the next pacing message opens the
    /// next episode; a refusal is asked again after the timeout (counted either way). An
    /// answer nobody waits for (a repeat's second answer) changes nothing.
    pub fn reset_answered(&mut self, success: bool, now: Instant) {
        if !matches!(self.reset, Reset::Asked(_)) {
            return;
        }
        if success {
            self.resets.done += 1;
            self.reset = Reset::Answered;
        } else {
            self.resets.refused += 1;
            self.reset = Reset::Refused(now);
        }
    }

    /// The next episode: its first step, no applied action, no finite-difference history.
    fn start_episode(&mut self) {
        self.episode = self.episode.wrapping_add(1);
        self.step = 0;
        self.ended = false;
        self.applied.clear();
        self.assembler.reset();
    }

    /// The controllers' messages for a command in the task's units (what the serving core
    /// sent), remembered as the next observation's applied action and the action history.
    ///
    /// # Errors
    /// [`RobotError::Action`] for a command of the wrong length or not finite.
    pub fn commands(
        &mut self,
        command: &Float64MultiArray,
        stamp: Time,
    ) -> Result<Vec<Addressed>, RobotError> {
        let out = commands(
            self.assembler.file(),
            &command.data,
            stamp,
            self.interface.control_timestep,
        )?;
        self.assembler.sent(&command.data)?;
        self.applied = command.data.clone();
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use egtqc_launch::ParamValue;
    use egtqc_msgs::JointState;
    use egtqc_robot::Command;
    use std::collections::BTreeMap;

    fn interface(max_episode_steps: usize) -> TaskInterface {
        TaskInterface {
            name: "test".into(),
            obs_dim: 3,
            action_low: vec![-1.0],
            action_high: vec![1.0],
            max_episode_steps,
            control_timestep: 0.02,
            goal: None,
        }
    }

    fn file() -> RobotFile {
        file_and(&[])
    }

    /// The robot file of most tests (two joints, the last action, a forward command
    /// controller) with `extra` keys.
    fn file_and(extra: &[(&str, ParamValue)]) -> RobotFile {
        let s = |v: &str| ParamValue::String(v.into());
        let list = |v: &[&str]| ParamValue::StringArray(v.iter().map(|x| x.to_string()).collect());
        let params: BTreeMap<String, ParamValue> = [
            ("robot.observation", list(&["q", "last"])),
            ("robot.q.type", s("joint_position")),
            ("robot.q.joints", list(&["a", "b"])),
            ("robot.last.type", s("action_history")),
            ("robot.last.length", ParamValue::Integer(1)),
            ("robot.outputs", list(&["motor"])),
            ("robot.motor.type", s("forward_command")),
            ("robot.motor.controller", s("c")),
            ("robot.motor.joints", list(&["a"])),
            ("robot.motor.scale", ParamValue::Double(10.0)),
        ]
        .into_iter()
        .chain(extra.iter().cloned())
        .map(|(k, v)| (k.to_string(), v))
        .collect();
        RobotFile::from_params(&params).unwrap()
    }

    /// [`file`] with a `terminated` flag read from `/fallen` and, for `reward`, a reward term.
    fn file_with(reward: bool) -> RobotFile {
        let s = |v: &str| ParamValue::String(v.into());
        let list = |v: &[&str]| ParamValue::StringArray(v.iter().map(|x| x.to_string()).collect());
        let mut params: BTreeMap<String, ParamValue> = [
            ("robot.observation", list(&["q", "last"])),
            ("robot.q.type", s("joint_position")),
            ("robot.q.joints", list(&["a", "b"])),
            ("robot.last.type", s("action_history")),
            ("robot.last.length", ParamValue::Integer(1)),
            ("robot.terminated", list(&["fallen"])),
            ("robot.fallen.type", s("array")),
            ("robot.fallen.topic", s("/fallen")),
            ("robot.fallen.size", ParamValue::Integer(1)),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect();
        if reward {
            params.insert("robot.reward".into(), list(&["r"]));
            params.insert("robot.r.type".into(), s("array"));
            params.insert("robot.r.topic".into(), s("/reward"));
            params.insert("robot.r.size".into(), ParamValue::Integer(1));
        }
        RobotFile::from_params(&params).unwrap()
    }

    #[test]
    fn a_terminated_flag_ends_the_episode_and_the_next_step_opens_one() {
        let mut robot = RobotInput::new(file_with(false), &interface(100)).unwrap();
        let mut step = |fallen: f64| {
            let asm = robot.assembler_mut();
            asm.on_joint_state("/joint_states", joints(0.5));
            asm.on_array("/fallen", Float64MultiArray::from_vec(vec![fallen]));
            let o = robot.observe(Time::default()).unwrap();
            (o.episode, o.step, o.terminated, o.truncated)
        };
        assert_eq!(step(1.0), (0, 0, false, false), "a first step ends nothing");
        assert_eq!(step(0.0), (0, 1, false, false));
        assert_eq!(step(1.0), (0, 2, true, false), "the robot fell");
        assert_eq!(
            step(1.0),
            (1, 0, false, false),
            "after its reset, a new episode"
        );
        assert_eq!(step(0.0), (1, 1, false, false));
        let mut goal_task = interface(100);
        goal_task.goal = Some(egtqc_core::env::GoalRule {
            goal_dim: 3,
            distance_threshold: 0.05,
            reward: egtqc_core::env::GoalRewardKind::Sparse,
        });
        let err = RobotInput::new(file_with(true), &goal_task).unwrap_err();
        assert!(err.to_string().contains("goal rule"), "{err}");
    }

    /// A goal task's node that joined mid-episode: the robot's new goal opens a new episode
    /// (no past action, step 0) before the step count's end, and from then on the count
    /// follows the robot.
    #[test]
    fn a_new_goal_opens_an_episode_before_the_count_ends() {
        let s = |v: &str| ParamValue::String(v.into());
        let list = |v: &[&str]| ParamValue::StringArray(v.iter().map(|x| x.to_string()).collect());
        let params: BTreeMap<String, ParamValue> = [
            ("robot.observation", list(&["q", "last"])),
            ("robot.q.type", s("joint_position")),
            ("robot.q.joints", list(&["a", "b"])),
            ("robot.last.type", s("action_history")),
            ("robot.last.length", ParamValue::Integer(1)),
            ("robot.achieved_goal", list(&["hand"])),
            ("robot.hand.type", s("point")),
            ("robot.hand.topic", s("/hand")),
            ("robot.desired_goal", list(&["goal"])),
            ("robot.goal.type", s("point")),
            ("robot.outputs", list(&["motor"])),
            ("robot.motor.type", s("forward_command")),
            ("robot.motor.controller", s("c")),
            ("robot.motor.joints", list(&["a"])),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect();
        let mut task = interface(3);
        task.goal = Some(egtqc_core::env::GoalRule {
            goal_dim: 3,
            distance_threshold: 0.05,
            reward: egtqc_core::env::GoalRewardKind::Sparse,
        });
        let file = RobotFile::from_params(&params).unwrap();
        let mut robot = RobotInput::new(file, &task).unwrap();
        let mut step = |goal: f64| {
            let point = |x: f64| egtqc_msgs::robot::PointStamped {
                point: egtqc_msgs::scene::Point { x, y: 0.0, z: 0.0 },
                ..Default::default()
            };
            let asm = robot.assembler_mut();
            asm.on_joint_state("/joint_states", joints(0.5));
            asm.on_point("/hand", point(0.0));
            asm.on_point("/goal", point(goal));
            let o = robot.observe(Time::default()).unwrap();
            robot
                .commands(&Float64MultiArray::from_vec(vec![0.5]), Time::default())
                .unwrap();
            (o.episode, o.step, o.observation[2], o.applied_action.len())
        };
        assert_eq!(step(1.0), (0, 0, 0.0, 0));
        assert_eq!(step(1.0), (0, 1, 0.5, 1));
        assert_eq!(step(2.0), (1, 0, 0.0, 0), "the robot reset: a new goal");
        assert_eq!(step(2.0), (1, 1, 0.5, 1));
        assert_eq!(step(2.0), (1, 2, 0.5, 1));
        assert_eq!(
            step(3.0),
            (2, 0, 0.0, 0),
            "the count's end and the goal agree"
        );
        assert_eq!(robot.goal_resets, 1);
    }

    /// A robot that holds for its reset (`robot.reset`): asked first, its held pacing
    /// messages dropped until it answers (a refusal and a silence asked again after the
    /// timeout), then episodes of `max_episode_steps` commands whose last observation, the
    /// one after the last command, ends them as in simulation.
    #[test]
    fn a_robot_that_resets_on_request_is_reset_first_and_after_each_episode() {
        let file = file_and(&[
            (
                "robot.reset.service",
                ParamValue::String("/arm/reset".into()),
            ),
            ("robot.reset.timeout", ParamValue::Double(0.5)),
        ]);
        let mut robot = RobotInput::new(file, &interface(2)).unwrap();
        assert!(robot.resets_on_request());
        let t0 = Instant::now();
        let at = |ms: u64| t0 + Duration::from_millis(ms);
        let pace = |robot: &mut RobotInput, now: Instant| {
            robot
                .assembler_mut()
                .on_joint_state("/joint_states", joints(0.5));
            robot.paced(Time::default(), now);
            robot.poll(now).map(|o| {
                let o = o.unwrap();
                (o.episode, o.step, o.terminated, o.truncated)
            })
        };
        assert_eq!(pace(&mut robot, at(0)), None, "held until the first reset");
        assert!(robot.reset_request(at(0)));
        assert!(!robot.reset_request(at(100)), "waits for the answer");
        assert_eq!(pace(&mut robot, at(200)), None);
        assert!(
            robot.reset_request(at(600)),
            "no answer in time: asked again"
        );
        robot.reset_answered(false, at(700));
        assert!(!robot.reset_request(at(1000)));
        assert!(robot.reset_request(at(1200)), "refused: asked again");
        robot.reset_answered(true, at(1300));
        robot.reset_answered(true, at(1301));
        let counts = robot.resets;
        assert_eq!(
            (
                counts.requested,
                counts.done,
                counts.refused,
                counts.timed_out
            ),
            (3, 1, 1, 1)
        );
        assert_eq!(robot.held_steps, 2);
        let command = Float64MultiArray::from_vec(vec![0.5]);
        let mut episode = Vec::new();
        for ms in [1400, 1420, 1440] {
            episode.push(pace(&mut robot, at(ms)).unwrap());
            robot.commands(&command, Time::default()).unwrap();
        }
        assert_eq!(
            episode,
            [
                (1, 0, false, false),
                (1, 1, false, false),
                (1, 2, false, true)
            ],
            "two commands, and the state they led to ends the episode"
        );
        assert_eq!(robot.reset_state(), Reset::Due);
        assert_eq!(pace(&mut robot, at(1460)), None, "held");
        assert!(robot.reset_request(at(1460)));
        robot.reset_answered(true, at(1470));
        assert_eq!(pace(&mut robot, at(1480)), Some((2, 0, false, false)));
        assert_eq!(robot.held_steps, 3);
    }

    fn joints(x: f64) -> JointState {
        JointState {
            name: vec!["b".into(), "a".into()],
            position: vec![x, -x],
            ..Default::default()
        }
    }

    #[test]
    fn steps_pair_with_commands_and_episodes_follow_the_time_limit() {
        let mut robot = RobotInput::new(file(), &interface(2)).unwrap();
        assert_eq!(robot.trigger(), "/joint_states");
        robot
            .assembler_mut()
            .on_joint_state("/joint_states", joints(0.5));
        let first = robot.observe(Time::default()).unwrap();
        assert_eq!((first.episode, first.step), (0, 0));
        assert_eq!(first.observation, [-0.5, 0.5, 0.0]);
        assert!(first.applied_action.is_empty());
        let out = robot
            .commands(&Float64MultiArray::from_vec(vec![0.25]), Time::default())
            .unwrap();
        let Command::Forward(msg) = &out[0].command else {
            panic!("{out:?}")
        };
        assert_eq!(
            (out[0].topic.as_str(), msg.data.as_slice()),
            ("/c/commands", &[2.5][..])
        );
        let second = robot.observe(Time::default()).unwrap();
        assert_eq!(
            (second.step, second.applied_action.as_slice()),
            (1, &[0.25][..])
        );
        assert_eq!(second.observation[2], 0.25, "the action history term");
        assert!(
            !first.truncated && second.truncated,
            "the last observation of a 2-command episode ends it"
        );
        let third = robot.observe(Time::default()).unwrap();
        assert_eq!(
            (third.episode, third.step),
            (1, 0),
            "after max_episode_steps"
        );
        assert_eq!(third.observation[2], 0.0, "a new episode has no history");
    }

    #[test]
    fn a_file_without_joint_terms_or_of_the_wrong_size_is_refused() {
        assert!(matches!(
            RobotInput::new(
                file(),
                &TaskInterface {
                    obs_dim: 4,
                    ..interface(5)
                }
            ),
            Err(RobotError::Size { .. })
        ));
        let s = |v: &str| ParamValue::String(v.into());
        let params: BTreeMap<String, ParamValue> = [
            (
                "robot.observation",
                ParamValue::StringArray(vec!["up".into()]),
            ),
            ("robot.up.type", s("imu_gravity")),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect();
        let no_joints = RobotFile::from_params(&params).unwrap();
        let err = RobotInput::new(no_joints, &interface(5)).unwrap_err();
        assert!(err.to_string().contains("paces the control steps"), "{err}");
    }

    #[test]
    fn a_paced_step_waits_for_the_other_topics_until_its_deadline() {
        let s = |v: &str| ParamValue::String(v.into());
        let list = |v: &[&str]| ParamValue::StringArray(v.iter().map(|x| x.to_string()).collect());
        let params: BTreeMap<String, ParamValue> = [
            ("robot.observation", list(&["q", "torso"])),
            ("robot.q.type", s("joint_position")),
            ("robot.q.joints", list(&["a", "b"])),
            ("robot.torso.type", s("tf_position")),
            ("robot.torso.frame", s("torso")),
            ("robot.torso.indices", ParamValue::IntegerArray(vec![2])),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect();
        let mut robot =
            RobotInput::new(RobotFile::from_params(&params).unwrap(), &interface(10)).unwrap();
        let t0 = Instant::now();
        let stamp = Time { sec: 1, nanosec: 0 };
        let mut js = joints(0.5);
        js.header.stamp = stamp;
        robot.assembler_mut().on_joint_state("/joint_states", js);
        robot.paced(stamp, t0);
        assert!(robot.poll(t0).is_none(), "no tf of this step yet");
        let tf = |z: f64| egtqc_msgs::scene::TFMessage {
            transforms: vec![egtqc_msgs::scene::TransformStamped {
                header: Header::new(stamp, "world"),
                child_frame_id: "torso".into(),
                transform: egtqc_msgs::scene::Transform {
                    translation: egtqc_msgs::scene::Vector3::new(0.0, 0.0, z),
                    ..Default::default()
                },
            }],
        };
        robot.assembler_mut().on_tf(&tf(1.25), false);
        let obs = robot.poll(t0).unwrap().unwrap();
        assert_eq!(obs.observation, [-0.5, 0.5, 1.25]);
        assert_eq!(robot.late_steps, 0);
        // The next step's tf never comes: assembled at the deadline (one 20 ms period) from
        // what there is, and counted.
        let mut js = joints(0.5);
        js.header.stamp = Time {
            sec: 1,
            nanosec: 20_000_000,
        };
        let next = js.header.stamp;
        robot.assembler_mut().on_joint_state("/joint_states", js);
        robot.paced(next, t0);
        assert!(robot.poll(t0 + Duration::from_millis(5)).is_none());
        assert!(robot.poll(t0 + Duration::from_millis(25)).is_some());
        assert_eq!(robot.late_steps, 1);
    }
}
