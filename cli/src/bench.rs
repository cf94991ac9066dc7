//! `egtqc bench`: the measurements of `egtqc_bench`, printed as a line or as JSON.

use anyhow::{Context, Result};
use clap::Subcommand;
use egtqc_bench::{bag, collect, inference, train, update, wal};

use crate::train::positive_usize;

/// `egtqc bench …`.
#[derive(Subcommand)]
pub enum BenchCommand {
    /// TQC updates per second (batch 256, obs 11, act 3, 2×256 MLPs, M = 25).
    Update {
        /// Number of critics N.
        #[arg(long, default_value_t = 2, value_parser = positive_usize)]
        critics: usize,
        /// Threads.
        #[arg(long, default_value_t = 2, value_parser = positive_usize)]
        threads: usize,
        /// Timed updates.
        #[arg(long, default_value_t = 300, value_parser = positive_usize)]
        updates: usize,
        /// Untimed warm-up updates.
        #[arg(long, default_value_t = 30)]
        warmup: usize,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Steps per second of a real training run (one update per step) after its random
    /// warm-up, beside the bare update rate of `bench update`.
    Train {
        /// Task name (see `egtqc env list`); the run file is the task family's shipped one.
        #[arg(long, default_value = "dmc:walker-walk")]
        task: String,
        /// Random warm-up steps before the timed ones.
        #[arg(long, default_value_t = 1_000, value_parser = clap::value_parser!(u64).range(256..))]
        warmup: u64,
        /// Timed steps.
        #[arg(long, default_value_t = 2_000, value_parser = clap::value_parser!(u64).range(1..))]
        steps: u64,
        /// Threads of the run.
        #[arg(long, default_value_t = 1, value_parser = positive_usize)]
        threads: usize,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Latency of one request to a deployed policy: deterministic action (actor only) and
    /// action with its return distribution (as `get_action` answers), default networks.
    Inference {
        /// Task name (see `egtqc env list`): sets the input and action sizes.
        #[arg(long)]
        task: String,
        /// Timed calls per measurement.
        #[arg(long, default_value_t = 20_000, value_parser = positive_usize)]
        calls: usize,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Replay buffer memory against the raw transition bytes, and push/sample throughput.
    Replay {
        /// Transitions (Hopper-sized: obs 11, act 3).
        #[arg(long, default_value_t = 1_000_000, value_parser = positive_usize)]
        capacity: usize,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Bag write throughput (JointState, 10 joints) and Recorder::record caller cost.
    Bag {
        /// Messages per write path.
        #[arg(long, default_value_t = 200_000, value_parser = clap::value_parser!(u64).range(1..))]
        messages: u64,
        /// Messages recorded at 1 kHz for the paced caller-cost measurement.
        #[arg(long, default_value_t = 2_000)]
        paced: u64,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// What the policy node's write-ahead log costs per event handed to the learner.
    Wal {
        /// Records appended.
        #[arg(long, default_value_t = 20_000, value_parser = clap::value_parser!(u64).range(1..))]
        records: u64,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Environment steps per second with uniformly random actions (reset + step timed).
    Env {
        /// Task name (see `egtqc env list`).
        #[arg(long)]
        task: String,
        /// Timed steps.
        #[arg(long, default_value_t = 20_000, value_parser = positive_usize)]
        steps: usize,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Steps per second of the trainer's collection with 1, 2, ... parallel copies of a task
    /// (random actions, stored in a replay buffer; wall clock).
    Collect {
        /// Task name (see `egtqc env list`).
        #[arg(long)]
        task: String,
        /// Numbers of copies to measure, comma-separated.
        #[arg(long, value_delimiter = ',', default_value = "1,2,4", value_parser = positive_usize)]
        envs: Vec<usize>,
        /// Environment steps per measurement (over all copies).
        #[arg(long, default_value_t = 20_000, value_parser = positive_usize)]
        steps: usize,
        /// Print one JSON object per measurement, a line each.
        #[arg(long)]
        json: bool,
    },
}

/// Prints `value` as one JSON line, or `line()` for people.
fn print<T: serde::Serialize>(json: bool, value: &T, line: impl FnOnce() -> String) -> Result<()> {
    if json {
        println!("{}", serde_json::to_string(value)?);
    } else {
        println!("{}", line());
    }
    Ok(())
}

/// Runs `egtqc bench …`.
pub fn run(cmd: BenchCommand) -> Result<()> {
    match cmd {
        BenchCommand::Update {
            critics,
            threads,
            updates,
            warmup,
            json,
        } => {
            let r = update::bench_update(critics, threads, updates, warmup);
            print(json, &r, || {
                format!(
                "egtqc TQC update, N = {critics}, {threads} thread(s): {:.1} updates/s ({:.2} ms), {:.1} GFLOP/s = {:.0}% of measured SGEMM peak {:.1} GFLOP/s, peak RSS {:.1} MB",
                r.updates_per_s,
                r.ms_per_update,
                r.update_gflops,
                100.0 * r.fraction_of_peak,
                r.sgemm_peak_gflops,
                r.peak_rss_mb
            )
            })
        }
        BenchCommand::Train {
            task,
            warmup,
            steps,
            threads,
            json,
        } => {
            let scratch = tempfile::tempdir().context("creating a scratch run folder")?;
            let r = train::bench_train(&task, warmup, steps, threads, scratch.path())
                .with_context(|| format!("training {task} for the benchmark"))?;
            print(json, &r, || {
                format!(
                    "egtqc train {}, {} thread(s): {:.1} steps/s over {} steps after {} warm-up steps (one update per step)",
                    r.task, r.threads, r.steps_per_s, r.timed_steps, r.warmup_steps
                )
            })
        }
        BenchCommand::Inference { task, calls, json } => {
            let r = inference::bench_inference(&task, calls)?;
            print(json, &r, || {
                format!(
                    "egtqc {} inference (input {}, action {}): action p50 {:.1} µs, p99 {:.1} µs; with return distribution p50 {:.1} µs, p99 {:.1} µs",
                    r.task, r.input_dim, r.act_dim, r.action_p50_us, r.action_p99_us, r.decide_p50_us, r.decide_p99_us
                )
            })
        }
        BenchCommand::Replay { capacity, json } => {
            let r = update::bench_replay(capacity);
            print(json, &r, || {
                format!(
                "replay of {} transitions: {:.1} MB raw, resident growth {:.1} MB ({:.3}×), {:.2e} pushes/s, {:.0} batches of 256/s",
                r.capacity, r.raw_mb, r.rss_growth_mb, r.ratio, r.pushes_per_s, r.batches_per_s
            )
            })
        }
        BenchCommand::Bag {
            messages,
            paced,
            json,
        } => {
            let r =
                bag::bench_bag(messages, paced, &std::env::temp_dir()).context("bag benchmark")?;
            if json {
                println!("{}", serde_json::to_string(&r)?);
            } else {
                print!("{}", r.table());
            }
            Ok(())
        }
        BenchCommand::Wal { records, json } => {
            let r = wal::bench_wal(records, &std::env::temp_dir())
                .context("write-ahead log benchmark")?;
            if json {
                println!("{}", serde_json::to_string(&r)?);
            } else {
                print!("{}", r.table());
            }
            Ok(())
        }
        BenchCommand::Env { task, steps, json } => {
            let r = collect::bench_env(&task, steps, 0)?;
            print(json, &r, || {
                format!(
                    "egtqc {}: {:.0} env steps/s over {} steps ({} resets)",
                    r.task, r.steps_per_s, r.steps, r.resets
                )
            })
        }
        BenchCommand::Collect {
            task,
            envs,
            steps,
            json,
        } => {
            for n in envs {
                let r = collect::bench_collect(&task, n, steps, 0)?;
                print(json, &r, || {
                    format!(
                        "egtqc {} collection, {n} env(s): {:.0} env steps/s over {} steps",
                        r.task, r.steps_per_s, r.steps
                    )
                })?;
            }
            Ok(())
        }
    }
}
