//! `egtqc_node`: serves an EG-TQC checkpoint on ROS 2 (node `egtqc_policy`) and keeps learning.
//!
//! ```text
//! egtqc_node --checkpoint runs/demo/checkpoint [--task fetch:reach] [--record DIR]
//!            [--duration S] [--network loopback|all|IP,...]
//!            [--ros-args -p learning:=true -p deterministic:=false -p updates_per_step:=1
//!             -p autostart:=false]
//! ```
//!
//! A managed (lifecycle) node: with `autostart` (default) it configures and activates itself
//! at start; with `-p autostart:=false` it waits in `unconfigured` for `ros2 lifecycle set`.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

use anyhow::{Context, Result};
use clap::Parser;
use egtqc_core::checkpoint::{fault, SaveHook};
use egtqc_launch::ros_args::RosArgs;
use egtqc_node::node::{run, PolicyOptions};
use egtqc_node::params::PolicyParams;
use egtqc_node::summary::Summary;
use egtqc_robot::RobotFile;
use egtqc_ros::cli::SessionArgs;
use egtqc_ros::{node_setup_claiming, topics};

/// What `--help` adds after the options: the lifecycle and the ROS parameters, which clap
/// does not see (they come after `--ros-args`).
const AFTER_HELP: &str = "\
A managed (lifecycle) node, `egtqc_policy`: ~/change_state, ~/get_state,
~/get_available_states, ~/get_available_transitions, ~/get_transition_graph and
~/transition_event (lifecycle_msgs). `configure` loads and checks the checkpoint, `activate`
commands and learns, `deactivate` sends one zero command and pauses learning, `cleanup`
unloads. A failed `configure` is reported on /diagnostics and leaves the node up, unconfigured
(at start with autostart, it stops the node with the error instead).

ROS parameters (--ros-args -p NAME:=VALUE, or `ros2 param set`):
  checkpoint          the folder `configure` loads (default --checkpoint); settable while unconfigured
  autostart           true (default): configure and activate at start; false: wait unconfigured
  use_sim_time        true: stamps, watchdog and status periods follow /clock
  deterministic       act with the mean action
  learning            run learner updates (transitions are stored either way)
  updates_per_step    learner updates per stored transition
  adaptive_updates    run extra updates while the learner waits for transitions
  recent_fraction     part of each minibatch from the newest recent_window transitions (0: off)
  recent_window
  freeze_normalization  stop updating the input statistics (inputs stay normalized)
  watchdog_timeout    seconds without observations before a zero command
  action_low          command bounds (empty: the checkpoint's, filled in by configure)
  action_high
  max_action_rate     largest command change per control step (0: off)
  action_filter       low-pass on the commands, in [0, 0.999]: the weight of the previous command,
                      u = a·u_prev + (1-a)·action, restarted each episode (0: off, the default)
  intervention_timeout  seconds a ~/intervention message (Float64MultiArray, task units) replaces
                      the policy's command after it arrived (default 0.5)
  save_directory      where save_checkpoint and the exit save write (empty: CHECKPOINT-online)
  save_on_exit        save the online checkpoint on a clean exit and at cleanup
  autosave_dir        where the learner checkpoints itself (empty: CHECKPOINT-autosave)
  autosave_transitions  autosave every N stored transitions (0: off, the default)
  autosave_seconds    autosave every S seconds when something changed (0: off; default 60)
  resume              configure from the autosave of this checkpoint's session, if valid
  rollback            return to the best policy served when the current one falls behind
  rollback_fraction
  rollback_window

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
(Float64MultiArray, JointTrajectory, TwistStamped) instead of Observation and /egtqc/commands.";

/// ROS 2 node serving an EG-TQC policy that keeps learning online.
#[derive(Parser, Debug)]
#[command(name = "egtqc_node", version, after_help = AFTER_HELP)]
struct Cli {
    /// Checkpoint folder (from `egtqc train`: RUN/checkpoint); the `checkpoint` parameter's
    /// initial value, which `configure` loads.
    #[arg(long)]
    checkpoint: Option<PathBuf>,
    /// Task the checkpoint must have been trained on (default: the checkpoint's).
    #[arg(long)]
    task: Option<String>,
    #[command(flatten)]
    session: SessionArgs,
    /// Seed of action sampling and of the learner's minibatches.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Threads of the learner's matrix products.
    #[arg(long, default_value_t = 1)]
    learner_threads: usize,
    /// Serve new actor weights every this many updates.
    #[arg(long, default_value_t = 50)]
    sync_interval: u64,
    /// The fleet's edge role: stream this robot's experience, under this id, to the fleet
    /// learner (`egtqc_learner`) and serve the policy versions it publishes.
    #[arg(long, value_name = "ID")]
    fleet_robot: Option<String>,
}

fn main() -> ExitCode {
    egtqc_ros::cli::init_logging();
    egtqc_ros::cli::exit_with("egtqc_node", real_main)
}

fn real_main() -> Result<()> {
    let argv: Vec<String> = std::env::args().skip(1).collect();
    let (program, ros) = RosArgs::from_argv(&argv).context("parsing --ros-args")?;
    let cli = Cli::parse_from(std::iter::once("egtqc_node".to_string()).chain(program));
    let session = cli.session.resolve()?;
    // The action bounds are declared empty: `configure` fills them in from the checkpoint.
    let checkpoint = cli.checkpoint.map(|c| c.display().to_string());
    let params = PolicyParams::declare(checkpoint.as_deref().unwrap_or(""), &[], &[]);
    let (setup, robot) = node_setup_claiming(topics::POLICY_NODE, &ros, params, Some("robot"))?;
    // `robot.…` parameters (a robot file given with --params-file): standard interfaces.
    let robot = if robot.is_empty() {
        None
    } else {
        Some(RobotFile::from_params(&robot).context("the robot file (robot.… parameters)")?)
    };
    let opts = PolicyOptions {
        task: cli.task,
        domain_id: session.domain_id,
        network: session.network,
        duration: session.duration,
        record: session.record,
        seed: cli.seed,
        learner_threads: cli.learner_threads.max(1),
        sync_interval: cli.sync_interval.max(1),
        save_hook: save_pause(),
        robot,
        fleet_robot: cli.fleet_robot.filter(|r| !r.is_empty()),
    };
    let summary = run(&opts, setup)?;
    println!("{}", summary.to_json());
    Ok(())
}

/// The fault tests' hold on the online checkpoint's saves (`tests/tests/faults.rs`): a
/// binary reads `EGTQC_FAULT_SAVE_PAUSE`, the library does not. Inert unless it is set.
fn save_pause() -> Option<Arc<dyn SaveHook>> {
    let text = std::env::var(fault::SAVE_PAUSE).ok()?;
    fault::SavePause::parse(&text).map(|p| Arc::new(p) as Arc<dyn SaveHook>)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_help_names_every_parameter() {
        for spec in PolicyParams::declare("", &[], &[]) {
            let line = format!("\n  {}", spec.name);
            assert!(AFTER_HELP.contains(&line), "{} is not in --help", spec.name);
        }
    }
}
