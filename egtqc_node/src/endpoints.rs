//! The topics and services of `egtqc_policy` ([`POLICY`]) and of the fleet learner
//! ([`LEARNER`]): names, types and QoS as the shells create them (see
//! [`egtqc_ros::endpoints`]; the book's `reference/topics.md` is generated from these lists,
//! and the nodes' tests compare them with what the shells create).

use egtqc_msgs::robot::{Imu, JointTrajectory, Joy, Odometry, PointStamped, TwistStamped};
use egtqc_msgs::scene::TFMessage;
use egtqc_msgs::srv::{GetAction, Trigger};
use egtqc_msgs::{
    Clock, DiagnosticArray, Experience, Float64MultiArray, JointState, LearnerStatus, Observation,
    PolicyWeights, RosService, RosType,
};
use egtqc_ros::endpoints::{Endpoint, Role};
use egtqc_ros::qos::{control_loop_profile, default_profile, latched_profile};
use egtqc_ros::topics;
use ros2_client::QosProfile;

use crate::fleet::{experience_profile, policy_profile, EXPERIENCE, POLICY as WEIGHTS};
use crate::node::{intervention_profile, INTERVENTION};

/// `when` of the fleet edge's endpoints.
pub const WITH_FLEET: &str = "with `--fleet-robot ID`";
/// `when` of the fleet edge's weights subscription, made at the first policy it serves.
pub const WITH_FLEET_SERVING: &str = "with `--fleet-robot ID`, once a policy is served";
/// `when` of a robot file's endpoints.
pub const WITH_ROBOT_FILE: &str = "with a robot file";
/// `when` of what a robot file replaces.
pub const WITHOUT_ROBOT_FILE: &str = "without a robot file";

/// The weights topic's profile as listed: its depth is a whole version's chunks, which
/// depends on the policy's size (see [`crate::fleet::policy_profile`]).
fn weights_profile() -> QosProfile {
    policy_profile(1)
}

/// What the fleet's weights topic keeps, in words.
const WEIGHTS_HISTORY: &str = "keep last (the chunks of one version)";

/// `egtqc_policy`'s own endpoints (the lifecycle's, [`egtqc_ros::lifecycle::ENDPOINTS`],
/// come on top).
pub const POLICY: [Endpoint; 22] = [
    Endpoint::new(
        Role::Subscribes,
        topics::OBSERVATION,
        Observation::TYPE_NAME,
        default_profile,
        WITHOUT_ROBOT_FILE,
        "The robot's (sim_bridge's) observation, one per control step.",
    ),
    Endpoint::new(
        Role::Publishes,
        topics::COMMANDS,
        Float64MultiArray::TYPE_NAME,
        control_loop_profile,
        WITHOUT_ROBOT_FILE,
        "The command of each step, in task units.",
    ),
    Endpoint::new(
        Role::Subscribes,
        INTERVENTION,
        Float64MultiArray::TYPE_NAME,
        intervention_profile,
        "",
        "A human's command (task units) that replaces the policy's while messages keep coming.",
    ),
    Endpoint::new(
        Role::Publishes,
        topics::STATUS,
        LearnerStatus::TYPE_NAME,
        default_profile,
        "",
        "The learner's progress: updates, stored transitions, γ_H, losses.",
    ),
    Endpoint::new(
        Role::Publishes,
        topics::DIAGNOSTICS,
        DiagnosticArray::TYPE_NAME,
        default_profile,
        "",
        "The node's health: rates, counters, refused inputs, lifecycle state.",
    ),
    Endpoint::new(
        Role::Subscribes,
        topics::CLOCK,
        Clock::TYPE_NAME,
        default_profile,
        "",
        "Simulated time, followed under `use_sim_time`.",
    ),
    Endpoint::new(
        Role::Serves,
        topics::GET_ACTION,
        GetAction::TYPE_NAME,
        default_profile,
        "",
        "The policy's action (and return distribution) for an observation sent with the request.",
    ),
    Endpoint::new(
        Role::Serves,
        topics::SAVE_CHECKPOINT,
        Trigger::TYPE_NAME,
        default_profile,
        "",
        "Save the online checkpoint now (to `save_directory`).",
    ),
    Endpoint::new(
        Role::Publishes,
        EXPERIENCE,
        Experience::TYPE_NAME,
        experience_profile,
        WITH_FLEET,
        "This robot's transitions and episode ends, to the fleet learner.",
    ),
    Endpoint {
        history: Some(WEIGHTS_HISTORY),
        ..Endpoint::new(
            Role::Subscribes,
            WEIGHTS,
            PolicyWeights::TYPE_NAME,
            weights_profile,
            WITH_FLEET_SERVING,
            "The fleet learner's policy versions, in checksummed chunks (its depth is sized for \
             the served policy).",
        )
    },
    Endpoint::new(
        Role::Subscribes,
        "<joint_position/velocity/effort term topic>",
        JointState::TYPE_NAME,
        control_loop_profile,
        WITH_ROBOT_FILE,
        "Joint terms (default `/joint_states`); each message of the first one closes a control \
         step.",
    ),
    Endpoint::new(
        Role::Subscribes,
        "<imu_… term topic>",
        Imu::TYPE_NAME,
        control_loop_profile,
        WITH_ROBOT_FILE,
        "IMU terms (default `/imu`).",
    ),
    Endpoint::new(
        Role::Subscribes,
        "/tf",
        TFMessage::TYPE_NAME,
        control_loop_profile,
        WITH_ROBOT_FILE,
        "Frames of `tf_…` terms.",
    ),
    Endpoint::new(
        Role::Subscribes,
        "/tf_static",
        TFMessage::TYPE_NAME,
        latched_profile,
        WITH_ROBOT_FILE,
        "Static frames of `tf_…` terms.",
    ),
    Endpoint::new(
        Role::Subscribes,
        "<odom_… term topic>",
        Odometry::TYPE_NAME,
        control_loop_profile,
        WITH_ROBOT_FILE,
        "Odometry terms (default `/odom`).",
    ),
    Endpoint::new(
        Role::Subscribes,
        "<point term topic>",
        PointStamped::TYPE_NAME,
        control_loop_profile,
        WITH_ROBOT_FILE,
        "`point` terms (default `/goal`).",
    ),
    Endpoint::new(
        Role::Subscribes,
        "<array term topic>",
        Float64MultiArray::TYPE_NAME,
        control_loop_profile,
        WITH_ROBOT_FILE,
        "`array` terms (a reward, a flag, any vector).",
    ),
    Endpoint::new(
        Role::Subscribes,
        "<robot.intervention topic>",
        Joy::TYPE_NAME,
        intervention_profile,
        WITH_ROBOT_FILE,
        "A gamepad that takes over (`robot.intervention`, default `/joy`), mapped to actions and \
         treated as `~/intervention`.",
    ),
    Endpoint::new(
        Role::Calls,
        "<robot.reset service>",
        Trigger::TYPE_NAME,
        default_profile,
        WITH_ROBOT_FILE,
        "The robot's reset (`robot.reset`), called at each episode's end (and once at the \
         start) by a node that ends the episodes of a robot holding for it.",
    ),
    Endpoint::new(
        Role::Publishes,
        "<forward_command output topic>",
        Float64MultiArray::TYPE_NAME,
        control_loop_profile,
        WITH_ROBOT_FILE,
        "`forward_command` outputs (default `/<controller>/commands`).",
    ),
    Endpoint::new(
        Role::Publishes,
        "<joint_trajectory output topic>",
        JointTrajectory::TYPE_NAME,
        control_loop_profile,
        WITH_ROBOT_FILE,
        "`joint_trajectory` outputs (default `/<controller>/joint_trajectory`).",
    ),
    Endpoint::new(
        Role::Publishes,
        "<twist output topic>",
        TwistStamped::TYPE_NAME,
        default_profile,
        WITH_ROBOT_FILE,
        "`twist` outputs (default `/<controller>/delta_twist_cmds`).",
    ),
];

/// `egtqc_learner`'s endpoints (not a managed node: no lifecycle).
pub const LEARNER: [Endpoint; 3] = [
    Endpoint::new(
        Role::Subscribes,
        EXPERIENCE,
        Experience::TYPE_NAME,
        experience_profile,
        "",
        "Every edge's transitions and episode ends.",
    ),
    Endpoint {
        history: Some(WEIGHTS_HISTORY),
        ..Endpoint::new(
            Role::Publishes,
            WEIGHTS,
            PolicyWeights::TYPE_NAME,
            weights_profile,
            "",
            "Each new policy version, in checksummed chunks; transient local, so a late edge gets \
             the latest.",
        )
    },
    Endpoint::new(
        Role::Publishes,
        topics::DIAGNOSTICS,
        DiagnosticArray::TYPE_NAME,
        default_profile,
        "",
        "The learner's health: robots, transitions, updates, versions.",
    ),
];
