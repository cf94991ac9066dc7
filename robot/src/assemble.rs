//! The policy's input from what a robot's drivers publish, without I/O: the node hands every
//! message it receives to an [`Assembler`] and asks it, once per control step, for the
//! observation (and goals) in the checkpoint's order.
//!
//! Per term the raw values come from the newest message of its source; `indices` picks
//! components, then `(raw - offset) * scale`. The finite-difference velocities
//! (`tf_linear_velocity`, `tf_angular_velocity`, `tf_offset_velocity`) compare with the
//! previous control step, so
//! [`Assembler::assemble`] is called exactly once per step, and [`Assembler::reset`] at every
//! episode start (the first step of an episode has zero such velocity and an empty action
//! history, as a task's reset has).

use std::collections::{HashMap, VecDeque};

use egtqc_msgs::robot::{Imu, Odometry, PointStamped};
use egtqc_msgs::scene::TFMessage;
use egtqc_msgs::{Float64MultiArray, JointState, Time};
use nalgebra::{Isometry3, Matrix3, Rotation3, UnitQuaternion, Vector3};

use crate::error::RobotError;
use crate::file::{
    FrameQuantity, Function, ImuQuantity, JointField, OdomQuantity, OffsetQuantity, RobotFile,
    Source, Term,
};
use crate::frames::FrameTree;

/// The input of one control step.
#[derive(Debug, Clone, PartialEq)]
pub struct Inputs {
    /// The observation, in the checkpoint's order.
    pub observation: Vec<f64>,
    /// The achieved goal (empty for tasks without goals).
    pub achieved_goal: Vec<f64>,
    /// The desired goal (empty for tasks without goals).
    pub desired_goal: Vec<f64>,
    /// The reward the file's `reward` term reads (none without one).
    pub reward: Option<f64>,
    /// The file's `terminated` term read as a flag (> 0.5); false without one.
    pub terminated: bool,
}

/// Messages refused on arrival, by reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Refused {
    /// Older than the message held for the same topic (or tf child).
    pub out_of_order: u64,
    /// Malformed: arrays of mismatched lengths, values that are not finite, bad quaternions.
    pub invalid: u64,
}

/// A term's raw values, the stamp of the message they came from, and the pose to keep for a
/// finite difference.
struct Raw {
    values: Vec<f64>,
    stamp: Option<Time>,
    pose: Option<Isometry3<f64>>,
}

impl Raw {
    fn stamped(values: Vec<f64>, stamp: Time) -> Self {
        Self {
            values,
            stamp: Some(stamp),
            pose: None,
        }
    }

    fn unstamped(values: Vec<f64>) -> Self {
        Self {
            values,
            stamp: None,
            pose: None,
        }
    }
}

/// Where a term stands between control steps.
#[derive(Debug, Clone, Default)]
struct TermState {
    /// The previous step's pose, for finite differences (an offset's vector as the
    /// translation of a pose).
    previous: Option<Isometry3<f64>>,
}

/// Assembles inputs from the newest messages; see the module docs.
#[derive(Debug, Clone)]
pub struct Assembler {
    file: RobotFile,
    action_dim: usize,
    period: f64,
    joints: HashMap<String, JointState>,
    imus: HashMap<String, Imu>,
    odoms: HashMap<String, Odometry>,
    points: HashMap<String, PointStamped>,
    arrays: HashMap<String, Float64MultiArray>,
    frames: FrameTree,
    history: VecDeque<Vec<f64>>,
    states: Vec<TermState>,
    refused: Refused,
}

impl Assembler {
    /// An assembler for a policy of the given sizes, stepping every `period` seconds.
    ///
    /// # Errors
    /// [`RobotError::Size`] when the file's terms or outputs do not add up to the sizes;
    /// [`RobotError::Invalid`] for a `scale`/`offset` that is neither one value nor one per
    /// component, or a period that is not positive.
    pub fn new(
        file: RobotFile,
        observation: usize,
        goal: usize,
        action: usize,
        period: f64,
    ) -> Result<Self, RobotError> {
        file.check_sizes(observation, goal, action)?;
        for term in file.terms() {
            let width = term.width(action);
            for (key, values) in [("scale", &term.scale), ("offset", &term.offset)] {
                if values.len() != 1 && values.len() != width {
                    return Err(RobotError::Invalid {
                        key: format!("robot.{}.{key}", term.name),
                        message: format!(
                            "{} values for a term of {width}: give one, or one per component",
                            values.len()
                        ),
                    });
                }
            }
        }
        if !(period.is_finite() && period > 0.0) {
            return Err(RobotError::Invalid {
                key: "control period".into(),
                message: format!("{period} s; must be positive"),
            });
        }
        let states = vec![TermState::default(); file.terms().count()];
        Ok(Self {
            file,
            action_dim: action,
            period,
            joints: HashMap::new(),
            imus: HashMap::new(),
            odoms: HashMap::new(),
            points: HashMap::new(),
            arrays: HashMap::new(),
            frames: FrameTree::default(),
            history: VecDeque::new(),
            states,
            refused: Refused::default(),
        })
    }

    /// The robot file it assembles by.
    pub fn file(&self) -> &RobotFile {
        &self.file
    }

    /// Messages refused so far (tf's included).
    pub fn refused(&self) -> Refused {
        Refused {
            out_of_order: self.refused.out_of_order + self.frames.out_of_order,
            invalid: self.refused.invalid + self.frames.invalid,
        }
    }

    /// Keeps `msg` as the newest of `topic` unless it is older than the one held (then it
    /// is counted and the held one stays). Returns whether it was kept.
    fn keep<T>(
        map: &mut HashMap<String, T>,
        refused: &mut Refused,
        topic: &str,
        msg: T,
        stamp: impl Fn(&T) -> Time,
    ) -> bool {
        if let Some(held) = map.get(topic) {
            if stamp(&msg) < stamp(held) {
                refused.out_of_order += 1;
                return false;
            }
        }
        map.insert(topic.to_string(), msg);
        true
    }

    /// A `sensor_msgs/JointState` received on `topic`.
    pub fn on_joint_state(&mut self, topic: &str, msg: JointState) -> bool {
        let n = msg.name.len();
        let lengths_ok = [&msg.position, &msg.velocity, &msg.effort]
            .iter()
            .all(|v| v.is_empty() || v.len() == n);
        if !lengths_ok {
            self.refused.invalid += 1;
            return false;
        }
        Self::keep(&mut self.joints, &mut self.refused, topic, msg, |m| {
            m.header.stamp
        })
    }

    /// A `sensor_msgs/Imu` received on `topic`.
    pub fn on_imu(&mut self, topic: &str, msg: Imu) -> bool {
        Self::keep(&mut self.imus, &mut self.refused, topic, msg, |m| {
            m.header.stamp
        })
    }

    /// A `nav_msgs/Odometry` received on `topic`.
    pub fn on_odometry(&mut self, topic: &str, msg: Odometry) -> bool {
        Self::keep(&mut self.odoms, &mut self.refused, topic, msg, |m| {
            m.header.stamp
        })
    }

    /// A `geometry_msgs/PointStamped` received on `topic`.
    pub fn on_point(&mut self, topic: &str, msg: PointStamped) -> bool {
        Self::keep(&mut self.points, &mut self.refused, topic, msg, |m| {
            m.header.stamp
        })
    }

    /// A `std_msgs/Float64MultiArray` received on `topic` (it has no stamp: the newest wins).
    pub fn on_array(&mut self, topic: &str, msg: Float64MultiArray) -> bool {
        self.arrays.insert(topic.to_string(), msg);
        true
    }

    /// A `/tf` (`is_static` false) or `/tf_static` message; returns the transforms taken.
    pub fn on_tf(&mut self, msg: &TFMessage, is_static: bool) -> usize {
        self.frames.insert(msg, is_static)
    }

    /// The command sent this step, in action units (the `action_history` terms read it).
    ///
    /// # Errors
    /// [`RobotError::Action`] for a wrong length.
    pub fn sent(&mut self, action: &[f64]) -> Result<(), RobotError> {
        if action.len() != self.action_dim {
            return Err(RobotError::Action(format!(
                "{} values, the policy has {}",
                action.len(),
                self.action_dim
            )));
        }
        self.history.push_front(action.to_vec());
        let longest = self
            .file
            .terms()
            .filter_map(|t| match t.source {
                Source::ActionHistory { length } => Some(length),
                _ => None,
            })
            .max()
            .unwrap_or(0);
        self.history.truncate(longest);
        Ok(())
    }

    /// A new episode: no action history, no previous pose for the velocities.
    pub fn reset(&mut self) {
        self.history.clear();
        for s in &mut self.states {
            s.previous = None;
        }
    }

    /// Whether every stamped source has delivered a message of `stamp` or later: the robot
    /// has published all of the step that a message stamped `stamp` (the pacing topic's)
    /// belongs to. DDS orders messages per topic, not across them, so a step is assembled
    /// once the others have caught up with its pacing message (or a deadline passed: the
    /// caller's choice). Unstamped sources (arrays, the action history) do not wait.
    pub fn caught_up(&self, stamp: Time) -> bool {
        self.file
            .terms()
            .enumerate()
            .all(|(index, term)| match self.raw(term, index) {
                Ok(raw) => raw.stamp.is_none_or(|s| s >= stamp),
                Err(_) => false,
            })
    }

    /// The input of this control step at time `now` (for `robot.max_age`).
    ///
    /// # Errors
    /// [`RobotError::NotReady`] naming the first term whose source has not delivered what it
    /// needs, [`RobotError::Stale`] for one older than `robot.max_age`.
    pub fn assemble(&mut self, now: Time) -> Result<Inputs, RobotError> {
        let mut parts: [Vec<f64>; 5] = Default::default();
        // Compute every term before updating any finite-difference state, so a term that is
        // not ready leaves the others' previous poses untouched.
        let mut updates = Vec::new();
        for (index, (part, term)) in self.file.terms_by_part().enumerate() {
            let Raw {
                values: raw,
                stamp,
                pose,
            } = self.raw(term, index)?;
            if let (Some(max_age), Some(stamp)) = (self.file.max_age, stamp) {
                let age = (now.as_nanos() as f64 - stamp.as_nanos() as f64) * 1e-9;
                if age > max_age {
                    return Err(RobotError::Stale {
                        term: term.name.clone(),
                        age,
                        max_age,
                    });
                }
            }
            parts[part].extend(apply(term, &raw));
            if let Some(pose) = pose {
                updates.push((index, pose));
            }
        }
        for (index, pose) in updates {
            self.states[index].previous = Some(pose);
        }
        let [observation, achieved_goal, desired_goal, reward, terminated] = parts;
        Ok(Inputs {
            observation,
            achieved_goal,
            desired_goal,
            reward: reward.first().copied(),
            terminated: terminated.first().is_some_and(|&v| v > 0.5),
        })
    }

    /// A term's raw values from the newest messages.
    fn raw(&self, term: &Term, index: usize) -> Result<Raw, RobotError> {
        let not_ready = |message: String| RobotError::NotReady {
            term: term.name.clone(),
            message,
        };
        let never = |topic: &str, ty: &str| not_ready(format!("no {ty} received on `{topic}`"));
        match &term.source {
            Source::Joints {
                topic,
                joints,
                field,
            } => {
                let msg = self
                    .joints
                    .get(topic)
                    .ok_or_else(|| never(topic, "JointState"))?;
                let raw = joint_values(msg, joints, *field)
                    .map_err(|m| not_ready(format!("{m} (JointState on `{topic}`)")))?;
                Ok(Raw::stamped(raw, msg.header.stamp))
            }
            Source::Imu { topic, quantity } => {
                let msg = self.imus.get(topic).ok_or_else(|| never(topic, "Imu"))?;
                let q = &msg.orientation;
                let rotation =
                    UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q.w, q.x, q.y, q.z));
                let v = |v: &egtqc_msgs::scene::Vector3| vec![v.x, v.y, v.z];
                let raw = match quantity {
                    ImuQuantity::Orientation => row_major(rotation.to_rotation_matrix().matrix()),
                    ImuQuantity::Gravity => {
                        let g = rotation.inverse() * Vector3::new(0.0, 0.0, -1.0);
                        g.iter().copied().collect()
                    }
                    ImuQuantity::AngularVelocity => v(&msg.angular_velocity),
                    ImuQuantity::LinearAcceleration => v(&msg.linear_acceleration),
                };
                Ok(Raw::stamped(raw, msg.header.stamp))
            }
            Source::Frame {
                frame,
                parent,
                quantity,
            } => {
                let (pose, stamp) = self
                    .frames
                    .lookup(frame, parent)
                    .map_err(|e| not_ready(e.to_string()))?;
                let raw = frame_values(&pose, *quantity, self.states[index].previous, self.period);
                let keep = matches!(
                    quantity,
                    FrameQuantity::LinearVelocity | FrameQuantity::AngularVelocity
                );
                Ok(Raw {
                    values: raw,
                    stamp,
                    pose: keep.then_some(pose),
                })
            }
            Source::FrameOffset {
                frame,
                origin,
                parent,
                quantity,
            } => {
                let lookup = |f: &str| {
                    self.frames
                        .lookup(f, parent)
                        .map_err(|e| not_ready(e.to_string()))
                };
                let ((to, a), (from, b)) = (lookup(frame)?, lookup(origin)?);
                let d = to.translation.vector - from.translation.vector;
                let stamp = match (a, b) {
                    (Some(a), Some(b)) => Some(a.min(b)),
                    (a, b) => a.or(b),
                };
                let (values, pose) = match quantity {
                    OffsetQuantity::Offset => (d, None),
                    OffsetQuantity::Velocity => {
                        let previous = self.states[index].previous;
                        let rate = previous.map_or_else(Vector3::zeros, |p| {
                            (d - p.translation.vector) / self.period
                        });
                        (rate, Some(Isometry3::translation(d.x, d.y, d.z)))
                    }
                };
                Ok(Raw {
                    values: values.iter().copied().collect(),
                    stamp,
                    pose,
                })
            }
            Source::Odometry {
                topic,
                quantity,
                in_parent,
            } => {
                let msg = self
                    .odoms
                    .get(topic)
                    .ok_or_else(|| never(topic, "Odometry"))?;
                Ok(Raw::stamped(
                    odom_values(msg, *quantity, *in_parent),
                    msg.header.stamp,
                ))
            }
            Source::Point { topic } => {
                let msg = self
                    .points
                    .get(topic)
                    .ok_or_else(|| never(topic, "PointStamped"))?;
                let p = &msg.point;
                Ok(Raw::stamped(vec![p.x, p.y, p.z], msg.header.stamp))
            }
            Source::Array { topic, size } => {
                let msg = self
                    .arrays
                    .get(topic)
                    .ok_or_else(|| never(topic, "Float64MultiArray"))?;
                if msg.data.len() != *size {
                    return Err(not_ready(format!(
                        "the array on `{topic}` has {} values, the term {size}",
                        msg.data.len()
                    )));
                }
                Ok(Raw::unstamped(msg.data.clone()))
            }
            Source::ActionHistory { length } => {
                let mut raw = Vec::with_capacity(length * self.action_dim);
                for k in 0..*length {
                    match self.history.get(k) {
                        Some(a) => raw.extend_from_slice(a),
                        None => raw.extend(std::iter::repeat_n(0.0, self.action_dim)),
                    }
                }
                Ok(Raw::unstamped(raw))
            }
        }
    }
}

/// A quantity of an odometry message; velocities rotated into the parent's axes on request.
fn odom_values(msg: &Odometry, quantity: OdomQuantity, in_parent: bool) -> Vec<f64> {
    let (p, t) = (&msg.pose.pose, &msg.twist.twist);
    let q = &p.orientation;
    let body = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q.w, q.x, q.y, q.z));
    let velocity = |v: &egtqc_msgs::scene::Vector3| {
        let v = Vector3::new(v.x, v.y, v.z);
        let v = if in_parent { body * v } else { v };
        v.iter().copied().collect()
    };
    match quantity {
        OdomQuantity::Position => vec![p.position.x, p.position.y, p.position.z],
        OdomQuantity::Orientation => vec![q.x, q.y, q.z, q.w],
        OdomQuantity::LinearVelocity => velocity(&t.linear),
        OdomQuantity::AngularVelocity => velocity(&t.angular),
    }
}

/// The named joints' values of one field, in the term's order.
fn joint_values(
    msg: &JointState,
    joints: &[String],
    field: JointField,
) -> Result<Vec<f64>, String> {
    let values = match field {
        JointField::Position => &msg.position,
        JointField::Velocity => &msg.velocity,
        JointField::Effort => &msg.effort,
    };
    joints
        .iter()
        .map(|j| {
            let at = msg
                .name
                .iter()
                .position(|n| n == j)
                .ok_or_else(|| format!("joint `{j}` is not in the message"))?;
            values
                .get(at)
                .copied()
                .ok_or_else(|| format!("the message has no {field:?} values"))
        })
        .collect()
}

/// `indices`, the function, then `(raw - offset) * scale`.
fn apply(term: &Term, raw: &[f64]) -> Vec<f64> {
    let mut kept: Vec<f64> = match &term.indices {
        Some(ix) => ix.iter().map(|&i| raw[i]).collect(),
        None => raw.to_vec(),
    };
    if term.function == Function::Log1p {
        kept.iter_mut().for_each(|x| *x = x.ln_1p());
    }
    let at = |v: &[f64], i: usize| if v.len() == 1 { v[0] } else { v[i] };
    kept.iter()
        .enumerate()
        .map(|(i, x)| (x - at(&term.offset, i)) * at(&term.scale, i))
        .collect()
}

fn row_major(m: &Matrix3<f64>) -> Vec<f64> {
    (0..3)
        .flat_map(|r| (0..3).map(move |c| m[(r, c)]))
        .collect()
}

/// The values of a pose quantity; velocities from the previous step's pose (zero without one).
fn frame_values(
    pose: &Isometry3<f64>,
    quantity: FrameQuantity,
    previous: Option<Isometry3<f64>>,
    period: f64,
) -> Vec<f64> {
    let rotation = pose.rotation.to_rotation_matrix();
    match quantity {
        FrameQuantity::Position => pose.translation.vector.iter().copied().collect(),
        FrameQuantity::Rotation => row_major(rotation.matrix()),
        FrameQuantity::Quaternion => {
            let q = pose.rotation.quaternion();
            let sign = if q.w < 0.0 { -1.0 } else { 1.0 };
            vec![sign * q.i, sign * q.j, sign * q.k, sign * q.w]
        }
        FrameQuantity::Euler => euler_xyz(&rotation),
        FrameQuantity::LinearVelocity => match previous {
            Some(p) => ((pose.translation.vector - p.translation.vector) / period)
                .iter()
                .copied()
                .collect(),
            None => vec![0.0; 3],
        },
        FrameQuantity::AngularVelocity => match previous {
            Some(p) => {
                let delta = pose.rotation * p.rotation.inverse();
                (delta.scaled_axis() / period).iter().copied().collect()
            }
            None => vec![0.0; 3],
        },
    }
}

/// Euler angles as gymnasium-robotics' `rotations.mat2euler` computes them (the same formula
/// as `egtqc_tasks::fetch::mat2euler`, which is checked against rotations.py), so a Fetch
/// object's rotation term matches the task's.
fn euler_xyz(r: &Rotation3<f64>) -> Vec<f64> {
    let m = r.matrix();
    let cy = (m[(2, 2)] * m[(2, 2)] + m[(1, 2)] * m[(1, 2)]).sqrt();
    let y = -(-m[(0, 2)]).atan2(cy);
    if cy > 4.0 * f64::EPSILON {
        vec![-m[(1, 2)].atan2(m[(2, 2)]), y, -m[(0, 1)].atan2(m[(0, 0)])]
    } else {
        vec![0.0, y, -(-m[(1, 0)]).atan2(m[(1, 1)])]
    }
}

impl RobotFile {
    /// Every term, observation first, then achieved and desired goal, then the reward and
    /// the terminal flag.
    pub fn terms(&self) -> impl Iterator<Item = &Term> {
        self.terms_by_part().map(|(_, t)| t)
    }

    /// Every term with the index of its part (0 observation, 1 achieved, 2 desired goal,
    /// 3 reward, 4 terminated).
    fn terms_by_part(&self) -> impl Iterator<Item = (usize, &Term)> {
        fn part(i: usize, terms: &[Term]) -> impl Iterator<Item = (usize, &Term)> {
            terms.iter().map(move |t| (i, t))
        }
        part(0, &self.observation)
            .chain(part(1, &self.achieved_goal))
            .chain(part(2, &self.desired_goal))
            .chain(part(3, &self.reward))
            .chain(part(4, &self.terminated))
    }
}
