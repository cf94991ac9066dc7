//! `egtqc demo`: the whole system on one task, end to end.
//!
//! 1. trains an EG-TQC policy (or reuses the checkpoint of an earlier demo);
//! 2. launches `launch_configs/system.launch.yaml`: sim_bridge runs the task in real time,
//!    egtqc_node drives it with the policy and keeps learning, both record the session;
//! 3. evaluates the recorded session against the trained policy (`egtqc bag eval`);
//! 4. says where the checkpoint, the online checkpoint, the bags and the report are.

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{bail, Context, Result};
use clap::Args;
use egtqc_core::run_config::{RunConfig, ShippedRunFile};
use egtqc_core::trainer::{train, TrainOptions};

/// Options of `egtqc demo`.
#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Task (fetch:reach learns in a few minutes on 2 cores).
    #[arg(long, default_value = "fetch:reach")]
    task: String,
    /// Training steps before going online (default: 10000 for Fetch tasks, else the
    /// shipped configuration's).
    #[arg(long)]
    train_steps: Option<u64>,
    /// Seconds the policy drives the simulated robot online, learning and recording.
    #[arg(long, default_value_t = 60.0)]
    online_seconds: f64,
    /// Reuse OUT/train/checkpoint when it exists instead of training again.
    #[arg(long)]
    reuse: bool,
    /// Output folder.
    #[arg(long, default_value = "runs/demo")]
    out: PathBuf,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Launch file to run (default: the repository's launch_configs/system.launch.yaml).
    #[arg(long)]
    launch_file: Option<PathBuf>,
}

fn config_for(task: &str) -> Result<RunConfig> {
    let mut config = ShippedRunFile::for_task(task).config_for(task)?;
    if task.starts_with("fetch:") {
        config.train.steps = 10_000;
    }
    Ok(config)
}

fn default_launch_file() -> PathBuf {
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR"));
    manifest
        .parent()
        .unwrap_or(manifest)
        .join("launch_configs/system.launch.yaml")
}

fn step(n: u32, text: &str) {
    eprintln!("\n=== demo {n}/4: {text}");
}

pub fn run(args: DemoArgs) -> Result<()> {
    if !(args.online_seconds.is_finite() && args.online_seconds > 0.0) {
        bail!("--online-seconds must be > 0");
    }
    let train_dir = args.out.join("train");
    let checkpoint = train_dir.join("checkpoint");
    let session = args.out.join("session");
    let report = args.out.join("report");
    let launch_file = args.launch_file.clone().unwrap_or_else(default_launch_file);
    if !launch_file.is_file() {
        bail!(
            "launch file {} not found (run from the repository, or pass --launch-file)",
            launch_file.display()
        );
    }

    if args.reuse && checkpoint.join("meta.json").is_file() {
        step(1, &format!("reusing {}", checkpoint.display()));
        let meta = egtqc_core::checkpoint::load_meta(&checkpoint)?;
        if meta.config.train.task != args.task {
            bail!(
                "{} was trained on {}, not {}; drop --reuse",
                checkpoint.display(),
                meta.config.train.task,
                args.task
            );
        }
    } else {
        let mut config = config_for(&args.task)?;
        if let Some(steps) = args.train_steps {
            config.train.steps = steps;
        }
        config.train.seed = args.seed;
        config.train.threads = 2;
        config.validate()?;
        step(
            1,
            &format!(
                "training EG-TQC on {} for {} steps",
                args.task, config.train.steps
            ),
        );
        let opts = TrainOptions {
            out: train_dir.clone(),
            resume: false,
        };
        let mut bar = crate::progress::ProgressBarCallback::new(true);
        let s = train(config, &opts, &egtqc_tasks::Registry, &mut bar)
            .with_context(|| format!("training into {}", train_dir.display()))?;
        match s.final_success_rate {
            Some(rate) => eprintln!(
                "trained: final evaluation success rate {rate:.2}, γ_H {:.4}",
                s.final_gamma
            ),
            None => eprintln!(
                "trained: final evaluation return {:.1}, γ_H {:.4}",
                s.final_eval_mean_return, s.final_gamma
            ),
        }
    }

    step(
        2,
        &format!(
            "sim_bridge + egtqc_node on ROS 2 for {} s (learning online, recording)",
            args.online_seconds
        ),
    );
    if session.exists() {
        eprintln!("removing the previous demo session {}", session.display());
        std::fs::remove_dir_all(&session)
            .with_context(|| format!("removing {}", session.display()))?;
    }
    std::fs::create_dir_all(&session)?;
    let launch = egtqc_launch::cli::LaunchArgs {
        file: launch_file,
        overrides: vec![
            format!("checkpoint:={}", checkpoint.display()),
            format!("task:={}", args.task),
            format!("record:={}", session.display()),
            format!("duration:={}", args.online_seconds),
        ],
        dry_run: false,
        show_args: false,
        grace: 10.0,
    };
    let code = egtqc_launch::cli::run(&launch)?;
    if code != 0 {
        bail!("the launched nodes exited with code {code}");
    }

    step(
        3,
        "evaluating the recorded session against the trained policy",
    );
    let exe = std::env::current_exe().context("locating the egtqc binary")?;
    let status = Command::new(exe)
        .args(["bag", "eval"])
        .arg(&session)
        .arg("--policy")
        .arg(&checkpoint)
        .arg("--out")
        .arg(&report)
        .status()
        .context("running egtqc bag eval")?;
    if !status.success() {
        bail!("egtqc bag eval failed ({status})");
    }

    step(4, "outputs");
    let online = checkpoint.with_file_name("checkpoint-online");
    println!("checkpoint (trained):      {}", checkpoint.display());
    println!("checkpoint (after online): {}", online.display());
    println!(
        "training metrics:          {}",
        train_dir.join("metrics.jsonl").display()
    );
    println!(
        "session bags:              {}/{{sim_bridge,egtqc_policy}}",
        session.display()
    );
    println!(
        "report:                    {}",
        report.join("report.md").display()
    );
    let mut plots: Vec<_> = std::fs::read_dir(&report)
        .map(|d| d.filter_map(|e| e.ok().map(|e| e.path())).collect())
        .unwrap_or_default();
    plots.retain(|p| p.extension().is_some_and(|e| e == "png"));
    plots.sort();
    for p in plots {
        println!("plot:                      {}", p.display());
    }
    Ok(())
}
