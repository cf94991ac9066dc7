//! The command line of `sim_bridge` ([`BridgeCli`]): in the library rather than in `main`, so
//! that the book's reference (`egtqc`'s `reference` module) reads the same clap tree
//! `--help` prints from.

use clap::Parser;
use egtqc_ros::cli::SessionArgs;
use egtqc_tasks::dynamics::Dynamics;

use crate::standard::Interfaces;

/// What `--help` says before the parameter list: the lifecycle, which clap does not see.
const HELP_INTRO: &str = "\
A managed (lifecycle) node: ~/change_state, ~/get_state, ~/get_available_states,
~/get_available_transitions, ~/get_transition_graph and ~/transition_event (lifecycle_msgs).
`configure` builds the task, `activate` steps and publishes, `deactivate` stops stepping,
`cleanup` drops the task. A failed `configure` is reported on /diagnostics and leaves the node
up, unconfigured (at start with autostart, it stops the node with the error instead).

ROS parameters (--ros-args -p NAME:=VALUE, or `ros2 param set`):
";

/// What `--help` adds after the options: the lifecycle and the ROS parameters (which clap
/// does not see: they come after `--ros-args`), the list made from the declarations the node
/// serves, as the book's reference page is.
pub fn after_help() -> String {
    let list = egtqc_ros::params::help_list(&crate::params::BridgeParams::declare(
        true,
        &Dynamics::default(),
    ));
    format!("{HELP_INTRO}{}", list.trim_end())
}

/// ROS 2 node that runs a MuJoCo task and stands in for the robot.
#[derive(Parser, Debug)]
#[command(name = "sim_bridge", version, after_help = after_help())]
pub struct BridgeCli {
    /// Task to simulate (`egtqc env list`).
    #[arg(long, default_value = "fetch:reach")]
    pub task: String,
    /// Start in lockstep mode (step on each new command) instead of real time; same as
    /// `-p realtime:=false`.
    #[arg(long)]
    pub fast: bool,
    /// Seed of the first episode's reset (episode k uses seed + k).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Dynamics shift of the simulated robot, `KEY=VALUE[,KEY=VALUE...]` with keys
    /// actuator_gain, mass, friction (scales in [0.01, 100]), action_delay (control steps,
    /// 0..=100) and obs_noise (std in [0, 10]); `none` is the unshifted task. Also the
    /// read-only parameter `dynamics` (`-p dynamics:=...` at start-up).
    #[arg(long, default_value = "none", value_name = "KEY=VALUE,...")]
    pub dynamics: Dynamics,
    /// `egtqc`: publish `egtqc_msgs/Observation` and take `/egtqc/commands`; `standard`: act
    /// as a ros2_control robot with only standard interfaces (`/joint_states`, `/tf`,
    /// `/sensors/<name>`, `/odom`; commands on `/effort_controller/commands`), for the policy
    /// node's robot files (`egtqc robot-config`).
    #[arg(long, value_enum, default_value = "egtqc")]
    pub interfaces: Interfaces,
    #[allow(missing_docs)] // flattened: its flags carry their own help
    #[command(flatten)]
    pub session: SessionArgs,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::node::parameters;

    #[test]
    fn the_help_names_every_parameter() {
        for spec in parameters(true, &Dynamics::default()) {
            let line = format!("\n  {}", spec.name);
            assert!(
                after_help().contains(&line),
                "{} is not in --help",
                spec.name
            );
        }
    }

    #[test]
    fn the_command_line_is_valid() {
        use clap::CommandFactory;
        BridgeCli::command().debug_assert();
    }
}
