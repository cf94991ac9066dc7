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
use egtqc_node::cli::LearnerCli;
use egtqc_node::fleet::learner::{run, LearnerOptions, LEARNER_NODE};
use egtqc_node::online::AutosavePlan;
use egtqc_node::summary::Summary;
use egtqc_ros::node_setup;

fn main() -> ExitCode {
    egtqc_ros::cli::init_logging();
    egtqc_ros::cli::exit_with(LEARNER_NODE, real_main)
}

fn real_main() -> Result<()> {
    let argv: Vec<String> = std::env::args().skip(1).collect();
    let (program, ros) = RosArgs::from_argv(&argv).context("parsing --ros-args")?;
    let cli = LearnerCli::parse_from(std::iter::once(LEARNER_NODE.to_string()).chain(program));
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
