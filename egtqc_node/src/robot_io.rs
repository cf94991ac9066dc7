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
use egtqc_msgs::robot::{Imu, JointTrajectory, Odometry, PointStamped, TwistStamped};
use egtqc_msgs::scene::TFMessage;
use egtqc_msgs::{
    DiagnosticLevel, DiagnosticStatus, Float64MultiArray, JointState, KeyValue, Time,
};
use egtqc_robot::file::Source;
use egtqc_robot::{Command, RobotFile};
use egtqc_ros::qos::{control_loop_profile, default_profile, latched_profile};
use egtqc_ros::{RosError, RosNode, Throttle};
use ros2_client::{Publisher, Subscription};
use rustdds::mio1::{Interest, Registry, Token};

use crate::robot::RobotInput;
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
    warn: Throttle,
    /// Control steps whose input could not be assembled.
    pub not_ready: u64,
    /// Commands the outputs refused (wrong length, not finite).
    pub refused_commands: u64,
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
        let mut shell = Self {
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

    /// The input core for the served checkpoint, built (and checked) when it changes.
    fn input_for(&mut self, serving: &Serving, now: Instant) -> Option<&mut RobotInput> {
        let checkpoint = serving.checkpoint().to_path_buf();
        if self.input.as_ref().is_none_or(|(c, _)| *c != checkpoint) {
            let built = checkpoint::load_meta(&checkpoint)
                .map_err(|e| e.to_string())
                .and_then(|meta| meta.task.ok_or_else(|| "it has no task interface".into()))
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
    pub fn take(&mut self, serving: &mut Serving, now: Instant) {
        let active = serving.is_active();
        let mut paced = Vec::new();
        for (topic, sub) in &self.joints {
            while let Ok(Some((msg, _))) = sub.take() {
                paced.push((topic.clone(), msg));
            }
        }
        let (imus, odoms, points, arrays) = (
            drain(&self.imus),
            drain(&self.odoms),
            drain(&self.points),
            drain(&self.arrays),
        );
        let mut tf = Vec::new();
        if let Some((dynamic, fixed)) = &self.tf {
            while let Ok(Some((msg, _))) = fixed.take() {
                tf.push((msg, true));
            }
            while let Ok(Some((msg, _))) = dynamic.take() {
                tf.push((msg, false));
            }
        }
        if !active {
            return;
        }
        let mut not_ready = 0;
        let mut warn = None;
        let Some(input) = self.input_for(serving, now) else {
            return;
        };
        let trigger = input.trigger().to_string();
        let asm = input.assembler_mut();
        // Refusals (late or malformed messages) are counted by the assembler.
        for (t, m) in imus {
            let _ = asm.on_imu(&t, m);
        }
        for (t, m) in odoms {
            let _ = asm.on_odometry(&t, m);
        }
        for (t, m) in points {
            let _ = asm.on_point(&t, m);
        }
        for (t, m) in arrays {
            let _ = asm.on_array(&t, m);
        }
        for (msg, is_static) in &tf {
            asm.on_tf(msg, *is_static);
        }
        for (topic, msg) in paced {
            let stamp = msg.header.stamp;
            input.assembler_mut().on_joint_state(&topic, msg);
            if topic == trigger {
                input.paced(stamp, now);
            }
        }
        if let Some(step) = input.poll(now) {
            match step {
                Ok(obs) => serving.observation(now, &obs),
                Err(e) => {
                    not_ready += 1;
                    warn = Some(e);
                }
            }
        }
        self.not_ready += not_ready;
        if let Some(e) = warn {
            if let Some(n) = self.warn.allow(now) {
                tracing::warn!("robot input not ready ({n} more suppressed): {e}");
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
        let troubled = self.not_ready > 0 || self.refused_commands > 0;
        let (level, message) = if troubled {
            (
                DiagnosticLevel::Warn,
                "steps not assembled or commands refused (see the counts)",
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
            KeyValue::new("refused_commands", self.refused_commands),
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

fn drain<T: egtqc_msgs::RosType + ros2_client::Message>(subs: &Subs<T>) -> Vec<(String, T)> {
    let mut out = Vec::new();
    for (topic, sub) in subs {
        while let Ok(Some((msg, _))) = sub.take() {
            out.push((topic.clone(), msg));
        }
    }
    out
}
