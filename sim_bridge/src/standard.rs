//! The task as a robot that speaks only standard interfaces, without I/O: what
//! `--interfaces standard` publishes besides `/joint_states` and `/tf` (which the bridge
//! publishes in either mode): every MuJoCo sensor as a `std_msgs/Float64MultiArray` on
//! `/sensors/<name>`, a floating base as `nav_msgs/Odometry` on [`ODOM_TOPIC`], and a goal
//! task's goal as `geometry_msgs/PointStamped` on [`GOAL_TOPIC`] (in the world frame, every
//! step, stamped like the rest of the step so that a robot file's `point` term keeps pace).
//! A Fetch task also has its sites on `/tf` ([`crate::scene`]) and takes its commands as a
//! real Fetch does ([`crate::cartesian`], [`CommandTopics`]).
//!
//! Odometry keeps ROS's convention: the pose in [`crate::scene::WORLD_FRAME`], the twist in
//! the base body's axes (`child_frame_id`). MuJoCo keeps a free joint's linear velocity in
//! world axes, so it is rotated into the body's here; a robot file that wants the world-axes
//! value (DeepMind Control's humanoid observes `qvel`) says `expressed_in: parent`.
//! `egtqc_tasks::robot_file` writes the robot file that rebuilds each task's observation from
//! these topics.

use egtqc_core::env::Env;
use egtqc_msgs::robot::{Odometry, PointStamped, PoseWithCovariance, Twist, TwistWithCovariance};
use egtqc_msgs::scene::{Point, Pose, Quaternion, Vector3};
use egtqc_msgs::{Float64MultiArray, Header, JointState, Time};
use egtqc_tasks::robot_file::{GRIPPER_CONTROLLER, SENSOR_TOPIC_PREFIX, SERVO_TOPIC};
use egtqc_tasks::TaskId;

pub use egtqc_tasks::robot_file::GOAL_TOPIC;
use nalgebra::{UnitQuaternion, Vector3 as V3};

use crate::scene::WORLD_FRAME;

/// Topic of the floating base's odometry.
pub const ODOM_TOPIC: &str = "/odom";

/// The topic commands arrive on with standard interfaces: a ros2_control forward command
/// controller's, the action in actuator order.
pub fn command_topic() -> String {
    format!("/{}/commands", egtqc_tasks::robot_file::CONTROLLER)
}

/// Where a task takes its commands with standard interfaces.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum CommandTopics {
    /// The whole action on one forward command controller ([`command_topic`]).
    Forward(String),
    /// Fetch: the arm's twist on MoveIt Servo's input, the fingers on a forward command
    /// controller ([`crate::cartesian`]).
    Cartesian {
        /// `geometry_msgs/TwistStamped`.
        twist: String,
        /// `std_msgs/Float64MultiArray` of one value.
        gripper: String,
    },
}

impl CommandTopics {
    /// The topics of `task` (a registry name).
    pub fn of(task: &str) -> Self {
        match TaskId::parse(task) {
            Ok(TaskId::Fetch(_)) => Self::Cartesian {
                twist: SERVO_TOPIC.to_string(),
                gripper: format!("/{GRIPPER_CONTROLLER}/commands"),
            },
            _ => Self::Forward(command_topic()),
        }
    }
}

/// Which interfaces the bridge speaks.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum Interfaces {
    /// egtqc's own: `egtqc_msgs/Observation` out, commands on `/egtqc/commands` (and the
    /// standard `/joint_states`, `/tf`, `/clock` beside them).
    #[default]
    Egtqc,
    /// Only standard ones, as a ros2_control robot: `/joint_states`, `/tf`,
    /// `/sensors/<name>`, `/odom`, `/goal`, `/clock`, commands on
    /// `/effort_controller/commands` (Fetch: `/servo_node/delta_twist_cmds` and
    /// `/gripper_controller/commands`).
    Standard,
}

/// One step's standard messages (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct StandardMessages {
    /// `/joint_states`.
    pub joint_state: JointState,
    /// The step's reward on [`egtqc_tasks::robot_file::REWARD_TOPIC`] (no standard message
    /// carries one: a real robot's task node would publish it).
    pub reward: Float64MultiArray,
    /// `(topic, array)` per sensor, in model order.
    pub sensors: Vec<(String, Float64MultiArray)>,
    /// The floating base, for models with a free joint.
    pub odometry: Option<Odometry>,
    /// The goal, for goal tasks.
    pub goal: Option<PointStamped>,
}

/// The standard messages of the task's current state, stamped `stamp`, after a step that
/// earned `reward` (0 after a reset).
pub fn standard_messages(env: &dyn Env, stamp: Time, reward: f64) -> StandardMessages {
    let j = env.joint_states();
    let joint_state = JointState {
        header: Header::new(stamp, ""),
        name: j.name,
        position: j.position,
        velocity: j.velocity,
        effort: j.effort,
    };
    let sensors = env
        .sensors()
        .into_iter()
        .map(|s| {
            let data = Float64MultiArray {
                data: s.values,
                ..Default::default()
            };
            (format!("{SENSOR_TOPIC_PREFIX}{}", s.name), data)
        })
        .collect();
    let odometry = env.floating_base().map(|base| {
        let [w, x, y, z] = base.quaternion_wxyz;
        let rotation = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
        let [vx, vy, vz] = base.linear_velocity_world;
        let linear = rotation.inverse() * V3::new(vx, vy, vz);
        let [ax, ay, az] = base.angular_velocity_body;
        let [px, py, pz] = base.position;
        Odometry {
            header: Header::new(stamp, WORLD_FRAME),
            child_frame_id: base.body,
            pose: PoseWithCovariance {
                pose: Pose {
                    position: Point {
                        x: px,
                        y: py,
                        z: pz,
                    },
                    orientation: Quaternion { x, y, z, w },
                },
                ..Default::default()
            },
            twist: TwistWithCovariance {
                twist: Twist {
                    linear: Vector3::new(linear.x, linear.y, linear.z),
                    angular: Vector3::new(ax, ay, az),
                },
                ..Default::default()
            },
        }
    });
    let goal = env.as_goal_env().and_then(|g| match *g.desired_goal() {
        [x, y, z] => Some(PointStamped {
            header: Header::new(stamp, WORLD_FRAME),
            point: Point { x, y, z },
        }),
        _ => None,
    });
    StandardMessages {
        joint_state,
        reward: Float64MultiArray::from_vec(vec![reward]),
        sensors,
        odometry,
        goal,
    }
}
