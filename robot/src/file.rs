//! The robot file: which standard messages make the policy's input, in the checkpoint's order,
//! and which controllers take its output.
//!
//! It is a ROS 2 params file (`--params-file robot.yaml` on the policy node), so every value is
//! a parameter under `robot.`, laid out the way ros2_control configures its controllers: lists
//! of names, then one table per name.
//!
//! ```yaml
//! egtqc_policy:
//!   ros__parameters:
//!     robot:
//!       observation: [joint_pos, joint_vel, gravity, last_actions]
//!       outputs: [legs]
//!       joint_pos:
//!         type: joint_position          # from sensor_msgs/JointState on `topic`
//!         joints: [hip, knee, ankle]    # any order or subset of the message's names
//!         offset: [0.0, -0.3, 0.0]      # value = (raw - offset) * scale
//!       joint_vel: {type: joint_velocity, joints: [hip, knee, ankle], scale: 0.1}
//!       gravity: {type: imu_gravity, topic: /imu}
//!       last_actions: {type: action_history, length: 2}
//!       legs:
//!         type: forward_command          # std_msgs/Float64MultiArray
//!         controller: leg_controller     # -> /leg_controller/commands
//!         joints: [hip, knee, ankle]     # action order; `controller_joints` reorders
//!         scale: 0.5                     # command = action * scale + offset
//! ```
//!
//! Goal tasks list `achieved_goal` and `desired_goal` terms as well. A task without a goal
//! rule learns online only from a reward the robot side publishes: `reward: [task_reward]`
//! names one term of one value (e.g. `task_reward: {type: array, topic: /reward}`), the
//! reward of the step that led to the observation (a goal task's reward is its goal rule's,
//! and a `reward` list there is an error). Where the robot side decides that an episode ended
//! in a terminal state (a fall, a dropped object), `terminated: [fallen]` names a one-value
//! term read as true above 0.5: the observation is the episode's last, and the next one the
//! first of a new episode (the robot resets itself, as at the time limit; a robot that holds
//! until it is reset names its `std_srvs/Trigger` service in `robot.reset`, and the node ends
//! the episodes, [`ResetService`]). Every term takes
//! `indices` (which components of its source to keep, before scale and offset), `scale` and
//! `offset` (one value, or one per kept component). A gamepad that takes over is
//! `robot.intervention` ([`crate::intervention`]). [`SourceKind::NAMES`] lists the term types;
//! an unknown key anywhere under `robot.` is an error that names it, so a typo never passes
//! as a default.

use std::cell::RefCell;
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use egtqc_launch::ParamValue;

use crate::error::RobotError;
use crate::intervention::{self, Intervention};

/// A parsed robot file.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotFile {
    /// Terms of the observation, in order.
    pub observation: Vec<Term>,
    /// Terms of the achieved goal (goal tasks; empty otherwise).
    pub achieved_goal: Vec<Term>,
    /// Terms of the desired goal (goal tasks; empty otherwise).
    pub desired_goal: Vec<Term>,
    /// The step's reward: one term of one value, or none (tasks without a goal rule).
    pub reward: Vec<Term>,
    /// Whether the step ended the episode in a terminal state: one term of one value (> 0.5:
    /// terminal), or none (episodes end at the time limit only).
    pub terminated: Vec<Term>,
    /// Where the action goes, consuming its components in order.
    pub outputs: Vec<Output>,
    /// Inputs whose newest message is older than this many seconds are refused (none: no
    /// limit).
    pub max_age: Option<f64>,
    /// A gamepad that takes over the commands (`robot.intervention`; none: only
    /// `~/intervention`).
    pub intervention: Option<Intervention>,
    /// The robot's reset service (`robot.reset`): episodes end on the node's side, which
    /// asks the robot to reset instead of the robot resetting itself (none: the robot resets
    /// itself at the time limit or a terminal state).
    pub reset: Option<ResetService>,
}

/// A robot that holds at an episode's end until it is asked to reset (`robot.reset`): a
/// `std_srvs/Trigger` service that puts it in the next episode's initial state, as a real
/// robot's task node (or a human with the robot's reset routine) does between episodes.
///
/// With it, an episode ends on the node's side: after `max_episode_steps` commands, or at an
/// observation the `terminated` term marks, the node sends no command for that observation
/// (it is the episode's last, observed as in simulation), calls the service, takes no step
/// until it answers, and opens the next episode with the first pacing message that arrives
/// after the answer. The robot publishes its new state after answering.
#[derive(Debug, Clone, PartialEq)]
pub struct ResetService {
    /// The service's name (e.g. `/sim_bridge/reset`).
    pub service: String,
    /// Seconds to wait for an answer before asking again.
    pub timeout: f64,
}

/// [`ResetService::timeout`] when the file leaves it out.
pub const DEFAULT_RESET_TIMEOUT: f64 = 5.0;

/// One input term: a source, the components kept, and an affine map.
#[derive(Debug, Clone, PartialEq)]
pub struct Term {
    /// Its name in the file (and in errors).
    pub name: String,
    /// Where its raw values come from.
    pub source: Source,
    /// Components of the source kept, in this order (none: all).
    pub indices: Option<Vec<usize>>,
    /// Applied to each kept value before offset and scale.
    pub function: Function,
    /// `(raw - offset) * scale`, one value or one per kept component.
    pub scale: Vec<f64>,
    /// See `scale`.
    pub offset: Vec<f64>,
}

/// An elementwise function of a term's kept values, before offset and scale.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Function {
    /// The value itself.
    #[default]
    Identity,
    /// `ln(1 + x)`: contact forces as DeepMind Control's hopper observes them.
    Log1p,
}

/// Which quantity of a `sensor_msgs/JointState` a joint term reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointField {
    /// `position`.
    Position,
    /// `velocity`.
    Velocity,
    /// `effort`.
    Effort,
}

/// What a term reads from an IMU.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImuQuantity {
    /// The 9 entries of the orientation's rotation matrix, row-major.
    Orientation,
    /// The unit vector of gravity (−z of the fixed frame) in the IMU frame.
    Gravity,
    /// Angular velocity, rad/s.
    AngularVelocity,
    /// Linear acceleration, m/s².
    LinearAcceleration,
}

/// What a term reads from the pose of one frame in another (`/tf` and `/tf_static`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameQuantity {
    /// Position, m.
    Position,
    /// Rotation matrix, 9 entries row-major.
    Rotation,
    /// Quaternion `x, y, z, w` with `w ≥ 0`.
    Quaternion,
    /// Euler angles `x, y, z` of the rotation `Rz·Ry·Rx` (rad), as gymnasium-robotics'
    /// `mat2euler` gives them.
    Euler,
    /// Change of position over the control period, divided by the period (m/s).
    LinearVelocity,
    /// Rotation over the control period as a rotation vector in the parent frame, divided by
    /// the period (rad/s).
    AngularVelocity,
}

/// What a term reads from the vector between two frames (`tf_offset`, `tf_offset_velocity`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OffsetQuantity {
    /// The vector, m.
    Offset,
    /// Its change over the control period, divided by the period (m/s): the velocity of one
    /// frame relative to the other, as Fetch observes an object's (`object_velp − grip_velp`)
    /// where tf carries no velocities.
    Velocity,
}

/// What a term reads from `nav_msgs/Odometry`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OdomQuantity {
    /// Pose position, m.
    Position,
    /// Pose orientation, `x, y, z, w`.
    Orientation,
    /// Twist linear, in the body frame.
    LinearVelocity,
    /// Twist angular, in the body frame.
    AngularVelocity,
}

/// Where a term's raw values come from.
#[derive(Debug, Clone, PartialEq)]
pub enum Source {
    /// Named joints of a `sensor_msgs/JointState` topic.
    Joints {
        /// Topic (default `/joint_states`).
        topic: String,
        /// Joint names, in the term's order.
        joints: Vec<String>,
        /// Which array.
        field: JointField,
    },
    /// A `sensor_msgs/Imu` topic.
    Imu {
        /// Topic (default `/imu`).
        topic: String,
        /// What to read.
        quantity: ImuQuantity,
    },
    /// The pose of `frame` in `parent`, from the tf tree.
    Frame {
        /// The frame placed.
        frame: String,
        /// The frame it is expressed in (default `world`).
        parent: String,
        /// What to read.
        quantity: FrameQuantity,
    },
    /// The position of `frame` minus that of `origin`, in the axes of `parent`, or its
    /// change over the control period.
    FrameOffset {
        /// Where the vector points to.
        frame: String,
        /// Where it starts.
        origin: String,
        /// Whose axes (default `world`).
        parent: String,
        /// The vector or its finite-difference velocity.
        quantity: OffsetQuantity,
    },
    /// A `nav_msgs/Odometry` topic.
    Odometry {
        /// Topic (default `/odom`).
        topic: String,
        /// What to read.
        quantity: OdomQuantity,
        /// Velocities in the parent frame's axes (`expressed_in: parent`) instead of the body
        /// frame's, where Odometry keeps them (`child`, the default).
        in_parent: bool,
    },
    /// A `geometry_msgs/PointStamped` topic (a goal).
    Point {
        /// Topic (default `/goal`).
        topic: String,
    },
    /// A `std_msgs/Float64MultiArray` topic of `size` values (a sensor no standard message
    /// carries, such as foot contacts).
    Array {
        /// Topic.
        topic: String,
        /// How many values it carries.
        size: usize,
    },
    /// The last `length` commands the node sent, newest first, in action units (zeros before
    /// the episode's first).
    ActionHistory {
        /// How many commands.
        length: usize,
    },
}

/// The `type` names of the source kinds, for parsing and for messages.
pub struct SourceKind;

impl SourceKind {
    /// Every term `type`.
    pub const NAMES: [&'static str; 22] = [
        "joint_position",
        "joint_velocity",
        "joint_effort",
        "imu_orientation",
        "imu_gravity",
        "imu_angular_velocity",
        "imu_linear_acceleration",
        "tf_position",
        "tf_rotation",
        "tf_quaternion",
        "tf_euler",
        "tf_linear_velocity",
        "tf_angular_velocity",
        "tf_offset",
        "tf_offset_velocity",
        "odom_position",
        "odom_orientation",
        "odom_linear_velocity",
        "odom_angular_velocity",
        "point",
        "array",
        "action_history",
    ];
}

impl Source {
    /// Its `type` in a robot file (one of [`SourceKind::NAMES`]).
    pub fn type_name(&self) -> &'static str {
        match self {
            Source::Joints { field, .. } => match field {
                JointField::Position => "joint_position",
                JointField::Velocity => "joint_velocity",
                JointField::Effort => "joint_effort",
            },
            Source::Imu { quantity, .. } => match quantity {
                ImuQuantity::Orientation => "imu_orientation",
                ImuQuantity::Gravity => "imu_gravity",
                ImuQuantity::AngularVelocity => "imu_angular_velocity",
                ImuQuantity::LinearAcceleration => "imu_linear_acceleration",
            },
            Source::Frame { quantity, .. } => match quantity {
                FrameQuantity::Position => "tf_position",
                FrameQuantity::Rotation => "tf_rotation",
                FrameQuantity::Quaternion => "tf_quaternion",
                FrameQuantity::Euler => "tf_euler",
                FrameQuantity::LinearVelocity => "tf_linear_velocity",
                FrameQuantity::AngularVelocity => "tf_angular_velocity",
            },
            Source::FrameOffset { quantity, .. } => match quantity {
                OffsetQuantity::Offset => "tf_offset",
                OffsetQuantity::Velocity => "tf_offset_velocity",
            },
            Source::Odometry { quantity, .. } => match quantity {
                OdomQuantity::Position => "odom_position",
                OdomQuantity::Orientation => "odom_orientation",
                OdomQuantity::LinearVelocity => "odom_linear_velocity",
                OdomQuantity::AngularVelocity => "odom_angular_velocity",
            },
            Source::Point { .. } => "point",
            Source::Array { .. } => "array",
            Source::ActionHistory { .. } => "action_history",
        }
    }

    /// What it reads, by name: the joints of a joint term, `[frame, parent]` of a tf term
    /// (`[frame, origin, parent]` for an offset), the topic of the others (none for the action
    /// history).
    pub fn names(&self) -> Vec<String> {
        match self {
            Source::Joints { joints, .. } => joints.clone(),
            Source::Frame { frame, parent, .. } => vec![frame.clone(), parent.clone()],
            Source::FrameOffset {
                frame,
                origin,
                parent,
                ..
            } => vec![frame.clone(), origin.clone(), parent.clone()],
            Source::Imu { topic, .. }
            | Source::Odometry { topic, .. }
            | Source::Point { topic }
            | Source::Array { topic, .. } => vec![topic.clone()],
            Source::ActionHistory { .. } => Vec::new(),
        }
    }

    /// How many raw values it gives, for a policy with `action_dim` action components.
    pub fn width(&self, action_dim: usize) -> usize {
        match self {
            Source::Joints { joints, .. } => joints.len(),
            Source::Imu { quantity, .. } => match quantity {
                ImuQuantity::Orientation => 9,
                _ => 3,
            },
            Source::Frame { quantity, .. } => match quantity {
                FrameQuantity::Rotation => 9,
                FrameQuantity::Quaternion => 4,
                _ => 3,
            },
            Source::FrameOffset { .. } | Source::Point { .. } => 3,
            Source::Odometry { quantity, .. } => match quantity {
                OdomQuantity::Orientation => 4,
                _ => 3,
            },
            Source::Array { size, .. } => *size,
            Source::ActionHistory { length } => length * action_dim,
        }
    }
}

impl Term {
    /// How many values it adds to the input.
    pub fn width(&self, action_dim: usize) -> usize {
        self.indices
            .as_ref()
            .map_or_else(|| self.source.width(action_dim), Vec::len)
    }
}

/// Which command interface of a joint trajectory point the action fills.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TrajectoryInterface {
    /// `positions`.
    Position,
    /// `velocities`.
    Velocity,
}

/// One component of a `geometry_msgs/Twist`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TwistAxis {
    /// `linear.x`.
    LinearX,
    /// `linear.y`.
    LinearY,
    /// `linear.z`.
    LinearZ,
    /// `angular.x`.
    AngularX,
    /// `angular.y`.
    AngularY,
    /// `angular.z`.
    AngularZ,
}

impl TwistAxis {
    /// Its name in a robot file (`linear.x`, …).
    pub fn name(self) -> &'static str {
        Self::NAMES
            .iter()
            .find(|(_, axis)| *axis == self)
            .map_or("", |(name, _)| name)
    }

    const NAMES: [(&'static str, TwistAxis); 6] = [
        ("linear.x", TwistAxis::LinearX),
        ("linear.y", TwistAxis::LinearY),
        ("linear.z", TwistAxis::LinearZ),
        ("angular.x", TwistAxis::AngularX),
        ("angular.y", TwistAxis::AngularY),
        ("angular.z", TwistAxis::AngularZ),
    ];
}

/// What an output publishes.
#[derive(Debug, Clone, PartialEq)]
pub enum OutputKind {
    /// `std_msgs/Float64MultiArray` for a ros2_control forward command controller, its data
    /// in the controller's joint order.
    ForwardCommand {
        /// The controller's joints, in its order (default: the output's `joints`).
        controller_joints: Vec<String>,
    },
    /// `trajectory_msgs/JointTrajectory` with one point reached after one control period.
    JointTrajectory {
        /// Which array of the point.
        interface: TrajectoryInterface,
    },
    /// `geometry_msgs/TwistStamped` (MoveIt Servo).
    Twist {
        /// The components the action fills, in action order.
        axes: Vec<TwistAxis>,
        /// The twist's `header.frame_id`.
        frame_id: String,
    },
}

/// One output: a slice of the action, mapped and published.
#[derive(Debug, Clone, PartialEq)]
pub struct Output {
    /// Its name in the file.
    pub name: String,
    /// Topic it publishes on.
    pub topic: String,
    /// What it publishes.
    pub kind: OutputKind,
    /// The joints the action components drive, in action order (empty for a twist).
    pub joints: Vec<String>,
    /// `command = action * scale + offset`, one value or one per component.
    pub scale: Vec<f64>,
    /// See `scale`.
    pub offset: Vec<f64>,
}

impl Output {
    /// What each of its action components commands, in action order: the joints, or a
    /// twist's axes.
    pub fn component_names(&self) -> Vec<String> {
        match &self.kind {
            OutputKind::Twist { axes, .. } => axes.iter().map(|a| a.name().to_string()).collect(),
            _ => self.joints.clone(),
        }
    }

    /// How many action components it takes.
    pub fn width(&self) -> usize {
        match &self.kind {
            OutputKind::Twist { axes, .. } => axes.len(),
            _ => self.joints.len(),
        }
    }
}

/// The keys under `robot.` that are lists of names, not term names.
const LISTS: [&str; 6] = [
    "observation",
    "achieved_goal",
    "desired_goal",
    "reward",
    "terminated",
    "outputs",
];

/// The keys under `robot.` that are settings of the whole file, not term names.
const TABLES: [&str; 3] = ["max_age", "intervention", "reset"];

/// The node name the examples use; a params file for another name works through
/// [`RobotFile::from_params`].
pub const DEFAULT_NODE: &str = "/egtqc_policy";

/// Parameters under `robot.`, with the keys read so far (to report the ones nobody read).
struct Params<'a> {
    all: &'a BTreeMap<String, ParamValue>,
    /// Every key asked for, present or not (the hint for a typo lists a table's keys).
    asked: RefCell<BTreeSet<String>>,
}

impl<'a> Params<'a> {
    fn get(&self, key: &str) -> Option<&'a ParamValue> {
        self.asked.borrow_mut().insert(key.to_string());
        self.all.get(key)
    }

    fn string(&self, key: &str) -> Result<Option<String>, RobotError> {
        match self.get(key) {
            None => Ok(None),
            Some(ParamValue::String(s)) if !s.is_empty() => Ok(Some(s.clone())),
            Some(other) => Err(wrong(key, "a non-empty string", other)),
        }
    }

    fn string_or(&self, key: &str, default: &str) -> Result<String, RobotError> {
        Ok(self.string(key)?.unwrap_or_else(|| default.to_string()))
    }

    fn required(&self, key: &str, hint: &str) -> Result<String, RobotError> {
        self.string(key)?.ok_or_else(|| RobotError::Missing {
            key: key.to_string(),
            hint: hint.to_string(),
        })
    }

    fn names(&self, key: &str) -> Result<Vec<String>, RobotError> {
        match self.get(key) {
            None => Ok(Vec::new()),
            Some(ParamValue::StringArray(v)) => Ok(v.clone()),
            Some(ParamValue::String(s)) => Ok(vec![s.clone()]),
            Some(other) => Err(wrong(key, "a string array", other)),
        }
    }

    fn numbers(&self, key: &str, default: f64) -> Result<Vec<f64>, RobotError> {
        match self.get(key) {
            None => Ok(vec![default]),
            Some(ParamValue::Double(x)) => Ok(vec![*x]),
            Some(ParamValue::Integer(x)) => Ok(vec![*x as f64]),
            Some(ParamValue::DoubleArray(v)) => Ok(v.clone()),
            Some(ParamValue::IntegerArray(v)) => Ok(v.iter().map(|&x| x as f64).collect()),
            Some(other) => Err(wrong(key, "a number or a number array", other)),
        }
        .and_then(|v| {
            if v.iter().all(|x| x.is_finite()) {
                Ok(v)
            } else {
                Err(invalid(key, "values must be finite".into()))
            }
        })
    }

    fn count(&self, key: &str) -> Result<Option<usize>, RobotError> {
        match self.get(key) {
            None => Ok(None),
            Some(ParamValue::Integer(n)) if *n > 0 => Ok(Some(*n as usize)),
            Some(ParamValue::Integer(_)) => Err(invalid(key, "must be at least 1".into())),
            Some(other) => Err(wrong(key, "an integer", other)),
        }
    }

    fn indices(&self, key: &str) -> Result<Option<Vec<usize>>, RobotError> {
        match self.get(key) {
            None => Ok(None),
            Some(ParamValue::IntegerArray(v)) => v
                .iter()
                .map(|&i| usize::try_from(i).map_err(|_| invalid(key, format!("{i} < 0"))))
                .collect::<Result<Vec<_>, _>>()
                .map(Some),
            Some(ParamValue::Integer(i)) if *i >= 0 => Ok(Some(vec![*i as usize])),
            Some(other) => Err(wrong(key, "an integer array", other)),
        }
    }
}

fn wrong(key: &str, expected: &'static str, found: &ParamValue) -> RobotError {
    RobotError::WrongType {
        key: key.to_string(),
        expected,
        found: found.type_name(),
    }
}

fn invalid(key: &str, message: String) -> RobotError {
    RobotError::Invalid {
        key: key.to_string(),
        message,
    }
}

impl RobotFile {
    /// Reads the robot file from a params file, taking the parameters of `node` (a fully
    /// qualified name such as [`DEFAULT_NODE`]; entries for `/**` and wildcards apply too).
    ///
    /// # Errors
    /// [`RobotError::File`] when the file is not a params file; see [`RobotFile::from_params`].
    pub fn load(path: &Path, node: &str) -> Result<Self, RobotError> {
        let found = egtqc_launch::ros_args::load_params_file(path)
            .map_err(|e| RobotError::File(e.to_string()))?;
        let mut params = BTreeMap::new();
        for (pattern, values) in found {
            if egtqc_launch::ros_args::node_pattern_matches(&pattern, node) {
                params.extend(values);
            }
        }
        Self::from_params(&params)
    }

    /// Builds the robot file from a node's parameters (dotted names, as ROS flattens a params
    /// file); keys outside `robot.` are ignored, every key inside it must be read by a term
    /// or output.
    ///
    /// # Errors
    /// The first problem found, naming its key ([`RobotError`]).
    pub fn from_params(all: &BTreeMap<String, ParamValue>) -> Result<Self, RobotError> {
        let params = Params {
            all,
            asked: RefCell::new(BTreeSet::new()),
        };
        let list = |part: &str| -> Result<Vec<String>, RobotError> {
            let names = params.names(&format!("robot.{part}"))?;
            for name in &names {
                if LISTS.contains(&name.as_str())
                    || TABLES.contains(&name.as_str())
                    || name.contains('.')
                    || name.is_empty()
                {
                    return Err(invalid(
                        &format!("robot.{part}"),
                        format!("`{name}` cannot name a term (reserved or has a `.`)"),
                    ));
                }
            }
            Ok(names)
        };
        let terms = |part: &str| -> Result<Vec<Term>, RobotError> {
            list(part)?.iter().map(|n| term(&params, n)).collect()
        };
        let observation = terms("observation")?;
        if observation.is_empty() {
            return Err(RobotError::Missing {
                key: "robot.observation".into(),
                hint: ": list the observation's terms, in the checkpoint's order".into(),
            });
        }
        let achieved_goal = terms("achieved_goal")?;
        let desired_goal = terms("desired_goal")?;
        let reward = terms("reward")?;
        let terminated = terms("terminated")?;
        for (part, list) in [("reward", &reward), ("terminated", &terminated)] {
            if list.len() > 1 {
                return Err(invalid(
                    &format!("robot.{part}"),
                    format!("one term gives the {part}, {} are listed", list.len()),
                ));
            }
        }
        let outputs = list("outputs")?
            .iter()
            .map(|n| output(&params, n))
            .collect::<Result<Vec<_>, _>>()?;
        let max_age = match params.get("robot.max_age") {
            None => None,
            Some(ParamValue::Double(x)) if *x > 0.0 => Some(*x),
            Some(ParamValue::Integer(x)) if *x > 0 => Some(*x as f64),
            Some(other) => return Err(wrong("robot.max_age", "a positive number", other)),
        };
        let intervention = parse_intervention(&params)?;
        let reset = parse_reset(&params)?;
        let asked = params.asked.borrow();
        if let Some(key) = all
            .keys()
            .find(|k| k.starts_with("robot.") && !asked.contains(*k))
        {
            return Err(unknown_key(key, &asked));
        }
        Ok(Self {
            observation,
            achieved_goal,
            desired_goal,
            reward,
            terminated,
            outputs,
            max_age,
            intervention,
            reset,
        })
    }

    /// Checks that the terms add up to the policy's sizes, naming each term's width when not.
    ///
    /// # Errors
    /// [`RobotError::Size`] for the first part that does not add up.
    pub fn check_sizes(
        &self,
        observation: usize,
        goal: usize,
        action: usize,
    ) -> Result<(), RobotError> {
        let one = |terms: &[Term]| usize::from(!terms.is_empty());
        let parts: [(&'static str, &[Term], usize); 5] = [
            ("observation", &self.observation, observation),
            ("achieved_goal", &self.achieved_goal, goal),
            ("desired_goal", &self.desired_goal, goal),
            ("reward", &self.reward, one(&self.reward)),
            ("terminated", &self.terminated, one(&self.terminated)),
        ];
        for (part, terms, expected) in parts {
            let found: usize = terms.iter().map(|t| t.width(action)).sum();
            if found != expected {
                let list = terms
                    .iter()
                    .map(|t| format!("{} ({})", t.name, t.width(action)))
                    .collect::<Vec<_>>();
                return Err(RobotError::Size {
                    part,
                    expected,
                    found,
                    terms: if list.is_empty() {
                        "none listed".into()
                    } else {
                        list.join(", ")
                    },
                });
            }
        }
        if let Some(i) = &self.intervention {
            if i.width() != action {
                return Err(RobotError::Size {
                    part: "intervention",
                    expected: action,
                    found: i.width(),
                    terms: format!("robot.intervention.axes maps {} axes", i.width()),
                });
            }
        }
        let found: usize = self.outputs.iter().map(Output::width).sum();
        if !self.outputs.is_empty() && found != action {
            let list = self
                .outputs
                .iter()
                .map(|o| format!("{} ({})", o.name, o.width()))
                .collect::<Vec<_>>();
            return Err(RobotError::Size {
                part: "action",
                expected: action,
                found,
                terms: list.join(", "),
            });
        }
        Ok(())
    }
}

/// `robot.intervention`, if the file has one (any of its keys present).
fn parse_intervention(params: &Params) -> Result<Option<Intervention>, RobotError> {
    let key = |k: &str| format!("robot.intervention.{k}");
    let present = ["topic", "axes", "scale", "offset", "enable_button"]
        .iter()
        .any(|k| params.all.contains_key(&key(k)));
    if !present {
        return Ok(None);
    }
    let axes = params
        .indices(&key("axes"))?
        .ok_or_else(|| RobotError::Missing {
            key: key("axes"),
            hint: ": the Joy axis of each action component, in action order".into(),
        })?;
    if axes.is_empty() {
        return Err(invalid(&key("axes"), "map at least one axis".into()));
    }
    let per_axis = |k: &str, default: f64| -> Result<Vec<f64>, RobotError> {
        let v = params.numbers(&key(k), default)?;
        if v.len() == 1 || v.len() == axes.len() {
            Ok(v)
        } else {
            Err(invalid(
                &key(k),
                format!(
                    "{} values for {} axes: give one, or one per axis",
                    v.len(),
                    axes.len()
                ),
            ))
        }
    };
    let enable_button = match params.indices(&key("enable_button"))? {
        None => None,
        Some(v) if v.len() == 1 => Some(v[0]),
        Some(_) => return Err(invalid(&key("enable_button"), "one button index".into())),
    };
    Ok(Some(Intervention {
        topic: params.string_or(&key("topic"), intervention::DEFAULT_TOPIC)?,
        scale: per_axis("scale", 1.0)?,
        offset: per_axis("offset", 0.0)?,
        axes,
        enable_button,
    }))
}

/// `robot.reset`, if the file has one (any of its keys present).
fn parse_reset(params: &Params) -> Result<Option<ResetService>, RobotError> {
    let key = |k: &str| format!("robot.reset.{k}");
    if !["service", "timeout"]
        .iter()
        .any(|k| params.all.contains_key(&key(k)))
    {
        return Ok(None);
    }
    let service = params.required(
        &key("service"),
        ": the robot's std_srvs/Trigger reset service, e.g. /sim_bridge/reset",
    )?;
    if !service.starts_with('/') || service.len() < 2 || service.contains(char::is_whitespace) {
        return Err(invalid(
            &key("service"),
            format!("`{service}` is not a fully qualified service name (`/name`)"),
        ));
    }
    let timeout = match params.get(&key("timeout")) {
        None => DEFAULT_RESET_TIMEOUT,
        Some(ParamValue::Double(x)) if x.is_finite() && *x > 0.0 => *x,
        Some(ParamValue::Integer(x)) if *x > 0 => *x as f64,
        Some(other) => {
            return Err(wrong(
                &key("timeout"),
                "a positive number of seconds",
                other,
            ))
        }
    };
    Ok(Some(ResetService { service, timeout }))
}

/// The keys of the same table, as a hint for a typo.
fn unknown_key(key: &str, asked: &BTreeSet<String>) -> RobotError {
    let (prefix, last) = key.rsplit_once('.').unwrap_or(("", key));
    let siblings: Vec<&str> = asked
        .iter()
        .filter_map(|k| k.rsplit_once('.'))
        .filter(|(p, _)| *p == prefix)
        .map(|(_, l)| l)
        .collect();
    let hint = if siblings.is_empty() {
        String::new()
    } else {
        format!(" (`{last}`; this table reads {})", siblings.join(", "))
    };
    RobotError::UnknownKey {
        key: key.to_string(),
        hint,
    }
}

fn term(params: &Params, name: &str) -> Result<Term, RobotError> {
    let key = |k: &str| format!("robot.{name}.{k}");
    let kind = params.required(
        &key("type"),
        &format!(": one of {}", SourceKind::NAMES.join(", ")),
    )?;
    let source = source(params, name, &kind)?;
    let indices = params.indices(&key("indices"))?;
    let action_free_width = source.width(1);
    if let (Some(ix), false) = (&indices, matches!(source, Source::ActionHistory { .. })) {
        if let Some(bad) = ix.iter().find(|&&i| i >= action_free_width) {
            return Err(invalid(
                &key("indices"),
                format!("{bad} is past the {action_free_width} values of a {kind} term"),
            ));
        }
    }
    let function = match params.string(&key("function"))?.as_deref() {
        None | Some("identity") => Function::Identity,
        Some("log1p") => Function::Log1p,
        Some(other) => {
            return Err(invalid(
                &key("function"),
                format!("`{other}`: identity or log1p"),
            ))
        }
    };
    let term = Term {
        name: name.to_string(),
        function,
        scale: params.numbers(&key("scale"), 1.0)?,
        offset: params.numbers(&key("offset"), 0.0)?,
        source,
        indices,
    };
    Ok(term)
}

fn source(params: &Params, name: &str, kind: &str) -> Result<Source, RobotError> {
    let key = |k: &str| format!("robot.{name}.{k}");
    let frame = |quantity| -> Result<Source, RobotError> {
        Ok(Source::Frame {
            frame: params.required(&key("frame"), ": the tf frame this term reads")?,
            parent: params.string_or(&key("parent"), "world")?,
            quantity,
        })
    };
    let offset = |quantity| -> Result<Source, RobotError> {
        Ok(Source::FrameOffset {
            frame: params.required(&key("frame"), ": where the vector points to")?,
            origin: params.required(&key("origin"), ": where the vector starts")?,
            parent: params.string_or(&key("parent"), "world")?,
            quantity,
        })
    };
    let joints = |field| -> Result<Source, RobotError> {
        let joints = params.names(&key("joints"))?;
        if joints.is_empty() {
            return Err(RobotError::Missing {
                key: key("joints"),
                hint: ": the joint names, in the term's order".into(),
            });
        }
        Ok(Source::Joints {
            topic: params.string_or(&key("topic"), "/joint_states")?,
            joints,
            field,
        })
    };
    let imu = |quantity| -> Result<Source, RobotError> {
        Ok(Source::Imu {
            topic: params.string_or(&key("topic"), "/imu")?,
            quantity,
        })
    };
    let odom = |quantity| -> Result<Source, RobotError> {
        let velocity = matches!(
            quantity,
            OdomQuantity::LinearVelocity | OdomQuantity::AngularVelocity
        );
        let in_parent = if velocity {
            match params.string_or(&key("expressed_in"), "child")?.as_str() {
                "child" => false,
                "parent" => true,
                other => {
                    return Err(invalid(
                        &key("expressed_in"),
                        format!("`{other}`: child (the body frame) or parent"),
                    ))
                }
            }
        } else {
            false
        };
        Ok(Source::Odometry {
            topic: params.string_or(&key("topic"), "/odom")?,
            quantity,
            in_parent,
        })
    };
    match kind {
        "joint_position" => joints(JointField::Position),
        "joint_velocity" => joints(JointField::Velocity),
        "joint_effort" => joints(JointField::Effort),
        "imu_orientation" => imu(ImuQuantity::Orientation),
        "imu_gravity" => imu(ImuQuantity::Gravity),
        "imu_angular_velocity" => imu(ImuQuantity::AngularVelocity),
        "imu_linear_acceleration" => imu(ImuQuantity::LinearAcceleration),
        "tf_position" => frame(FrameQuantity::Position),
        "tf_rotation" => frame(FrameQuantity::Rotation),
        "tf_quaternion" => frame(FrameQuantity::Quaternion),
        "tf_euler" => frame(FrameQuantity::Euler),
        "tf_linear_velocity" => frame(FrameQuantity::LinearVelocity),
        "tf_angular_velocity" => frame(FrameQuantity::AngularVelocity),
        "tf_offset" => offset(OffsetQuantity::Offset),
        "tf_offset_velocity" => offset(OffsetQuantity::Velocity),
        "odom_position" => odom(OdomQuantity::Position),
        "odom_orientation" => odom(OdomQuantity::Orientation),
        "odom_linear_velocity" => odom(OdomQuantity::LinearVelocity),
        "odom_angular_velocity" => odom(OdomQuantity::AngularVelocity),
        "point" => Ok(Source::Point {
            topic: params.string_or(&key("topic"), "/goal")?,
        }),
        "array" => Ok(Source::Array {
            topic: params.required(&key("topic"), ": the Float64MultiArray topic")?,
            size: params
                .count(&key("size"))?
                .ok_or_else(|| RobotError::Missing {
                    key: key("size"),
                    hint: ": how many values the array carries".into(),
                })?,
        }),
        "action_history" => Ok(Source::ActionHistory {
            length: params
                .count(&key("length"))?
                .ok_or_else(|| RobotError::Missing {
                    key: key("length"),
                    hint: ": how many past commands".into(),
                })?,
        }),
        other => Err(invalid(
            &key("type"),
            format!(
                "unknown term type `{other}`; one of {}",
                SourceKind::NAMES.join(", ")
            ),
        )),
    }
}

fn output(params: &Params, name: &str) -> Result<Output, RobotError> {
    let key = |k: &str| format!("robot.{name}.{k}");
    let kind = params.required(&key("type"), ": forward_command, joint_trajectory or twist")?;
    let controller = params.string(&key("controller"))?;
    let topic_for = |suffix: &str| -> Result<String, RobotError> {
        match (params.string(&key("topic"))?, &controller) {
            (Some(topic), _) => Ok(topic),
            (None, Some(c)) => Ok(format!("/{c}/{suffix}")),
            (None, None) => Err(RobotError::Missing {
                key: key("controller"),
                hint: " (or `topic`): where the commands go".into(),
            }),
        }
    };
    let joints = params.names(&key("joints"))?;
    let needs_joints = || {
        if joints.is_empty() {
            Err(RobotError::Missing {
                key: key("joints"),
                hint: ": the joints the action drives, in action order".into(),
            })
        } else {
            Ok(())
        }
    };
    let (topic, kind) = match kind.as_str() {
        "forward_command" => {
            needs_joints()?;
            let mut controller_joints = params.names(&key("controller_joints"))?;
            if controller_joints.is_empty() {
                controller_joints = joints.clone();
            }
            let (a, b): (BTreeSet<_>, BTreeSet<_>) =
                (joints.iter().collect(), controller_joints.iter().collect());
            if a != b || a.len() != joints.len() || b.len() != controller_joints.len() {
                return Err(invalid(
                    &key("controller_joints"),
                    "must name the same joints as `joints`, each once, in the controller's \
                     order"
                        .into(),
                ));
            }
            (
                topic_for("commands")?,
                OutputKind::ForwardCommand { controller_joints },
            )
        }
        "joint_trajectory" => {
            needs_joints()?;
            let interface = match params.string_or(&key("interface"), "position")?.as_str() {
                "position" => TrajectoryInterface::Position,
                "velocity" => TrajectoryInterface::Velocity,
                other => {
                    return Err(invalid(
                        &key("interface"),
                        format!("`{other}`: position or velocity"),
                    ))
                }
            };
            (
                topic_for("joint_trajectory")?,
                OutputKind::JointTrajectory { interface },
            )
        }
        "twist" => {
            let axes = params
                .names(&key("axes"))?
                .iter()
                .map(|a| {
                    TwistAxis::NAMES
                        .iter()
                        .find(|(n, _)| n == a)
                        .map(|(_, axis)| *axis)
                        .ok_or_else(|| {
                            invalid(
                                &key("axes"),
                                format!("`{a}`: linear.x/y/z or angular.x/y/z"),
                            )
                        })
                })
                .collect::<Result<Vec<_>, _>>()?;
            if axes.is_empty() {
                return Err(RobotError::Missing {
                    key: key("axes"),
                    hint: ": the twist components the action fills, e.g. [linear.x, linear.y]"
                        .into(),
                });
            }
            let frame_id = params.string_or(&key("frame_id"), "")?;
            (
                topic_for("delta_twist_cmds")?,
                OutputKind::Twist { axes, frame_id },
            )
        }
        other => {
            return Err(invalid(
                &key("type"),
                format!(
                    "unknown output type `{other}`; forward_command, joint_trajectory or twist"
                ),
            ))
        }
    };
    Ok(Output {
        name: name.to_string(),
        topic,
        kind,
        joints,
        scale: params.numbers(&key("scale"), 1.0)?,
        offset: params.numbers(&key("offset"), 0.0)?,
    })
}
