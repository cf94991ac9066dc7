//! The DDS side of a robot file: the subscriptions its terms name (JointState, Imu, tf,
//! Odometry, PointStamped, Float64MultiArray topics) and the publishers of its outputs
//! (Float64MultiArray, JointTrajectory, TwistStamped). What arrives goes to the
//! [`RobotInput`] core; each message of the pacing topic closes a control step, whose
//! observation is handed to the serving core exactly as sim_bridge's `Observation` would be.
//!
//! The input side is built when a checkpoint is loaded (the file is checked against its
//! sizes then): until it fits, nothing is commanded and the watchdog's zero command stands,
//! and the reason is logged once per second.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use egtqc_core::checkpoint;
use egtqc_msgs::robot::{Imu, JointTrajectory, Joy, Odometry, PointStamped, TwistStamped};
use egtqc_msgs::scene::TFMessage;
use egtqc_msgs::srv::Trigger;
use egtqc_msgs::{
    DiagnosticLevel, DiagnosticStatus, Float64MultiArray, JointState, KeyValue, Time,
    TriggerRequest, TriggerResponse,
};
use egtqc_robot::file::Source;
use egtqc_robot::{Command, Intervention, RobotFile};
use egtqc_ros::qos::{control_loop_profile, default_profile, latched_profile};
use egtqc_ros::{RosError, RosNode, Throttle};
use ros2_client::{Client, Publisher, ROSTime, Subscription};
use rustdds::mio1::{Interest, Registry, Token};

use crate::robot::{Reset, RobotInput};
use crate::serving::Serving;

/// tf's topics.
const TF: &str = "/tf";
const TF_STATIC: &str = "/tf_static";

/// Subscriptions of one message type, by topic.
type Subs<T> = Vec<(String, Subscription<T>)>;

/// The robot file's DDS entities and its input core.
pub struct RobotShell {
    file: RobotFile,
    /// The input core and the checkpoint it was checked against.
    input: Option<(PathBuf, RobotInput)>,
    joints: Subs<JointState>,
    imus: Subs<Imu>,
    odoms: Subs<Odometry>,
    points: Subs<PointStamped>,
    arrays: Subs<Float64MultiArray>,
    tf: Option<(Subscription<TFMessage>, Subscription<TFMessage>)>,
    forward: BTreeMap<String, Publisher<Float64MultiArray>>,
    trajectories: BTreeMap<String, Publisher<JointTrajectory>>,
    twists: BTreeMap<String, Publisher<TwistStamped>>,
    /// The gamepad of `robot.intervention` and its mapping to actions.
    joy: Option<(Intervention, Subscription<Joy>)>,
    /// The robot's reset service (`robot.reset`).
    reset: Option<Client<TriggerRequest, TriggerResponse>>,
    warn: Throttle,
    reset_warn: Throttle,
    /// Control steps whose input could not be assembled.
    pub not_ready: u64,
    /// Commands the outputs refused (wrong length, not finite).
    pub refused_commands: u64,
    /// When the robot published the pacing message of the step still waiting for its other
    /// topics (see [`RobotShell::take`]).
    pending_published: Option<ROSTime>,
}

fn distinct<'a>(topics: impl Iterator<Item = &'a String>) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    for t in topics {
        if !out.contains(t) {
            out.push(t.clone());
        }
    }
    out
}

impl RobotShell {
    /// Creates the entities the file names; the JointState subscriptions wake `registry`'s
    /// poll with `token` (they pace the steps).
    ///
    /// # Errors
    /// [`RosError`] when an entity cannot be created (a bad topic name, say).
    pub fn create(
        node: &mut RosNode,
        file: RobotFile,
        registry: &Registry,
        token: Token,
    ) -> Result<Self, RosError> {
        let sources: Vec<&Source> = file.terms().map(|t| &t.source).collect();
        let topics =
            |pick: fn(&Source) -> Option<&String>| distinct(sources.iter().filter_map(|s| pick(s)));
        let joint_topics = topics(|s| match s {
            Source::Joints { topic, .. } => Some(topic),
            _ => None,
        });
        let joints = Self::subscribe_all(node, joint_topics, registry, token)?;
        let imus = topics(|s| match s {
            Source::Imu { topic, .. } => Some(topic),
            _ => None,
        });
        let odoms = topics(|s| match s {
            Source::Odometry { topic, .. } => Some(topic),
            _ => None,
        });
        let points = topics(|s| match s {
            Source::Point { topic } => Some(topic),
            _ => None,
        });
        let arrays = topics(|s| match s {
            Source::Array { topic, .. } => Some(topic),
            _ => None,
        });
        let wants_tf = sources
            .iter()
            .any(|s| matches!(s, Source::Frame { .. } | Source::FrameOffset { .. }));
        let joy = match &file.intervention {
            Some(mapping) => Some((
                mapping.clone(),
                node.subscription(&mapping.topic, crate::node::intervention_profile())?,
            )),
            None => None,
        };
        let reset = match &file.reset {
            Some(r) => Some(node.client::<Trigger>(&r.service, default_profile())?),
            None => None,
        };
        let mut shell = Self {
            joy,
            reset,
            reset_warn: Throttle::new(Duration::from_secs(1)),
            imus: Self::subscribe_all(node, imus, registry, token)?,
            odoms: Self::subscribe_all(node, odoms, registry, token)?,
            points: Self::subscribe_all(node, points, registry, token)?,
            arrays: Self::subscribe_all(node, arrays, registry, token)?,
            tf: if wants_tf {
                let both = Self::subscribe_all(
                    node,
                    vec![TF.to_string(), TF_STATIC.to_string()],
                    registry,
                    token,
                )?;
                let mut both = both.into_iter().map(|(_, sub)| sub);
                both.next().zip(both.next())
            } else {
                None
            },
            joints,
            forward: BTreeMap::new(),
            trajectories: BTreeMap::new(),
            twists: BTreeMap::new(),
            input: None,
            warn: Throttle::new(Duration::from_secs(1)),
            not_ready: 0,
            refused_commands: 0,
            pending_published: None,
            file,
        };
        shell.create_outputs(node)?;
        Ok(shell)
    }

    /// Subscribes to each topic; every arrival wakes the node's poll (a step waits for all
    /// of its topics, not only the pacing one).
    fn subscribe_all<T: egtqc_msgs::RosType + ros2_client::Message>(
        node: &mut RosNode,
        topics: Vec<String>,
        registry: &Registry,
        token: Token,
    ) -> Result<Subs<T>, RosError> {
        topics
            .into_iter()
            .map(|t| {
                let qos = if t == TF_STATIC {
                    latched_profile()
                } else {
                    control_loop_profile()
                };
                let mut sub = node.subscription(&t, qos)?;
                registry
                    .register(&mut sub, token, Interest::READABLE)
                    .map_err(|e| RosError::Param(format!("waiting on {t}: {e}")))?;
                Ok((t, sub))
            })
            .collect()
    }

    fn create_outputs(&mut self, node: &mut RosNode) -> Result<(), RosError> {
        use egtqc_robot::file::OutputKind;
        for output in &self.file.outputs {
            let topic = output.topic.clone();
            match output.kind {
                OutputKind::ForwardCommand { .. } => {
                    let p = node.publisher(&topic, control_loop_profile())?;
                    self.forward.insert(topic, p);
                }
                OutputKind::JointTrajectory { .. } => {
                    let p = node.publisher(&topic, control_loop_profile())?;
                    self.trajectories.insert(topic, p);
                }
                OutputKind::Twist { .. } => {
                    let p = node.publisher(&topic, default_profile())?;
                    self.twists.insert(topic, p);
                }
            }
        }
        Ok(())
    }

    /// The gamepad's messages since the last call (`robot.intervention`), mapped to actions and
    /// handed to the serving core as `~/intervention` messages would be; returns the ones it
    /// took, for the bag. A message the mapping cannot read is refused and counted; one sent
    /// while the enable button is released is nothing (the take-over times out).
    pub fn take_joy(&mut self, serving: &mut Serving, now: Instant) -> Vec<Float64MultiArray> {
        let Some((mapping, sub)) = &mut self.joy else {
            return Vec::new();
        };
        let mut taken = Vec::new();
        loop {
            match sub.take() {
                Ok(Some((joy, _))) => match mapping.action(&joy) {
                    Ok(Some(action)) => {
                        let msg = Float64MultiArray::from_vec(action);
                        if serving.intervention(now, &msg) {
                            taken.push(msg);
                        }
                    }
                    Ok(None) => {}
                    Err(e) => serving.refuse_intervention(now, &e),
                },
                Ok(None) => break,
                Err(e) => serving.undecodable_intervention(now, &e),
            }
        }
        taken
    }

    /// The input core for the served checkpoint, built (and checked) when it changes.
    fn input_for(&mut self, serving: &Serving, now: Instant) -> Option<&mut RobotInput> {
        let checkpoint = serving.checkpoint().to_path_buf();
        if self.input.as_ref().is_none_or(|(c, _)| *c != checkpoint) {
            let built = checkpoint::load_meta(&checkpoint)
                .map_err(|e| e.to_string())
                .and_then(|meta| {
                    // The robot's own steps, not the policy's: without the time feature, a
                    // k-th of an action repeat's period (`policy_steps`).
                    let iface = meta.task.ok_or("it has no task interface")?;
                    Ok(meta.config.train.robot_interface(&iface))
                })
                .and_then(|iface| {
                    RobotInput::new(self.file.clone(), &iface).map_err(|e| e.to_string())
                });
            match built {
                Ok(input) => {
                    if !input.has_reward() && serving.params().learning {
                        tracing::warn!(
                            "robot file: this task has no goal rule and the file no \
                             `reward` term, so its steps carry reward 0; add one (`egtqc \
                             robot-config` writes `task_reward` on /reward) or serve it with \
                             learning:=false"
                        );
                    }
                    self.input = Some((checkpoint, input));
                }
                Err(e) => {
                    if let Some(n) = self.warn.allow(now) {
                        tracing::error!(
                            "the robot file does not fit checkpoint {} ({n} more suppressed): {e}",
                            checkpoint.display()
                        );
                    }
                    self.input = None;
                }
            }
        }
        self.input.as_mut().map(|(_, input)| input)
    }

    /// Takes what arrived, and feeds `serving` the step of the last pacing message once the
    /// other topics have caught up with it (see [`RobotInput::poll`]).
    ///
    /// What arrived is applied in the order the robot published it (the DDS source
    /// timestamps), not topic by topic: a robot that publishes faster than this node takes
    /// (sim_bridge before its first command, a robot with a free-running controller) may have
    /// sent the next step's `/tf` or `/reward` before its `/joint_states`, and the step's
    /// observation must not mix them. So everything published up to the pacing message of
    /// the step to assemble goes to the assembler first, the step is assembled, and only then
    /// the rest (the next step's early messages).
    pub fn take(&mut self, node: &RosNode, serving: &mut Serving, now: Instant) {
        // Taken before the arrivals and handed on after them: what arrived with the robot's
        // answer may still be its held state; what is taken after it is the new episode's.
        let answers = self.take_reset_answers(now);
        let mut arrivals = Vec::new();
        for (topic, sub) in &self.joints {
            take_into(sub, &mut arrivals, |m| Arrived::Joints(topic.clone(), m));
        }
        for (topic, sub) in &self.imus {
            take_into(sub, &mut arrivals, |m| Arrived::Imu(topic.clone(), m));
        }
        for (topic, sub) in &self.odoms {
            take_into(sub, &mut arrivals, |m| {
                Arrived::Odometry(topic.clone(), Box::new(m))
            });
        }
        for (topic, sub) in &self.points {
            take_into(sub, &mut arrivals, |m| Arrived::Point(topic.clone(), m));
        }
        for (topic, sub) in &self.arrays {
            take_into(sub, &mut arrivals, |m| Arrived::Array(topic.clone(), m));
        }
        if let Some((dynamic, fixed)) = &self.tf {
            take_into(fixed, &mut arrivals, |m| Arrived::Tf(m, true));
            take_into(dynamic, &mut arrivals, |m| Arrived::Tf(m, false));
        }
        if !serving.is_active() {
            return;
        }
        self.step(serving, now, arrivals);
        if let Some((_, input)) = self.input.as_mut() {
            for success in answers {
                input.reset_answered(success, now);
            }
        }
        self.ask_for_reset(node, now);
    }

    /// The step of what arrived (see [`RobotShell::take`]).
    fn step(&mut self, serving: &mut Serving, now: Instant, arrivals: Vec<Timed>) {
        let mut pending = self.pending_published;
        let Some(input) = self.input_for(serving, now) else {
            return;
        };
        let trigger = input.trigger().to_string();
        let (before, after) = split_at_step(arrivals, &trigger, pending);
        for (published, arrived) in before {
            if let Some(stamp) = apply(input, arrived, &trigger) {
                input.paced(stamp, now);
                pending = published;
            }
        }
        let step = input.poll(now);
        if input.is_idle() {
            pending = None;
        }
        // The next step's early messages (a pacing message among them would have been the
        // step to assemble).
        for (_, arrived) in after {
            apply(input, arrived, &trigger);
        }
        self.pending_published = pending;
        match step {
            Some(Ok(obs)) => serving.observation(now, &obs),
            Some(Err(e)) => {
                self.not_ready += 1;
                if let Some(n) = self.warn.allow(now) {
                    tracing::warn!("robot input not ready ({n} more suppressed): {e}");
                }
            }
            None => {}
        }
    }

    /// The robot's answers to reset requests (`robot.reset`): whether each succeeded.
    fn take_reset_answers(&mut self, now: Instant) -> Vec<bool> {
        let mut answers = Vec::new();
        let Some(client) = &self.reset else {
            return answers;
        };
        loop {
            match client.receive_response() {
                Ok(Some((_, answer))) => {
                    if !answer.success {
                        if let Some(n) = self.reset_warn.allow(now) {
                            tracing::warn!(
                                "the robot refused to reset ({n} more suppressed): {}",
                                answer.message
                            );
                        }
                    }
                    answers.push(answer.success);
                }
                Ok(None) => break,
                Err(e) => {
                    if let Some(n) = self.reset_warn.allow(now) {
                        tracing::warn!("undecodable reset answer ({n} more suppressed): {e:?}");
                    }
                    break;
                }
            }
        }
        answers
    }

    /// Asks the robot to reset when its episode ended (or an earlier request went
    /// unanswered for `robot.reset.timeout`), once its server is discovered: a request sent
    /// before would be lost, and the node wait a timeout for nothing.
    fn ask_for_reset(&mut self, node: &RosNode, now: Instant) {
        let (Some(client), Some((_, input)), Some(service)) =
            (&self.reset, self.input.as_mut(), self.file.reset.as_ref())
        else {
            return;
        };
        if !matches!(
            input.reset_state(),
            Reset::Due | Reset::Asked(_) | Reset::Refused(_)
        ) {
            return;
        }
        if !node.service_discovered(&service.service) {
            if let Some(n) = self.reset_warn.allow(now) {
                tracing::warn!(
                    "waiting for the robot's reset service {} to appear ({n} more \
                     suppressed)",
                    service.service
                );
            }
            return;
        }
        let repeat = input.resets.requested > input.resets.done + input.resets.refused;
        if !input.reset_request(now) {
            return;
        }
        if repeat {
            if let Some(n) = self.reset_warn.allow(now) {
                tracing::warn!(
                    "no answer from the robot's reset service in time; asking again ({n} more \
                     suppressed)"
                );
            }
        }
        if let Err(e) = client.send_request(TriggerRequest::default()) {
            if let Some(n) = self.reset_warn.allow(now) {
                tracing::warn!("reset request not sent ({n} more suppressed): {e:?}");
            }
        }
    }

    /// Sends a command of the serving core (task units) to the robot's controllers; returns
    /// whether every output was published.
    pub fn publish(&mut self, command: &Float64MultiArray, stamp: Time, now: Instant) -> bool {
        let Some((_, input)) = self.input.as_mut() else {
            return false;
        };
        let out = match input.commands(command, stamp) {
            Ok(out) => out,
            Err(e) => {
                self.refused_commands += 1;
                if let Some(n) = self.warn.allow(now) {
                    tracing::warn!("command not sent to the robot ({n} more suppressed): {e}");
                }
                return false;
            }
        };
        let mut all = true;
        for addressed in out {
            let sent = match addressed.command {
                Command::Forward(m) => self
                    .forward
                    .get(&addressed.topic)
                    .map(|p| p.publish(m).is_ok()),
                Command::Trajectory(m) => self
                    .trajectories
                    .get(&addressed.topic)
                    .map(|p| p.publish(m).is_ok()),
                Command::Twist(m) => self
                    .twists
                    .get(&addressed.topic)
                    .map(|p| p.publish(m).is_ok()),
            };
            all &= sent == Some(true);
        }
        all
    }

    /// The robot's entry for `/diagnostics` (named `<node>: robot`): the robot file, the
    /// topic that paces the steps and what went wrong with steps and commands, so a robot
    /// whose topics lag or whose controllers refuse commands shows up where operators look.
    /// WARN once any step could not be assembled or any command was refused (the counts
    /// never go down, as the node's other counters); `None` before `configure`.
    pub fn diagnostic_status(&self, node: &str) -> Option<DiagnosticStatus> {
        let (file, input) = self.input.as_ref()?;
        let r = input.resets;
        let troubled =
            self.not_ready > 0 || self.refused_commands > 0 || r.refused > 0 || r.timed_out > 0;
        let (level, message) = if troubled {
            (
                DiagnosticLevel::Warn,
                "steps not assembled, commands or resets refused (see the counts)",
            )
        } else {
            (
                DiagnosticLevel::Ok,
                "every step assembled, every command sent",
            )
        };
        let values = vec![
            KeyValue::new("robot_file", file.display()),
            KeyValue::new("pacing_topic", input.trigger()),
            KeyValue::new("not_ready_steps", self.not_ready),
            KeyValue::new("late_steps", input.late_steps),
            KeyValue::new("skipped_steps", input.skipped_steps),
            KeyValue::new("goal_resets", input.goal_resets),
            KeyValue::new("refused_commands", self.refused_commands),
            KeyValue::new("held_steps", input.held_steps),
            KeyValue::new("resets_requested", r.requested),
            KeyValue::new("resets_done", r.done),
            KeyValue::new("resets_refused", r.refused),
            KeyValue::new("resets_timed_out", r.timed_out),
        ];
        Some(egtqc_ros::diagnostics::status(
            level,
            &format!("{node}: robot"),
            message,
            "",
            values,
        ))
    }
}

/// A message of the robot file's topics, as taken.
enum Arrived {
    Joints(String, JointState),
    Imu(String, Imu),
    Odometry(String, Box<Odometry>),
    Point(String, PointStamped),
    Array(String, Float64MultiArray),
    /// A tf message, and whether it came on `/tf_static`.
    Tf(TFMessage, bool),
}

/// Takes every waiting message of `sub`, each with its source timestamp (when the robot
/// published it; `None` if the writer sent none).
fn take_into<T: egtqc_msgs::RosType + ros2_client::Message>(
    sub: &Subscription<T>,
    out: &mut Vec<Timed>,
    wrap: impl Fn(T) -> Arrived,
) {
    while let Ok(Some((msg, info))) = sub.take() {
        out.push((info.source_timestamp(), wrap(msg)));
    }
}

/// A message and when the robot published it.
type Timed = (Option<ROSTime>, Arrived);

/// Puts `arrivals` in publication order and splits them after the pacing message of the
/// step to assemble: the last one of `trigger` among them, or (none arrived) the one still
/// pending, published at `pending`. Messages without a source timestamp keep their place
/// behind the stamped ones in the order taken; with nothing to split at, all come first.
fn split_at_step(
    mut arrivals: Vec<Timed>,
    trigger: &str,
    pending: Option<ROSTime>,
) -> (Vec<Timed>, Vec<Timed>) {
    // Stable: at equal timestamps the taking order stands (pacing topics were taken first,
    // so they are moved behind the rest of their instant).
    arrivals.sort_by_key(|(at, a)| (at.is_none(), *at, is_pacing(a, trigger)));
    let cut = arrivals
        .iter()
        .rposition(|(_, a)| is_pacing(a, trigger))
        .map(|i| i + 1)
        .or_else(|| {
            let pending = pending?;
            Some(arrivals.partition_point(|(at, _)| at.is_some_and(|at| at <= pending)))
        })
        .unwrap_or(arrivals.len());
    let after = arrivals.split_off(cut);
    (arrivals, after)
}

fn is_pacing(arrived: &Arrived, trigger: &str) -> bool {
    matches!(arrived, Arrived::Joints(topic, _) if topic == trigger)
}

/// Gives one message to the assembler; the stamp of a pacing message (it closes a step).
/// Refusals (late or malformed messages) are counted by the assembler.
fn apply(input: &mut RobotInput, arrived: Arrived, trigger: &str) -> Option<Time> {
    let asm = input.assembler_mut();
    match arrived {
        Arrived::Joints(topic, msg) => {
            let stamp = msg.header.stamp;
            asm.on_joint_state(&topic, msg);
            (topic == trigger).then_some(stamp)
        }
        Arrived::Imu(topic, msg) => {
            let _ = asm.on_imu(&topic, msg);
            None
        }
        Arrived::Odometry(topic, msg) => {
            let _ = asm.on_odometry(&topic, *msg);
            None
        }
        Arrived::Point(topic, msg) => {
            let _ = asm.on_point(&topic, msg);
            None
        }
        Arrived::Array(topic, msg) => {
            let _ = asm.on_array(&topic, msg);
            None
        }
        Arrived::Tf(msg, is_static) => {
            asm.on_tf(&msg, is_static);
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(nanos: i64) -> Option<ROSTime> {
        Some(ROSTime::from_nanos(nanos))
    }

    fn joints(topic: &str) -> Arrived {
        Arrived::Joints(topic.into(), JointState::default())
    }

    fn reward(value: f64) -> Arrived {
        Arrived::Array(
            "/reward".into(),
            Float64MultiArray {
                data: vec![value],
                ..Default::default()
            },
        )
    }

    /// What each side of the split holds: `J` a pacing message, `j` another JointState
    /// topic's, the reward's value otherwise.
    fn names(side: &[Timed]) -> Vec<String> {
        side.iter()
            .map(|(_, a)| match a {
                Arrived::Joints(t, _) if t == "/joint_states" => "J".into(),
                Arrived::Joints(..) => "j".into(),
                Arrived::Array(_, m) => m.data[0].to_string(),
                _ => "?".into(),
            })
            .collect()
    }

    #[test]
    fn a_step_gets_what_was_published_before_its_pacing_message_and_nothing_after() {
        // Taken topic by topic: the pacing message first, then both steps' rewards.
        let taken = vec![
            (at(30), joints("/joint_states")),
            (at(20), reward(1.0)),
            (at(40), reward(2.0)),
        ];
        let (before, after) = split_at_step(taken, "/joint_states", None);
        assert_eq!(names(&before), ["1", "J"]);
        assert_eq!(names(&after), ["2"]);
    }

    #[test]
    fn the_last_pacing_message_closes_the_step_and_ties_go_before_it() {
        let taken = vec![
            (at(10), joints("/joint_states")),
            (at(30), joints("/joint_states")),
            (at(30), joints("/gripper_states")),
            (at(30), reward(3.0)),
            (at(10), reward(1.0)),
            (at(35), reward(4.0)),
        ];
        let (before, after) = split_at_step(taken, "/joint_states", None);
        assert_eq!(names(&before), ["1", "J", "j", "3", "J"]);
        assert_eq!(names(&after), ["4"]);
    }

    #[test]
    fn a_waiting_step_gets_only_what_was_published_up_to_it() {
        let taken = vec![(at(50), reward(5.0)), (at(25), reward(2.0))];
        let (before, after) = split_at_step(taken, "/joint_states", at(30));
        assert_eq!(names(&before), ["2"]);
        assert_eq!(names(&after), ["5"]);
        // Nothing waits: everything goes to the assembler.
        let taken = vec![(at(50), reward(5.0)), (at(25), reward(2.0))];
        let (before, after) = split_at_step(taken, "/joint_states", None);
        assert_eq!(names(&before), ["2", "5"]);
        assert!(after.is_empty());
    }

    #[test]
    fn messages_without_a_source_timestamp_keep_the_order_taken_behind_the_rest() {
        let taken = vec![
            (None, reward(7.0)),
            (at(30), joints("/joint_states")),
            (None, reward(8.0)),
            (at(20), reward(2.0)),
        ];
        let (before, after) = split_at_step(taken, "/joint_states", None);
        assert_eq!(names(&before), ["2", "J"]);
        assert_eq!(names(&after), ["7", "8"]);
    }
}
