//! `egtqc_learner`: the fleet's learner. Takes the experience of every edge (policy nodes
//! started with `--fleet-robot ID`) on `/fleet/experience`, trains, and publishes each new
//! policy version on `/fleet/policy` for the edges to serve (see `egtqc_node::fleet`).
//!
//!     egtqc_learner --checkpoint RUN/checkpoint [--duration S] [--save-directory DIR]
//!                   [--autosave-dir DIR --autosave-seconds S] [--updates-per-step N]

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Context, Result};
use clap::Parser;
use egtqc_launch::ros_args::RosArgs;
use egtqc_node::fleet::learner::{run, LearnerOptions, LEARNER_NODE};
use egtqc_node::online::AutosavePlan;
use egtqc_node::summary::Summary;
use egtqc_ros::cli::SessionArgs;
use egtqc_ros::node_setup;

/// The fleet learner: many robots' experience in, policy versions out, over DDS.
#[derive(Parser, Debug)]
#[command(name = "egtqc_learner", version)]
struct Cli {
    /// Checkpoint the fleet starts from (from `egtqc train`, or this learner's autosave).
    #[arg(long)]
    checkpoint: PathBuf,
    #[command(flatten)]
    session: SessionArgs,
    /// Seed of the learner's minibatches.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Threads of the learner's matrix products.
    #[arg(long, default_value_t = 1)]
    threads: usize,
    /// Publish a new policy version every this many updates.
    #[arg(long, default_value_t = 50)]
    sync_interval: u64,
    /// Gradient updates per stored transition (the fleet's update-to-data ratio).
    #[arg(long, default_value_t = 1)]
    updates_per_step: u64,
    /// Autosave into this folder (replaced whole by each save).
    #[arg(long)]
    autosave_dir: Option<PathBuf>,
    /// Autosave every this many seconds (with --autosave-dir).
    #[arg(long, default_value_t = 60.0)]
    autosave_seconds: f64,
    /// Save the learner's checkpoint here on exit (empty: no exit save; launch files pass
    /// `''` for that, which clap's path parser would refuse).
    #[arg(long, value_parser = clap::builder::OsStringValueParser::new())]
    save_directory: Option<std::ffi::OsString>,
}

fn main() -> ExitCode {
    egtqc_ros::cli::init_logging();
    egtqc_ros::cli::exit_with(LEARNER_NODE, real_main)
}

fn real_main() -> Result<()> {
    let argv: Vec<String> = std::env::args().skip(1).collect();
    let (program, ros) = RosArgs::from_argv(&argv).context("parsing --ros-args")?;
    let cli = Cli::parse_from(std::iter::once(LEARNER_NODE.to_string()).chain(program));
    let session = cli.session.resolve()?;
    anyhow::ensure!(
        session.record.is_none(),
        "egtqc_learner records nothing: its edges record their robots (--record on them)"
    );
    anyhow::ensure!(
        cli.autosave_seconds.is_finite() && cli.autosave_seconds > 0.0,
        "--autosave-seconds must be > 0, not {}",
        cli.autosave_seconds
    );
    let autosave = match cli.autosave_dir {
        Some(dir) => AutosavePlan {
            dir,
            every_transitions: 0,
            every: Some(Duration::from_secs_f64(cli.autosave_seconds)),
        },
        None => AutosavePlan::off(),
    };
    let setup = node_setup(LEARNER_NODE, &ros, Vec::new())?;
    let opts = LearnerOptions {
        checkpoint: cli.checkpoint,
        domain_id: session.domain_id,
        network: session.network,
        duration: session.duration,
        seed: cli.seed,
        threads: cli.threads.max(1),
        sync_interval: cli.sync_interval.max(1),
        updates_per_step: cli.updates_per_step,
        autosave,
        save_directory: cli
            .save_directory
            .filter(|d| !d.is_empty())
            .map(PathBuf::from),
    };
    let summary = run(&opts, setup).context("the fleet learner")?;
    println!("{}", summary.to_json());
    Ok(())
}
