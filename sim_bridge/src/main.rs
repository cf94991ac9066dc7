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
use egtqc_ros::params::TypedParams;
use egtqc_ros::{node_setup, topics};
use sim_bridge::cli::BridgeCli;
use sim_bridge::node::{parameters, run, BridgeOptions};
use sim_bridge::params::BridgeParams;
use sim_bridge::report::Summary;

fn main() -> ExitCode {
    egtqc_ros::cli::init_logging();
    egtqc_ros::cli::exit_with("sim_bridge", real_main)
}

fn real_main() -> Result<()> {
    let argv: Vec<String> = std::env::args().skip(1).collect();
    let (program, ros) = RosArgs::from_argv(&argv).context("parsing --ros-args")?;
    let cli = BridgeCli::parse_from(std::iter::once("sim_bridge".to_string()).chain(program));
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
