//! sim_bridge's topics and services ([`BRIDGE`]): names, types and QoS as its shell creates
//! them (see [`egtqc_ros::endpoints`]; the book's `reference/topics.md` is generated from this
//! list, and the node's tests compare it with what the shell creates).

use egtqc_msgs::robot::{Odometry, PointStamped, TwistStamped};
use egtqc_msgs::scene::{MarkerArray, TFMessage};
use egtqc_msgs::srv::Trigger;
use egtqc_msgs::{
    Clock, DiagnosticArray, Float64MultiArray, JointState, Observation, RosService, RosType,
};
use egtqc_ros::endpoints::{Endpoint, Role};
use egtqc_ros::qos::{control_loop_profile, default_profile, latched_profile};
use egtqc_ros::topics;
use egtqc_tasks::robot_file::{GOAL_TOPIC, REWARD_TOPIC, SERVO_TOPIC};

use crate::scene::{MARKERS_TOPIC, TF_TOPIC};
use crate::standard::ODOM_TOPIC;

/// `when` of the endpoints of `--interfaces egtqc` (the default).
pub const WITH_EGTQC_INTERFACES: &str = "with `--interfaces egtqc` (the default)";
/// `when` of the endpoints of `--interfaces standard`.
pub const WITH_STANDARD_INTERFACES: &str = "with `--interfaces standard`";
/// `when` of the Fetch tasks' endpoints of `--interfaces standard` (instead of
/// `/effort_controller/commands`).
pub const WITH_STANDARD_FETCH: &str = "with `--interfaces standard`, Fetch tasks";
/// `when` of what `--interfaces standard` publishes for a goal task from the first step on.
pub const WITH_STANDARD_FETCH_STEPPING: &str =
    "with `--interfaces standard`, goal tasks, from the first step";
/// `when` of what `--interfaces standard` publishes from the first step on.
pub const WITH_STANDARD_STEPPING: &str = "with `--interfaces standard`, from the first step";

/// sim_bridge's own endpoints (the lifecycle's, [`egtqc_ros::lifecycle::ENDPOINTS`], come on
/// top).
pub const BRIDGE: [Endpoint; 15] = [
    Endpoint::new(
        Role::Publishes,
        topics::JOINT_STATES,
        JointState::TYPE_NAME,
        control_loop_profile,
        "",
        "The simulated robot's joints after every step.",
    ),
    Endpoint::new(
        Role::Publishes,
        topics::OBSERVATION,
        Observation::TYPE_NAME,
        control_loop_profile,
        "",
        "The task's observation, reward and episode flags after every step (and at each reset).",
    ),
    Endpoint::new(
        Role::Publishes,
        topics::CLOCK,
        Clock::TYPE_NAME,
        control_loop_profile,
        "",
        "Simulated time, one message per step.",
    ),
    Endpoint::new(
        Role::Publishes,
        topics::DIAGNOSTICS,
        DiagnosticArray::TYPE_NAME,
        default_profile,
        "",
        "The bridge's health: step rate, lateness, commands, resets, lifecycle state.",
    ),
    Endpoint::new(
        Role::Publishes,
        TF_TOPIC,
        TFMessage::TYPE_NAME,
        control_loop_profile,
        "",
        "Every body's pose after each step (tasks with a MuJoCo model).",
    ),
    Endpoint::new(
        Role::Publishes,
        MARKERS_TOPIC,
        MarkerArray::TYPE_NAME,
        latched_profile,
        "",
        "The scene's geoms and goal as markers, for RViz and Foxglove (latched).",
    ),
    Endpoint::new(
        Role::Serves,
        topics::RESET,
        Trigger::TYPE_NAME,
        default_profile,
        "",
        "Start a new episode now.",
    ),
    Endpoint::new(
        Role::Subscribes,
        topics::COMMANDS,
        Float64MultiArray::TYPE_NAME,
        default_profile,
        WITH_EGTQC_INTERFACES,
        "The policy's commands, in task units.",
    ),
    Endpoint::new(
        Role::Subscribes,
        "/effort_controller/commands",
        Float64MultiArray::TYPE_NAME,
        default_profile,
        WITH_STANDARD_INTERFACES,
        "The commands in actuator order, as a ros2_control forward command controller takes them.",
    ),
    Endpoint::new(
        Role::Subscribes,
        SERVO_TOPIC,
        TwistStamped::TYPE_NAME,
        default_profile,
        WITH_STANDARD_FETCH,
        "The arm's Cartesian step as MoveIt Servo takes it: linear velocity in m/s, world axes \
         (1.25 m/s per unit of action); paired with the gripper's command into one step.",
    ),
    Endpoint::new(
        Role::Subscribes,
        "/gripper_controller/commands",
        Float64MultiArray::TYPE_NAME,
        default_profile,
        WITH_STANDARD_FETCH,
        "The fingers' command, one value, as a forward command controller takes it.",
    ),
    Endpoint::new(
        Role::Publishes,
        GOAL_TOPIC,
        PointStamped::TYPE_NAME,
        control_loop_profile,
        WITH_STANDARD_FETCH_STEPPING,
        "The goal of a goal task, in the world frame, every step.",
    ),
    Endpoint::new(
        Role::Publishes,
        "/sensors/<name>",
        Float64MultiArray::TYPE_NAME,
        control_loop_profile,
        WITH_STANDARD_STEPPING,
        "Each MuJoCo sensor of the model.",
    ),
    Endpoint::new(
        Role::Publishes,
        REWARD_TOPIC,
        Float64MultiArray::TYPE_NAME,
        control_loop_profile,
        WITH_STANDARD_STEPPING,
        "The step's reward (no standard message carries one).",
    ),
    Endpoint::new(
        Role::Publishes,
        ODOM_TOPIC,
        Odometry::TYPE_NAME,
        control_loop_profile,
        WITH_STANDARD_STEPPING,
        "The floating base (models with a free joint): pose in the world, twist in the body's \
         axes.",
    ),
];
