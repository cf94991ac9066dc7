//! The names the two nodes meet on. The policy node's defaults point at the bridge's, so a
//! plain launch connects them; both are remappable (`-r from:=to`) for real robots.

/// sim_bridge's node name.
pub const SIM_BRIDGE_NODE: &str = "sim_bridge";
/// egtqc_node's node name.
pub const POLICY_NODE: &str = "egtqc_policy";

/// `sensor_msgs/JointState` from the (simulated) robot.
pub const JOINT_STATES: &str = "/joint_states";
/// `egtqc_msgs/Observation` from the bridge.
pub const OBSERVATION: &str = "/sim_bridge/observation";
/// `std_msgs/Float64MultiArray` commands to the bridge.
pub const COMMANDS: &str = "/sim_bridge/commands";
/// `std_srvs/Trigger`: start a new episode.
pub const RESET: &str = "/sim_bridge/reset";
/// `rosgraph_msgs/Clock` simulated time.
pub const CLOCK: &str = "/clock";
/// `diagnostic_msgs/DiagnosticArray`.
pub const DIAGNOSTICS: &str = "/diagnostics";
/// `egtqc_msgs/GetAction` service of the policy node (private name).
pub const GET_ACTION: &str = "~/get_action";
/// `egtqc_msgs/LearnerStatus` of the policy node (private name).
pub const STATUS: &str = "~/status";
/// `std_srvs/Trigger` of the policy node that saves an online checkpoint (private name).
pub const SAVE_CHECKPOINT: &str = "~/save_checkpoint";
