//! `egtqc_node`: serves an EG-TQC checkpoint on ROS 2 (node `egtqc_policy`) and keeps learning.
//!
//! ```text
//! egtqc_node --checkpoint runs/demo/checkpoint [--task fetch:reach] [--record DIR]
//!            [--duration S] [--network loopback|all|IP,...]
//!            [--ros-args -p learning:=true -p deterministic:=false -p updates_per_step:=1]
//! ```

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Parser;
use egtqc_launch::ros_args::RosArgs;
use egtqc_node::load::load;
use egtqc_node::node::{run, PolicyOptions};
use egtqc_node::params::PolicyParams;
use egtqc_ros::cli::SessionArgs;
use egtqc_ros::{node_setup, topics};

/// ROS 2 node serving an EG-TQC policy that keeps learning online.
#[derive(Parser, Debug)]
#[command(name = "egtqc_node", version)]
struct Cli {
    /// Checkpoint folder (from `egtqc train`: RUN/checkpoint).
    #[arg(long)]
    checkpoint: PathBuf,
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
    let loaded = load(&cli.checkpoint, cli.task.as_deref())?;
    let params = PolicyParams::declare(
        &cli.checkpoint.display().to_string(),
        &loaded.interface.action_low,
        &loaded.interface.action_high,
    );
    let setup = node_setup(topics::POLICY_NODE, &ros, params)?;
    let opts = PolicyOptions {
        task: cli.task,
        checkpoint: cli.checkpoint,
        domain_id: session.domain_id,
        network: session.network,
        duration: session.duration,
        record: session.record,
        seed: cli.seed,
        learner_threads: cli.learner_threads.max(1),
        sync_interval: cli.sync_interval.max(1),
    };
    let summary = run(&opts, loaded, setup)?;
    println!("{}", summary.to_json());
    Ok(())
}
