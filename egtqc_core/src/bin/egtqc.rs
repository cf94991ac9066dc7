//! `egtqc`: train, evaluate and benchmark EG-TQC policies.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand};
use egtqc_core::bench::bench_update;
use egtqc_core::checkpoint;
use egtqc_core::env;
use egtqc_core::eval::evaluate;
use egtqc_core::run_config::{Algo, RunConfig, PENDULUM_TOML};
use egtqc_core::trainer::{train_with, Prefill, TrainOptions};
use serde_json::json;

#[path = "egtqc/demo.rs"]
mod demo;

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
    /// Train a policy and write metrics, evaluations and checkpoints into --out.
    Train(TrainArgs),
    /// Evaluate a checkpoint with its deterministic policy.
    Eval(EvalArgs),
    /// Benchmarks.
    #[command(subcommand)]
    Bench(BenchCommand),
    /// Tasks.
    #[command(subcommand)]
    Env(EnvCommand),
    /// The whole system end to end: train, serve on ROS 2 while learning online and
    /// recording, evaluate the recorded session.
    Demo(demo::DemoArgs),
    /// Run a ROS 2 launch YAML file (launch_configs/) without a ROS install.
    Launch(egtqc_launch::cli::LaunchArgs),
    /// MCAP rosbags (rosbag2 folders or single .mcap files).
    #[command(subcommand)]
    Bag(BagCommand),
    /// Draw learning curves (mean ± std over runs of each algorithm) and the γ_H trace as SVG.
    Plot {
        /// Run directories (each with metrics.jsonl and summary.json).
        #[arg(required = true)]
        runs: Vec<PathBuf>,
        /// Output file (.svg, or .png rendered from the SVG).
        #[arg(long)]
        out: PathBuf,
        /// Figure title.
        #[arg(long, default_value = "EG-TQC vs TQC")]
        title: String,
        /// Draw only up to this environment step.
        #[arg(long)]
        until: Option<u64>,
    },
}

#[derive(Args)]
struct TrainArgs {
    /// Run configuration (TOML); defaults to the embedded Pendulum configuration.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Override the configured task.
    #[arg(long)]
    task: Option<String>,
    /// Learner: eg-tqc (entropy-guided γ_H) or tqc (fixed γ).
    #[arg(long, value_enum)]
    algo: Option<Algo>,
    /// tqc: the fixed discount; eg-tqc: the initial γ_H.
    #[arg(long)]
    gamma: Option<f64>,
    /// Override the number of environment steps.
    #[arg(long)]
    steps: Option<u64>,
    /// Override the seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Threads for the matrix products.
    #[arg(long)]
    threads: Option<usize>,
    /// Copies of the task stepped in parallel (one thread each); every round adds one step
    /// per copy and envs × updates_per_step gradient steps.
    #[arg(long)]
    envs: Option<usize>,
    /// Run directory.
    #[arg(long)]
    out: PathBuf,
    /// Continue the run in --out from its checkpoint.
    #[arg(long)]
    resume: bool,
    /// Do not draw the progress bar.
    #[arg(long)]
    no_progress: bool,
    /// Prefill the replay buffer with the transitions of recorded sessions (bag folders, or
    /// folders of per-node bag folders); updates start at once when they fill a batch.
    #[arg(long, num_args = 1..)]
    from_bag: Vec<PathBuf>,
    /// With --from-bag: learn from the recordings only (the task is stepped for evaluation
    /// only; each of --steps is one round of updates).
    #[arg(long, requires = "from_bag")]
    offline: bool,
}

#[derive(Args)]
struct EvalArgs {
    /// Checkpoint directory (a run's `checkpoint/`, or the run directory itself).
    checkpoint: PathBuf,
    /// Episodes to run.
    #[arg(long, default_value_t = 10)]
    episodes: usize,
    /// Evaluation seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

#[derive(Subcommand)]
enum BenchCommand {
    /// TQC updates per second (batch 256, obs 11, act 3, 2×256 MLPs, M = 25).
    Update {
        /// Number of critics N.
        #[arg(long, default_value_t = 2)]
        critics: usize,
        /// Threads.
        #[arg(long, default_value_t = 2)]
        threads: usize,
        /// Timed updates.
        #[arg(long, default_value_t = 300)]
        updates: usize,
        /// Untimed warm-up updates.
        #[arg(long, default_value_t = 30)]
        warmup: usize,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Replay buffer memory against the raw transition bytes, and push/sample throughput.
    Replay {
        /// Transitions (Hopper-sized: obs 11, act 3).
        #[arg(long, default_value_t = 1_000_000)]
        capacity: usize,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Bag write throughput (JointState, 10 joints) and Recorder::record caller cost.
    Bag {
        /// Messages per write path.
        #[arg(long, default_value_t = 200_000)]
        messages: u64,
        /// Messages recorded at 1 kHz for the paced caller-cost measurement.
        #[arg(long, default_value_t = 2_000)]
        paced: u64,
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
        #[arg(long, default_value_t = 20_000)]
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
        #[arg(long, value_delimiter = ',', default_value = "1,2,4")]
        envs: Vec<usize>,
        /// Environment steps per measurement (over all copies).
        #[arg(long, default_value_t = 20_000)]
        steps: usize,
        /// Print one JSON object per measurement, a line each.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Subcommand)]
enum BagCommand {
    /// Topics, types, counts, duration, size and compression of a bag.
    Info {
        /// Bag folder or .mcap file.
        bag: PathBuf,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Decode messages with their schemas and print them as JSON lines.
    Echo {
        /// Bag folder or .mcap file.
        bag: PathBuf,
        /// Only these topics (repeatable).
        #[arg(long)]
        topic: Vec<String>,
        /// At most this many messages.
        #[arg(long)]
        limit: Option<usize>,
    },
    /// Record ROS 2 topics over DDS (runs `egtqc-bag-dds record`; `record --help` for more).
    #[command(disable_help_flag = true)]
    Record {
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<std::ffi::OsString>,
    },
    /// Play a bag onto ROS 2 over DDS (runs `egtqc-bag-dds play`; `play --help` for more).
    #[command(disable_help_flag = true)]
    Play {
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<std::ffi::OsString>,
    },
    /// Per-episode returns and success, action statistics, γ_H/α traces and (with --policy)
    /// action divergence and critic calibration of a recorded session; writes report.md and
    /// SVG/PNG figures.
    Eval {
        /// Bag folder, .mcap file, or folder of bag folders (one per node).
        bag: PathBuf,
        /// Checkpoint (a run's `checkpoint/` or the run directory).
        #[arg(long)]
        policy: Option<PathBuf>,
        /// Task name, when no checkpoint gives it (is_success, size checks).
        #[arg(long)]
        task: Option<String>,
        /// Output folder; default BAG/report (BAG-report for an .mcap file).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Discount of the actual returns (default: the checkpoint's γ_H).
        #[arg(long)]
        gamma: Option<f64>,
        /// Print one JSON summary object.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Subcommand)]
enum EnvCommand {
    /// List the task names.
    List,
    /// Print the state JSON ({"qpos", "qvel", ...}) of a seeded reset.
    ResetState {
        /// Task name.
        #[arg(long)]
        task: String,
        /// Reset seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
    /// Replay actions from a given state; one JSON object per step.
    Rollout {
        /// Task name.
        #[arg(long)]
        task: String,
        /// State JSON as printed by `env reset-state`.
        #[arg(long)]
        init_state: PathBuf,
        /// Actions in the task's units, one JSON array per line.
        #[arg(long)]
        actions: PathBuf,
        /// Output file (JSON lines: obs, achieved_goal, desired_goal, reward, terminated, truncated).
        #[arg(long)]
        out: PathBuf,
    },
}

fn run_rollout(task: &str, init_state: &PathBuf, actions: &PathBuf, out: &PathBuf) -> Result<()> {
    use std::io::Write as _;
    let mut env = env::make(task)?;
    let text = std::fs::read_to_string(init_state)
        .with_context(|| format!("reading {}", init_state.display()))?;
    let state: env::SimState = serde_json::from_str(&text)
        .with_context(|| format!("{} is not a state JSON", init_state.display()))?;
    env.restore(&state)?;
    let lines = std::fs::read_to_string(actions)
        .with_context(|| format!("reading {}", actions.display()))?;
    let mut w = std::io::BufWriter::new(
        std::fs::File::create(out).with_context(|| format!("creating {}", out.display()))?,
    );
    let mut steps = 0usize;
    for (i, line) in lines
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
    {
        let action: Vec<f64> = serde_json::from_str(line).with_context(|| {
            format!(
                "{} line {}: not a JSON array of numbers",
                actions.display(),
                i + 1
            )
        })?;
        let step = env
            .step(&action)
            .with_context(|| format!("{} line {}", actions.display(), i + 1))?;
        let (achieved, desired) = match env.as_goal_env() {
            Some(g) => (json!(g.achieved_goal()), json!(g.desired_goal())),
            None => (serde_json::Value::Null, serde_json::Value::Null),
        };
        let record = json!({
            "obs": step.obs,
            "achieved_goal": achieved,
            "desired_goal": desired,
            "reward": step.reward,
            "terminated": step.terminated,
            "truncated": step.truncated,
        });
        writeln!(w, "{record}")?;
        steps += 1;
        if step.terminated || step.truncated {
            break;
        }
    }
    w.flush()?;
    println!("{steps} steps written to {}", out.display());
    Ok(())
}

fn run_train(args: TrainArgs) -> Result<()> {
    let mut config = match &args.config {
        Some(path) => RunConfig::load(path)?,
        None => RunConfig::parse(PENDULUM_TOML, "embedded pendulum.toml")?,
    };
    if let Some(task) = args.task {
        config.train.task = task;
    }
    if let Some(steps) = args.steps {
        config.train.steps = steps;
    }
    if let Some(seed) = args.seed {
        config.train.seed = seed;
    }
    if let Some(threads) = args.threads {
        config.train.threads = threads;
    }
    if let Some(envs) = args.envs {
        config.train.envs = envs;
    }
    if args.algo.is_some() || args.gamma.is_some() {
        let algo = args.algo.unwrap_or(config.algo());
        config = config.with_algo(algo, args.gamma)?;
    }
    config.validate()?;
    let prefill = if args.from_bag.is_empty() {
        None
    } else {
        let mut episodes = Vec::new();
        for bag in &args.from_bag {
            let session = egtqc_core::bag::episodes::load_session(bag)
                .with_context(|| format!("reading {}", bag.display()))?;
            for (b, w) in &session.warnings {
                tracing::warn!("{}: {w}", b.display());
            }
            episodes.extend(egtqc_core::bag::episodes::split_episodes(&session.steps));
        }
        Some(Prefill {
            episodes,
            offline: args.offline,
        })
    };
    let opts = TrainOptions {
        out: args.out.clone(),
        resume: args.resume,
        progress: !args.no_progress,
    };
    tracing::info!(task = %config.train.task, algo = config.algo().name(), seed = config.train.seed, steps = config.train.steps, "training");
    let summary = train_with(config, &opts, prefill.as_ref())
        .with_context(|| format!("training into {}", args.out.display()))?;
    if let Some(n) = summary.prefilled {
        println!(
            "loaded {n} recorded transitions from {} session(s){}",
            args.from_bag.len(),
            if args.offline { " (offline)" } else { "" }
        );
    }
    println!(
        "{} {} seed {}: {} steps, {} updates in {:.1} s; final eval return {:.2} (best {:.2}), γ_H {:.5}, α {:.4}",
        summary.task,
        summary.algo,
        summary.seed,
        summary.steps,
        summary.updates,
        summary.wall_s,
        summary.final_eval_mean_return,
        summary.best_eval_mean_return,
        summary.final_gamma,
        summary.final_alpha
    );
    if let Some(rate) = summary.final_success_rate {
        println!("final evaluation success rate: {rate:.3}");
    }
    println!("metrics: {}", args.out.join("metrics.jsonl").display());
    println!("checkpoint: {}", args.out.join("checkpoint").display());
    Ok(())
}

fn run_eval(args: EvalArgs) -> Result<()> {
    let dir = if args.checkpoint.join(checkpoint::META_FILE).exists() {
        args.checkpoint.clone()
    } else {
        args.checkpoint.join("checkpoint")
    };
    let ckpt =
        checkpoint::load(&dir).with_context(|| format!("loading checkpoint {}", dir.display()))?;
    if args.episodes == 0 {
        bail!("--episodes must be positive");
    }
    let task = ckpt.meta.config.train.task.clone();
    let mut env = env::make(&task)?;
    let mut learner = ckpt.learner;
    let result = evaluate(&mut learner, env.as_mut(), args.episodes, args.seed)?;
    if args.json {
        println!(
            "{}",
            json!({
                "task": task,
                "checkpoint": dir.display().to_string(),
                "episodes": args.episodes,
                "mean_return": result.mean(),
                "std_return": result.std(),
                "success_rate": result.success_rate(),
                "returns": result.returns,
                "updates": learner.updates(),
                "gamma": learner.discount().gamma(),
            })
        );
    } else {
        let success = result
            .success_rate()
            .map(|s| format!(", success rate {s:.3}"))
            .unwrap_or_default();
        println!(
            "{task}: mean return {:.2} ± {:.2} over {} episodes{success} ({} updates, γ_H {:.5})",
            result.mean(),
            result.std(),
            args.episodes,
            learner.updates(),
            learner.discount().gamma()
        );
    }
    Ok(())
}

/// Runs `egtqc-bag-dds SUBCOMMAND ARGS...` from egtqc's own folder, like a git/cargo
/// external subcommand: the DDS half of `egtqc bag` lives in its own crate because
/// egtqc_core must not depend on DDS.
fn forward_to_bag_dds(subcommand: &str, args: Vec<std::ffi::OsString>) -> Result<()> {
    let name = format!("egtqc-bag-dds{}", std::env::consts::EXE_SUFFIX);
    let exe = std::env::current_exe().context("locating the egtqc executable")?;
    let sibling = exe.parent().map(|d| d.join(&name)).unwrap_or_default();
    if !sibling.is_file() {
        bail!(
            "`egtqc bag {subcommand}` runs `{name}`, which is not next to egtqc (looked for {}); \
             build it with `cargo build --release -p egtqc_bag_dds`",
            sibling.display()
        );
    }
    let mut command = std::process::Command::new(&sibling);
    command.arg(subcommand).args(args);
    #[cfg(unix)]
    {
        use std::os::unix::process::CommandExt;
        let e = command.exec(); // returns only on failure
        Err(e).with_context(|| format!("running {}", sibling.display()))
    }
    #[cfg(not(unix))]
    {
        let status = command
            .status()
            .with_context(|| format!("running {}", sibling.display()))?;
        std::process::exit(status.code().unwrap_or(1));
    }
}

fn run_bag(cmd: BagCommand) -> Result<()> {
    use egtqc_core::bag::cli;
    match cmd {
        BagCommand::Record { args } => return forward_to_bag_dds("record", args),
        BagCommand::Play { args } => return forward_to_bag_dds("play", args),
        BagCommand::Info { bag, json } => {
            let text =
                cli::info(&bag, json).with_context(|| format!("reading {}", bag.display()))?;
            print!("{text}");
        }
        BagCommand::Echo { bag, topic, limit } => {
            let stdout = std::io::stdout();
            let mut out = std::io::BufWriter::new(stdout.lock());
            let warnings = cli::echo(&bag, &topic, limit, &mut out)
                .with_context(|| format!("reading {}", bag.display()))?;
            std::io::Write::flush(&mut out)?;
            for w in warnings {
                tracing::warn!("{}: {w}", bag.display());
            }
        }
        BagCommand::Eval {
            bag,
            policy,
            task,
            out,
            gamma,
            json,
        } => run_bag_eval(bag, policy, task, out, gamma, json)?,
    }
    Ok(())
}

fn run_bag_eval(
    bag: PathBuf,
    policy: Option<PathBuf>,
    task: Option<String>,
    out: Option<PathBuf>,
    gamma: Option<f64>,
    json: bool,
) -> Result<()> {
    use egtqc_core::bag::{eval, report};
    if let Some(g) = gamma {
        if !(g > 0.0 && g <= 1.0) {
            bail!("--gamma must be in (0, 1] (got {g})");
        }
    }
    let opts = eval::EvalOptions {
        policy,
        task,
        gamma,
    };
    let r =
        eval::evaluate_bag(&bag, &opts).with_context(|| format!("evaluating {}", bag.display()))?;
    for w in &r.warnings {
        tracing::warn!("{w}");
    }
    let out = out.unwrap_or_else(|| {
        if bag.is_dir() {
            bag.join("report")
        } else {
            let mut name = bag.file_stem().unwrap_or_default().to_os_string();
            name.push("-report");
            bag.with_file_name(name)
        }
    });
    let files = report::write_report(&r, &out)
        .with_context(|| format!("writing the report into {}", out.display()))?;
    if json {
        let mut v = serde_json::to_value(&r)?;
        v["report"] = json!(out.join("report.md").display().to_string());
        println!("{v}");
    } else {
        let s = &r.summary;
        println!(
            "{}: {} episodes ({} complete), {} transitions, mean return {:.3} ± {:.3}{}",
            bag.display(),
            s.episodes,
            s.complete_episodes,
            s.transitions,
            s.mean_return,
            s.std_return,
            s.success_rate
                .map(|x| format!(", success rate {x:.3}"))
                .unwrap_or_default()
        );
        if let Some(p) = &r.policy {
            println!(
                "policy: mean action divergence {:.4}; critic vs actual return: correlation {:.3}, mean error {:.3}",
                p.divergence.overall, p.calibration.correlation, p.calibration.mean_error
            );
        }
        println!(
            "report: {} ({} files)",
            out.join("report.md").display(),
            files.len()
        );
    }
    Ok(())
}

fn main() -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    match Cli::parse().command {
        Command::Train(args) => run_train(args),
        Command::Bag(cmd) => run_bag(cmd),
        Command::Bench(BenchCommand::Bag {
            messages,
            paced,
            json,
        }) => {
            if messages == 0 {
                bail!("--messages must be positive");
            }
            let r = egtqc_core::bag::bench::bench_bag(messages, paced, &std::env::temp_dir())
                .context("bag benchmark")?;
            if json {
                println!("{}", serde_json::to_string(&r)?);
            } else {
                print!("{}", r.table());
            }
            Ok(())
        }
        Command::Eval(args) => run_eval(args),
        Command::Demo(args) => demo::run(args),
        Command::Launch(args) => std::process::exit(egtqc_launch::cli::run(&args)?),
        Command::Bench(BenchCommand::Update {
            critics,
            threads,
            updates,
            warmup,
            json,
        }) => {
            if critics == 0 || threads == 0 || updates == 0 {
                bail!("--critics, --threads and --updates must be positive");
            }
            let r = bench_update(critics, threads, updates, warmup);
            if json {
                println!("{}", serde_json::to_string(&r)?);
            } else {
                println!(
                    "egtqc TQC update, N = {critics}, {threads} thread(s): {:.1} updates/s ({:.2} ms), {:.1} GFLOP/s = {:.0}% of measured SGEMM peak {:.1} GFLOP/s, peak RSS {:.1} MB",
                    r.updates_per_s,
                    r.ms_per_update,
                    r.update_gflops,
                    100.0 * r.fraction_of_peak,
                    r.sgemm_peak_gflops,
                    r.peak_rss_mb
                );
            }
            Ok(())
        }
        Command::Plot {
            runs,
            out,
            title,
            until,
        } => {
            let png = match out.extension().and_then(|e| e.to_str()) {
                Some("svg") => false,
                Some("png") => true,
                _ => bail!(
                    "--out must name an .svg or .png file (got {})",
                    out.display()
                ),
            };
            let curves = runs
                .iter()
                .map(|r| {
                    egtqc_core::plot::load_run(r)
                        .map(|c| match until {
                            Some(step) => c.until(step as f64),
                            None => c,
                        })
                        .with_context(|| format!("reading {}", r.join("metrics.jsonl").display()))
                })
                .collect::<Result<Vec<_>>>()?;
            let svg = egtqc_core::plot::learning_curves_svg(&curves, &title);
            if png {
                egtqc_core::raster::write_png(&svg, &out)
                    .with_context(|| format!("rendering {}", out.display()))?;
            } else {
                std::fs::write(&out, svg).with_context(|| format!("writing {}", out.display()))?;
            }
            println!("wrote {}", out.display());
            Ok(())
        }
        Command::Bench(BenchCommand::Replay { capacity, json }) => {
            if capacity == 0 {
                bail!("--capacity must be positive");
            }
            let r = egtqc_core::bench::bench_replay(capacity);
            if json {
                println!("{}", serde_json::to_string(&r)?);
            } else {
                println!(
                    "replay of {} transitions: {:.1} MB raw, resident growth {:.1} MB ({:.3}×), {:.2e} pushes/s, {:.0} batches of 256/s",
                    r.capacity, r.raw_mb, r.rss_growth_mb, r.ratio, r.pushes_per_s, r.batches_per_s
                );
            }
            Ok(())
        }
        Command::Bench(BenchCommand::Env { task, steps, json }) => {
            if steps == 0 {
                bail!("--steps must be positive");
            }
            let r = egtqc_core::bench_env::bench_env(&task, steps, 0)?;
            if json {
                println!("{}", serde_json::to_string(&r)?);
            } else {
                println!(
                    "egtqc {}: {:.0} env steps/s over {} steps ({} resets)",
                    r.task, r.steps_per_s, r.steps, r.resets
                );
            }
            Ok(())
        }
        Command::Bench(BenchCommand::Collect {
            task,
            envs,
            steps,
            json,
        }) => {
            if steps == 0 || envs.contains(&0) {
                bail!("--steps and every --envs value must be positive");
            }
            for n in envs {
                let r = egtqc_core::bench_env::bench_collect(&task, n, steps, 0)?;
                if json {
                    println!("{}", serde_json::to_string(&r)?);
                } else {
                    println!(
                        "egtqc {} collection, {n} env(s): {:.0} env steps/s over {} steps",
                        r.task, r.steps_per_s, r.steps
                    );
                }
            }
            Ok(())
        }
        Command::Env(EnvCommand::List) => {
            for name in env::task_names() {
                println!("{name}");
            }
            Ok(())
        }
        Command::Env(EnvCommand::ResetState { task, seed }) => {
            let mut env = env::make(&task)?;
            env.reset(seed);
            let state = env
                .snapshot()
                .with_context(|| format!("task {task} cannot report its state"))?;
            println!("{}", serde_json::to_string(&state)?);
            Ok(())
        }
        Command::Env(EnvCommand::Rollout {
            task,
            init_state,
            actions,
            out,
        }) => run_rollout(&task, &init_state, &actions, &out),
    }
}
