//! `egtqc-bag-dds`: the DDS half of `egtqc bag` (the `egtqc` CLI forwards `bag record` and
//! `bag play` here).
//!
//! ```text
//! egtqc-bag-dds record -o DIR [--duration S] [--all] [--network loopback|all|IP,...] TOPIC...
//! egtqc-bag-dds play BAG [--rate R] [--loop] [--topics T...] [--wait-for-subscribers N]
//!                        [--wait-timeout S] [--delay S] [--network ...]
//! ```
//! The domain is `ROS_DOMAIN_ID`; DDS stays on loopback unless `--network` says otherwise.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use egtqc_bag::WriterOptions;
use egtqc_bag_dds::{play, record, PlayOptions, RecordOptions};
use egtqc_ros::{domain_id_from_env, open_context, Network, Stop};

/// Record ROS 2 topics into an MCAP rosbag, or play one back, over DDS.
#[derive(Parser, Debug)]
#[command(name = "egtqc bag", version)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Record topics (raw CDR) into a rosbag2 MCAP folder until Ctrl-C/SIGTERM/--duration.
    Record {
        /// Bag folder to create (must not exist, or be empty).
        #[arg(short, long)]
        output: PathBuf,
        /// Stop after this many seconds.
        #[arg(long)]
        duration: Option<f64>,
        /// Record every topic that appears (topics given are then ignored).
        #[arg(short, long)]
        all: bool,
        /// DDS interfaces: `loopback` (default), `all`, or comma-separated addresses.
        #[arg(long, default_value = "loopback")]
        network: String,
        /// Topics to record (`/name` or `name`).
        topics: Vec<String>,
    },
    /// Republish a bag's messages at the recorded pace.
    Play {
        /// Bag folder or .mcap file.
        bag: PathBuf,
        /// Speed factor (2 = twice as fast).
        #[arg(short, long, default_value_t = 1.0)]
        rate: f64,
        /// Start over at the end until stopped.
        #[arg(short = 'l', long = "loop")]
        looped: bool,
        /// Only these topics.
        #[arg(long, num_args = 1..)]
        topics: Vec<String>,
        /// Before playing, wait until every topic has this many subscribers (0: don't wait).
        #[arg(long, default_value_t = 0)]
        wait_for_subscribers: usize,
        /// The longest wait of --wait-for-subscribers, in seconds (then it plays anyway).
        #[arg(long, default_value_t = 30.0)]
        wait_timeout: f64,
        /// Sleep this many seconds before the first message.
        #[arg(long, default_value_t = 0.0)]
        delay: f64,
        /// DDS interfaces: `loopback` (default), `all`, or comma-separated addresses.
        #[arg(long, default_value = "loopback")]
        network: String,
    },
}

fn main() -> ExitCode {
    egtqc_ros::cli::init_logging();
    egtqc_ros::cli::exit_with("egtqc bag", real_main)
}

fn seconds(flag: &str, s: f64) -> Result<Duration> {
    Duration::try_from_secs_f64(s).with_context(|| format!("{flag} {s} is not a duration"))
}

fn real_main() -> Result<()> {
    match Cli::parse().command {
        Command::Record {
            output,
            duration,
            all,
            network,
            topics,
        } => {
            let duration = duration.map(|d| seconds("--duration", d)).transpose()?;
            let stop = Stop::install(duration).context("installing signal handlers")?;
            let ctx = context(&network)?;
            let options = RecordOptions {
                output: output.clone(),
                topics,
                all,
                writer: WriterOptions::default(),
            };
            let summary = record(&ctx.domain_participant(), &options, &stop)
                .with_context(|| format!("recording {}", output.display()))?;
            println!(
                "recorded {} messages on {} topics into {}",
                summary.message_count,
                summary.topics.len(),
                summary.folder.display()
            );
        }
        Command::Play {
            bag,
            rate,
            looped,
            topics,
            wait_for_subscribers,
            wait_timeout,
            delay,
            network,
        } => {
            let options = PlayOptions {
                bag: bag.clone(),
                rate,
                looped,
                topics,
                wait_for_subscribers,
                wait_timeout: seconds("--wait-timeout", wait_timeout)?,
                delay: seconds("--delay", delay)?,
            };
            let stop = Stop::install(None).context("installing signal handlers")?;
            let ctx = context(&network)?;
            let report = play(&ctx.domain_participant(), &options, &stop)
                .with_context(|| format!("playing {}", bag.display()))?;
            println!(
                "published {} messages ({} skipped, {} passes)",
                report.published, report.skipped, report.passes
            );
        }
    }
    Ok(())
}

fn context(network: &str) -> Result<ros2_client::Context> {
    let network: Network = network.parse()?;
    let domain = domain_id_from_env()?;
    tracing::info!(domain, ?network, "DDS participant");
    open_context(domain, &network).context("opening the DDS participant")
}
