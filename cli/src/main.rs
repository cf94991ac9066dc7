//! `egtqc`: train, evaluate, analyse, benchmark and demonstrate EG-TQC policies.
//!
//! One module per subcommand; this file only parses and dispatches.

mod adaptation;
mod bag;
mod bench;
mod checkpoint;
mod demo;
mod env;
mod eval;
mod export;
mod fault;
mod interrupt;
mod plot;
mod progress;
mod provenance;
#[cfg(test)]
mod reference;
mod report;
mod robot_config;
mod security;
mod sweep;
mod train;
mod zoo;

use anyhow::Result;
use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "egtqc",
    version,
    about = "EG-TQC: TQC with an entropy-guided discount factor"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Train a policy and write metrics, evaluations and checkpoints into --out. SIGINT or
    /// SIGTERM (Ctrl-C, a batch system's preemption) stops it at the next episode end with a
    /// checkpoint, which --resume continues bit for bit; it then exits with status 130.
    Train(train::TrainArgs),
    /// Evaluate a checkpoint with its deterministic policy.
    Eval(eval::EvalArgs),
    /// Checkpoints: what one holds, and upgrading old ones.
    #[command(subcommand)]
    Checkpoint(checkpoint::CheckpointCommand),
    /// Benchmarks.
    #[command(subcommand)]
    Bench(bench::BenchCommand),
    /// Tasks.
    #[command(subcommand)]
    Env(env::EnvCommand),
    /// The whole system end to end: train, serve on ROS 2 while learning online and
    /// recording, evaluate the recorded session.
    Demo(demo::DemoArgs),
    /// Run a ROS 2 launch YAML file (launch_configs/) without a ROS install.
    Launch(egtqc_launch::cli::LaunchArgs),
    /// MCAP rosbags (rosbag2 folders or single .mcap files).
    #[command(subcommand)]
    Bag(bag::BagCommand),
    /// Draw learning curves (mean ± std over runs of each algorithm) and the γ_H trace.
    Plot(plot::PlotArgs),
    /// Train every run of a grid (tasks × variants × seeds) on a local pool, or submit them
    /// as one Slurm job array (--slurm); resumably.
    Sweep(sweep::SweepArgs),
    /// Aggregate runs: IQM, probability of improvement, performance profiles (rliable).
    Report(report::ReportArgs),
    /// DDS Security: SROS2-layout keystores and enclaves (feature `security`).
    #[command(subcommand)]
    Security(security::SecurityCommand),
    /// The robot file of a task or checkpoint: the policy's input and output through standard
    /// ROS 2 interfaces (JointState, tf, sensors, odometry; a forward command controller).
    RobotConfig(robot_config::RobotConfigArgs),
    /// A checkpoint's policy for other runtimes (ONNX).
    #[command(subcommand)]
    Export(export::ExportCommand),
}

/// Lets a closed stdout end the process quietly, as it ends any Unix tool (`egtqc … | head`):
/// Rust ignores SIGPIPE by default, which turns the closed pipe into a panic in `println!`.
#[allow(unsafe_code)]
fn exit_quietly_on_closed_pipe() {
    // SAFETY: called first thing in `main`, before any other thread exists, and SIG_DFL is a
    // valid disposition for SIGPIPE; no Rust state depends on the previous handler.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

fn main() -> Result<()> {
    use tracing_subscriber::layer::SubscriberExt;
    use tracing_subscriber::util::SubscriberInitExt;
    exit_quietly_on_closed_pipe();
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        // Colour codes only for a terminal (or RCUTILS_COLORIZED_OUTPUT=1): logs redirected
        // to files (a sweep's train.log) stay plain text.
        .with_ansi(egtqc_launch::logging::colour(
            std::io::IsTerminal::is_terminal(&std::io::stderr()),
        ))
        .finish()
        .with(egtqc_launch::logging::filter_from_env("info"))
        .init();
    match Cli::parse().command {
        Command::Train(args) => match train::run(args)? {
            train::Ended::Finished => Ok(()),
            stopped => std::process::exit(stopped.exit_status()),
        },
        Command::Eval(args) => eval::run(args),
        Command::Checkpoint(cmd) => checkpoint::run(cmd),
        Command::Bench(cmd) => bench::run(cmd),
        Command::Env(cmd) => env::run(cmd),
        Command::Demo(args) => demo::run(args),
        Command::Launch(args) => std::process::exit(egtqc_launch::cli::run(&args)?),
        Command::Bag(cmd) => bag::run(cmd),
        Command::Plot(args) => plot::run(args),
        Command::Sweep(args) => sweep::run(args),
        Command::Report(args) => report::run(args),
        Command::Security(cmd) => security::run(cmd),
        Command::Export(cmd) => export::run(cmd),
        Command::RobotConfig(args) => robot_config::run(args),
    }
}
