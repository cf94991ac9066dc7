//! `sim_bridge`: runs an egtqc task as a ROS 2 hardware stand-in.
//!
//! ```text
//! sim_bridge --task fetch:reach [--fast] [--seed N] [--dynamics KEY=VALUE,...]
//!            [--record DIR] [--duration S] [--network loopback|all|IP,...]
//!            [--ros-args -p realtime:=false -p autostart:=false -p use_sim_time:=true ...]
//! ```

use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::Parser;
use egtqc_launch::ros_args::RosArgs;
use egtqc_ros::cli::SessionArgs;
use egtqc_ros::params::TypedParams;
use egtqc_ros::{node_setup, topics};
use egtqc_tasks::dynamics::Dynamics;
use sim_bridge::node::{parameters, run, BridgeOptions};
use sim_bridge::params::BridgeParams;
use sim_bridge::report::Summary;
use sim_bridge::standard::Interfaces;

/// What `--help` adds after the options: the lifecycle and the ROS parameters, which clap
/// does not see (they come after `--ros-args`).
const AFTER_HELP: &str = "\
A managed (lifecycle) node: ~/change_state, ~/get_state, ~/get_available_states,
~/get_available_transitions, ~/get_transition_graph and ~/transition_event (lifecycle_msgs).
`configure` builds the task, `activate` steps and publishes, `deactivate` stops stepping,
`cleanup` drops the task. A failed `configure` is reported on /diagnostics and leaves the node
up, unconfigured (at start with autostart, it stops the node with the error instead).

ROS parameters (--ros-args -p NAME:=VALUE, or `ros2 param set`):
  realtime            true: step at the task's control period; false: lockstep (as --fast)
  real_time_factor    simulated seconds per wall second in real time
  command_timeout     seconds without a command before zeros are applied
  dynamics            the shift (as --dynamics); read-only once running
  autostart           true (default): configure and activate at start; false: wait unconfigured
  use_sim_time        true: stamp /diagnostics and lifecycle events with the simulated time";

/// ROS 2 node that runs a MuJoCo task and stands in for the robot.
#[derive(Parser, Debug)]
#[command(name = "sim_bridge", version, after_help = AFTER_HELP)]
struct Cli {
    /// Task to simulate (`egtqc env list`).
    #[arg(long, default_value = "fetch:reach")]
    task: String,
    /// Start in lockstep mode (step on each new command) instead of real time; same as
    /// `-p realtime:=false`.
    #[arg(long)]
    fast: bool,
    /// Seed of the first episode's reset (episode k uses seed + k).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Dynamics shift of the simulated robot, `KEY=VALUE[,KEY=VALUE...]` with keys
    /// actuator_gain, mass, friction (scales in [0.01, 100]), action_delay (control steps,
    /// 0..=100) and obs_noise (std in [0, 10]); `none` is the unshifted task. Also the
    /// read-only parameter `dynamics` (`-p dynamics:=...` at start-up).
    #[arg(long, default_value = "none", value_name = "KEY=VALUE,...")]
    dynamics: Dynamics,
    /// `egtqc`: publish `egtqc_msgs/Observation` and take `/egtqc/commands`; `standard`: act
    /// as a ros2_control robot with only standard interfaces (`/joint_states`, `/tf`,
    /// `/sensors/<name>`, `/odom`; commands on `/effort_controller/commands`), for the policy
    /// node's robot files (`egtqc robot-config`).
    #[arg(long, value_enum, default_value = "egtqc")]
    interfaces: Interfaces,
    #[command(flatten)]
    session: SessionArgs,
}

fn main() -> ExitCode {
    egtqc_ros::cli::init_logging();
    egtqc_ros::cli::exit_with("sim_bridge", real_main)
}

fn real_main() -> Result<()> {
    let argv: Vec<String> = std::env::args().skip(1).collect();
    let (program, ros) = RosArgs::from_argv(&argv).context("parsing --ros-args")?;
    let cli = Cli::parse_from(std::iter::once("sim_bridge".to_string()).chain(program));
    let session = cli.session.resolve()?;
    let setup = node_setup(
        topics::SIM_BRIDGE_NODE,
        &ros,
        parameters(!cli.fast, &cli.dynamics),
    )?;
    let declared = BridgeParams::from_specs(&setup.params)?.dynamics;
    if !cli.dynamics.is_identity() && declared != cli.dynamics {
        bail!(
            "--dynamics {} and -p dynamics:={declared} disagree; give one of them",
            cli.dynamics
        );
    }
    let opts = BridgeOptions {
        task: cli.task,
        seed: cli.seed,
        domain_id: session.domain_id,
        network: session.network,
        duration: session.duration,
        record: session.record,
        interfaces: cli.interfaces,
    };
    let summary = run(&opts, setup)?;
    println!("{}", summary.to_json());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_help_names_every_parameter() {
        for spec in parameters(true, &Dynamics::default()) {
            let line = format!("\n  {}", spec.name);
            assert!(AFTER_HELP.contains(&line), "{} is not in --help", spec.name);
        }
    }
}
