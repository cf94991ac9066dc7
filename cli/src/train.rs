//! `egtqc train`: one run from a run file, with command-line overrides.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::builder::{PossibleValuesParser, TypedValueParser};
use clap::Args;
use egtqc_analysis::episodes::{load_session, split_episodes, RecordedEpisodes};
use egtqc_core::checkpoint;
use egtqc_core::env::dynamics::Dynamics;
use egtqc_core::run_config::{Algo, Init, RunConfig, ShippedRunFile, TrainConfig};
use egtqc_core::trainer::{
    train_with, CallbackList, Prefill, TrainError, TrainOptions, TrainSummary,
};
use egtqc_summary::RunDir;

use crate::fault;
use crate::interrupt::StopOnSignal;
use crate::progress::ProgressBarCallback;

/// Arguments of `egtqc train`.
#[derive(Args)]
pub struct TrainArgs {
    /// Run configuration (TOML); without it, the shipped run file of the task's family
    /// (fetch.toml for fetch:*, dmc.toml for dmc:*, pendulum.toml otherwise).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Override the configured task.
    #[arg(long)]
    task: Option<String>,
    /// Learner: eg-tqc (entropy-guided γ_H) or tqc (fixed γ).
    #[arg(long, value_parser = algo_parser())]
    algo: Option<Algo>,
    /// tqc: the fixed discount; eg-tqc: the initial γ_H. In (0, 1].
    #[arg(long, value_parser = parse_discount)]
    gamma: Option<f64>,
    /// Override the number of environment steps.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    steps: Option<u64>,
    /// Override the seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Threads for the matrix products.
    #[arg(long, value_parser = positive_usize)]
    threads: Option<usize>,
    /// Copies of the task stepped in parallel (one thread each); every round adds one step
    /// per copy and envs × updates_per_step gradient steps.
    #[arg(long, value_parser = positive_usize)]
    envs: Option<usize>,
    /// Run directory.
    #[arg(long)]
    out: PathBuf,
    /// Continue the run in --out from its checkpoint (a periodic one, or the one a SIGINT or
    /// SIGTERM left at an episode end).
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
    /// Start from this checkpoint's trained policy (fine-tuning): its networks, optimiser
    /// states and γ_H, acting with it from the first step. Without --config the run file is
    /// the checkpoint's own.
    #[arg(long)]
    init: Option<PathBuf>,
    /// With --init: keep the checkpoint's replay buffer instead of starting with an empty one.
    #[arg(long, requires = "init")]
    init_replay: bool,
    /// Train on a shifted robot: `KEY=VALUE[,KEY=VALUE…]` with the keys of `sim_bridge
    /// --dynamics` (actuator_gain, action_delay, mass, friction, obs_noise); evaluations run on
    /// it too.
    #[arg(long)]
    dynamics: Option<Dynamics>,
}

/// `--algo`'s parser: the spellings of [`Algo::name`], listed in `--help`.
pub fn algo_parser() -> impl TypedValueParser<Value = Algo> {
    PossibleValuesParser::new(Algo::ALL.map(Algo::name))
        .map(|s| s.parse::<Algo>().expect("only listed values pass"))
}

/// A discount factor in (0, 1].
pub fn parse_discount(s: &str) -> Result<f64, String> {
    let g: f64 = s.parse().map_err(|e| format!("{e}"))?;
    if g > 0.0 && g <= 1.0 {
        Ok(g)
    } else {
        Err(format!("{g} is not in (0, 1]"))
    }
}

/// An integer ≥ 1.
pub fn positive_usize(s: &str) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(0) => Err("must be at least 1".into()),
        Ok(n) => Ok(n),
        Err(e) => Err(e.to_string()),
    }
}

/// The run file and the overrides, validated.
fn config(args: &TrainArgs) -> Result<RunConfig> {
    let init = args.init.as_deref().map(checkpoint::locate);
    let mut config = match (&args.config, &init) {
        (Some(path), _) => RunConfig::load(path)?,
        (None, Some(dir)) => {
            let meta = checkpoint::load_meta(dir)
                .with_context(|| format!("reading checkpoint {}", dir.display()))?;
            tracing::info!("no --config: using the run file of {}", dir.display());
            meta.config
        }
        (None, None) => {
            let task = args.task.as_deref().unwrap_or("pendulum");
            let file = ShippedRunFile::for_task(task);
            tracing::info!(
                "no --config: using the shipped {}.toml for {task}",
                file.name
            );
            file.config_for(task)?
        }
    };
    if let Some(task) = &args.task {
        config.train.task = task.clone();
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
    if let Some(dir) = init {
        config.train.init = Some(Init {
            checkpoint: dir,
            replay: args.init_replay,
        });
    }
    if let Some(dynamics) = args.dynamics {
        config.train.dynamics = dynamics;
    }
    if args.algo.is_some() || args.gamma.is_some() {
        let algo = args.algo.unwrap_or(config.algo());
        config = config.with_algo(algo, args.gamma)?;
    }
    config.validate()?;
    Ok(config)
}

/// The recorded sessions of `--from-bag`, split into episodes, for a run of `train` (which
/// turns them into its policy's steps if it trains with a time feature or action repeat).
fn recorded(bags: &[PathBuf], train: &TrainConfig) -> Result<RecordedEpisodes> {
    let mut episodes = Vec::new();
    for bag in bags {
        let session = load_session(bag).with_context(|| format!("reading {}", bag.display()))?;
        for (b, w) in &session.warnings {
            tracing::warn!("{}: {w}", b.display());
        }
        episodes.extend(split_episodes(&session.steps));
    }
    Ok(RecordedEpisodes::for_run(episodes, train))
}

/// How `egtqc train` ended, when nothing failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Ended {
    /// The run trained all its steps.
    Finished,
    /// SIGINT or SIGTERM stopped it at an episode end with a checkpoint, which `--resume`
    /// continues bit for bit: not an error, but not done either.
    Stopped,
}

impl Ended {
    /// The process's exit status: 0, or 130 for a stopped run (128 + SIGINT, what a shell
    /// reports for an interrupted command), so scripts and the sweep's pool tell it from a
    /// finished and from a failed run (1).
    pub fn exit_status(self) -> i32 {
        match self {
            Self::Finished => 0,
            Self::Stopped => 130,
        }
    }
}

/// Runs `egtqc train`.
pub fn run(args: TrainArgs) -> Result<Ended> {
    let config = config(&args)?;
    let recorded = if args.from_bag.is_empty() {
        None
    } else {
        Some(recorded(&args.from_bag, &config.train)?)
    };
    let prefill = recorded.as_ref().map(|r| Prefill {
        source: r,
        offline: args.offline,
    });
    let opts = TrainOptions {
        out: args.out.clone(),
        resume: args.resume,
        host: crate::provenance::host(),
    };
    tracing::info!(task = %config.train.task, algo = config.algo().name(), seed = config.train.seed, steps = config.train.steps, "training");
    let mut bar = ProgressBarCallback::new(!args.no_progress);
    let mut stop = StopOnSignal::install().context("installing the SIGINT/SIGTERM handlers")?;
    // Inert unless a fault-injection test sets its variables (see `fault`).
    let hooks = fault::Hooks::from_env(&args.out);
    let tasks = fault::HookedTasks::new(&egtqc_tasks::Registry, config.train.envs, &hooks);
    let mut marks = fault::MarkedRounds::new(hooks);
    let mut callback = CallbackList(vec![&mut bar, &mut marks, &mut stop]);
    let summary = match train_with(config, &opts, &tasks, prefill, &mut callback) {
        Ok(summary) => summary,
        Err(stop @ TrainError::Stopped { .. }) => {
            tracing::warn!("{stop}");
            return Ok(Ended::Stopped);
        }
        Err(e) => {
            return Err(
                anyhow::Error::new(e).context(format!("training into {}", args.out.display()))
            )
        }
    };
    print_summary(&args, &summary);
    Ok(Ended::Finished)
}

fn print_summary(args: &TrainArgs, summary: &TrainSummary) {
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
    let run = RunDir::new(&args.out);
    println!("metrics: {}", run.metrics().display());
    println!("checkpoint: {}", run.checkpoint().display());
}
