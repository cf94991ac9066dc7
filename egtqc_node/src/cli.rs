//! The command lines of the two binaries, `egtqc_node` ([`PolicyCli`]) and `egtqc_learner`
//! ([`LearnerCli`]): in the library rather than in each `main`, so that the book's reference
//! (`egtqc`'s `reference` module) reads the same clap tree `--help` prints from.

use std::path::PathBuf;

use clap::Parser;
use egtqc_ros::cli::SessionArgs;

/// What `--help` says before the parameter list: the lifecycle, which clap does not see.
const HELP_INTRO: &str = "\
A managed (lifecycle) node, `egtqc_policy`: ~/change_state, ~/get_state,
~/get_available_states, ~/get_available_transitions, ~/get_transition_graph and
~/transition_event (lifecycle_msgs). `configure` loads and checks the checkpoint, `activate`
commands and learns, `deactivate` sends one zero command and pauses learning, `cleanup`
unloads. A failed `configure` is reported on /diagnostics and leaves the node up, unconfigured
(at start with autostart, it stops the node with the error instead).

ROS parameters (--ros-args -p NAME:=VALUE, or `ros2 param set`):
";

/// What `--help` says after the parameter list.
const HELP_OUTRO: &str = "\
A human can take over: publish the action (task units) on ~/intervention
(/egtqc_policy/intervention, std_msgs/Float64MultiArray); while messages keep coming, each step
is commanded with it instead of the policy's, through action_filter, the bounds and
max_action_rate (in that order), counted as `interventions` (diagnostics, exit summary) and
recorded in the bag; the transitions are stored as usual. Malformed ones are refused and
counted (`rejected_interventions`).

A robot that speaks only standard interfaces: give its robot file, the `robot.…` parameters
(`egtqc robot-config --checkpoint CK -o robot.yaml` writes one for a shipped task), with
`--ros-args --params-file robot.yaml`. The node then assembles the observation from the
JointState, Imu, /tf, Odometry, PointStamped and Float64MultiArray topics it names (each
/joint_states message closes a control step) and sends commands to its controllers
(Float64MultiArray, JointTrajectory, TwistStamped) instead of Observation and /egtqc/commands.
With `robot.reset: {service: /sim_bridge/reset}` the node ends episodes itself: no command for
an episode's last observation, then the robot's std_srvs/Trigger reset, and the next episode
opens with the first /joint_states after its answer (sim_bridge: -p episode_end:=hold).";

/// What `--help` adds after the options: the lifecycle and the ROS parameters (which clap
/// does not see: they come after `--ros-args`), the list made from the declarations the node
/// serves, as the book's reference page is.
pub fn after_help() -> String {
    let list = egtqc_ros::params::help_list(&crate::params::PolicyParams::declare("", &[], &[]));
    format!("{HELP_INTRO}{list}\n{HELP_OUTRO}")
}

/// ROS 2 node serving an EG-TQC policy that keeps learning online.
#[derive(Parser, Debug)]
#[command(name = "egtqc_node", version, after_help = after_help())]
pub struct PolicyCli {
    /// Checkpoint folder (from `egtqc train`: RUN/checkpoint); the `checkpoint` parameter's
    /// initial value, which `configure` loads.
    #[arg(long)]
    pub checkpoint: Option<PathBuf>,
    /// Task the checkpoint must have been trained on (default: the checkpoint's).
    #[arg(long)]
    pub task: Option<String>,
    #[allow(missing_docs)] // flattened: its flags carry their own help
    #[command(flatten)]
    pub session: SessionArgs,
    /// Seed of action sampling and of the learner's minibatches.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Threads of the learner's matrix products.
    #[arg(long, default_value_t = 1)]
    pub learner_threads: usize,
    /// Serve new actor weights every this many updates.
    #[arg(long, default_value_t = 50)]
    pub sync_interval: u64,
    /// The fleet's edge role: stream this robot's experience, under this id, to the fleet
    /// learner (`egtqc_learner`) and serve the policy versions it publishes.
    #[arg(long, value_name = "ID")]
    pub fleet_robot: Option<String>,
}

/// The fleet learner: many robots' experience in, policy versions out, over DDS.
#[derive(Parser, Debug)]
#[command(name = "egtqc_learner", version)]
pub struct LearnerCli {
    /// Checkpoint the fleet starts from (from `egtqc train`, or this learner's autosave).
    #[arg(long)]
    pub checkpoint: PathBuf,
    #[allow(missing_docs)] // flattened: its flags carry their own help
    #[command(flatten)]
    pub session: SessionArgs,
    /// Seed of the learner's minibatches.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Threads of the learner's matrix products.
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Publish a new policy version every this many updates.
    #[arg(long, default_value_t = 50)]
    pub sync_interval: u64,
    /// Gradient updates per stored transition (the fleet's update-to-data ratio).
    #[arg(long, default_value_t = 1)]
    pub updates_per_step: u64,
    /// Autosave into this folder (replaced whole by each save).
    #[arg(long)]
    pub autosave_dir: Option<PathBuf>,
    /// Autosave every this many seconds (with --autosave-dir).
    #[arg(long, default_value_t = 60.0)]
    pub autosave_seconds: f64,
    /// Save the learner's checkpoint here on exit (empty: no exit save; launch files pass
    /// `''` for that, which clap's path parser would refuse).
    #[arg(long, value_parser = clap::builder::OsStringValueParser::new())]
    pub save_directory: Option<std::ffi::OsString>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::PolicyParams;

    #[test]
    fn the_help_names_every_parameter() {
        for spec in PolicyParams::declare("", &[], &[]) {
            let line = format!("\n  {}", spec.name);
            assert!(
                after_help().contains(&line),
                "{} is not in --help",
                spec.name
            );
        }
    }

    #[test]
    fn the_command_lines_are_valid() {
        use clap::CommandFactory;
        PolicyCli::command().debug_assert();
        LearnerCli::command().debug_assert();
    }
}
