//! `egtqc eval`: the deterministic policy of a checkpoint on its task.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use egtqc_core::checkpoint;
use egtqc_core::env::dynamics::Dynamics;
use egtqc_core::env::{ShiftedTasks, TaskRegistry};
use egtqc_core::eval::evaluate;
use serde_json::json;

use crate::train::positive_usize;

/// Arguments of `egtqc eval`.
#[derive(Args)]
pub struct EvalArgs {
    /// Checkpoint directory (a run's `checkpoint/`, or the run directory itself).
    checkpoint: PathBuf,
    /// Episodes to run.
    #[arg(long, default_value_t = 10, value_parser = positive_usize)]
    episodes: usize,
    /// Evaluation seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Evaluate on a shifted robot: `KEY=VALUE[,KEY=VALUE…]` with the keys of `sim_bridge
    /// --dynamics` (actuator_gain, action_delay, mass, friction, obs_noise).
    #[arg(long, default_value = "none")]
    dynamics: Dynamics,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

/// Runs `egtqc eval`.
pub fn run(args: EvalArgs) -> Result<()> {
    let dir = checkpoint::locate(&args.checkpoint);
    let ckpt =
        checkpoint::load(&dir).with_context(|| format!("loading checkpoint {}", dir.display()))?;
    let task = ckpt.meta.config.train.task.clone();
    // The checkpoint's own wrappers (`train.action_repeat`, `train.action_history`,
    // `train.time_feature`): its policy reads the observation they build and acts at their
    // pace, so it is evaluated on the task it was trained on. The robot is `--dynamics`'s.
    // With action repeat a return is still the sum of every task reward of the episode.
    let tasks = ShiftedTasks {
        dynamics: args.dynamics,
        ..ShiftedTasks::for_run(&egtqc_tasks::Registry, &ckpt.meta.config.train)
    };
    let mut env = tasks
        .make(&task)
        .with_context(|| format!("making {task} with dynamics {}", args.dynamics))?;
    let mut learner = ckpt.learner;
    let result = evaluate(&mut learner, env.as_mut(), args.episodes, args.seed)?;
    if args.json {
        println!(
            "{}",
            json!({
                "task": task,
                "dynamics": args.dynamics.to_string(),
                "checkpoint": dir.display().to_string(),
                "episodes": args.episodes,
                "mean_return": result.mean(),
                "std_return": result.std(),
                "success_rate": result.success_rate(),
                "returns": result.returns,
                "updates": learner.updates(),
                "gamma": learner.discount().gamma(),
                "normalized_inputs": learner.normalizer().is_some(),
            })
        );
    } else {
        let success = result
            .success_rate()
            .map(|s| format!(", success rate {s:.3}"))
            .unwrap_or_default();
        println!(
            "{task}{}: mean return {:.2} ± {:.2} over {} episodes{success} ({} updates, γ_H {:.5})",
            shift_label(&args.dynamics),
            result.mean(),
            result.std(),
            args.episodes,
            learner.updates(),
            learner.discount().gamma()
        );
    }
    Ok(())
}

/// ` (dynamics …)` after the task's name when the robot is shifted, nothing otherwise.
fn shift_label(dynamics: &Dynamics) -> String {
    if dynamics.is_identity() {
        String::new()
    } else {
        format!(" (dynamics {dynamics})")
    }
}
