//! The command lines of the two binaries, `egtqc_node` ([`PolicyCli`]) and `egtqc_learner`
//! ([`LearnerCli`]): in the library rather than in each `main`, so that the book's reference
//! (`egtqc`'s `reference` module) reads the same clap tree `--help` prints from.

use std::path::PathBuf;

use clap::Parser;
use egtqc_ros::cli::SessionArgs;

/// What `--help` adds after the options: the lifecycle and the ROS parameters, which clap
/// does not see (they come after `--ros-args`).
pub const AFTER_HELP: &str = "\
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
            assert!(AFTER_HELP.contains(&line), "{} is not in --help", spec.name);
        }
    }

    #[test]
    fn the_command_lines_are_valid() {
        use clap::CommandFactory;
        PolicyCli::command().debug_assert();
        LearnerCli::command().debug_assert();
    }
}
