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

use std::process::ExitCode;
use std::sync::Arc;

use anyhow::{Context, Result};
use clap::Parser;
use egtqc_core::checkpoint::{fault, SaveHook};
use egtqc_launch::ros_args::RosArgs;
use egtqc_node::cli::PolicyCli;
use egtqc_node::node::{run, PolicyOptions};
use egtqc_node::params::PolicyParams;
use egtqc_node::summary::Summary;
use egtqc_robot::RobotFile;
use egtqc_ros::{node_setup_claiming, topics};

fn main() -> ExitCode {
    egtqc_ros::cli::init_logging();
    egtqc_ros::cli::exit_with("egtqc_node", real_main)
}

fn real_main() -> Result<()> {
    let argv: Vec<String> = std::env::args().skip(1).collect();
    let (program, ros) = RosArgs::from_argv(&argv).context("parsing --ros-args")?;
    let cli = PolicyCli::parse_from(std::iter::once("egtqc_node".to_string()).chain(program));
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
