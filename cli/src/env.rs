//! `egtqc env`: the task registry, seeded reset states and action replays.

use std::io::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Subcommand;
use egtqc_core::env::SimState;
use serde_json::json;

/// `egtqc env …`.
#[derive(Subcommand)]
pub enum EnvCommand {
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

/// Runs `egtqc env …`.
pub fn run(cmd: EnvCommand) -> Result<()> {
    match cmd {
        EnvCommand::List => {
            for name in egtqc_tasks::task_names() {
                println!("{name}");
            }
            Ok(())
        }
        EnvCommand::ResetState { task, seed } => {
            let mut env = egtqc_tasks::make(&task)?;
            env.reset(seed);
            let state = env
                .snapshot()
                .with_context(|| format!("task {task} cannot report its state"))?;
            println!("{}", serde_json::to_string(&state)?);
            Ok(())
        }
        EnvCommand::Rollout {
            task,
            init_state,
            actions,
            out,
        } => rollout(&task, &init_state, &actions, &out),
    }
}

/// `env rollout`: restores `init_state`, then steps the actions of `actions` (JSON lines)
/// until the file or the episode ends, writing one JSON line per step into `out`.
fn rollout(task: &str, init_state: &Path, actions: &Path, out: &Path) -> Result<()> {
    let mut env = egtqc_tasks::make(task)?;
    let text = std::fs::read_to_string(init_state)
        .with_context(|| format!("reading {}", init_state.display()))?;
    let state: SimState = serde_json::from_str(&text)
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
