//! `sim_bridge`: runs an egtqc task as a ROS 2 hardware stand-in.
//!
//! ```text
//! sim_bridge --task fetch:reach [--fast] [--seed N] [--dynamics KEY=VALUE,...]
//!            [--record DIR] [--duration S] [--network loopback|all|IP,...]
//!            [--ros-args -p realtime:=false ...]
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

/// ROS 2 node that runs a MuJoCo task and stands in for the robot.
#[derive(Parser, Debug)]
#[command(name = "sim_bridge", version)]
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
    };
    let summary = run(&opts, setup)?;
    println!("{}", summary.to_json());
    Ok(())
}
