//! `egtqc robot-config`: the robot file of a shipped task (or of a checkpoint's task), so a
//! user deploying on a robot with standard interfaces starts from a file that runs and edits
//! the topics, joints and frames to their robot's. The file's terms come from
//! `egtqc_tasks::robot_file`; this module checks them against the policy's sizes and writes.
//! A checkpoint trained with `train.action_history = K` gets the `action_history` term of
//! length K last, where the trainer appended the past actions. One trained with
//! `train.time_feature` or `train.action_repeat` gets the robot's file: the robot's own
//! observation (the node appends the time left) and sizes (the node holds repeated actions).

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use egtqc_core::checkpoint;
use egtqc_robot::RobotFile;

/// Arguments of `egtqc robot-config`.
#[derive(Args)]
#[command(group(clap::ArgGroup::new("source").required(true).args(["task", "checkpoint"])))]
pub struct RobotConfigArgs {
    /// A registry task (`dmc:walker-walk`).
    #[arg(long)]
    task: Option<String>,
    /// A checkpoint directory (or its run folder): its task, and its input and action sizes
    /// checked against the file.
    #[arg(long)]
    checkpoint: Option<PathBuf>,
    /// Write the file here instead of printing it.
    #[arg(short, long)]
    out: Option<PathBuf>,
    /// The robot holds at an episode's end until this std_srvs/Trigger service resets it
    /// (`robot.reset`; sim_bridge: `/sim_bridge/reset` with `-p episode_end:=hold`): the
    /// node then ends the episodes and calls it.
    #[arg(long, value_name = "SERVICE")]
    reset_service: Option<String>,
}

/// `text` with a `robot.reset` table naming `service`, first under `robot:` (the parse that
/// follows checks the name).
fn with_reset_service(text: &str, service: &str) -> Result<String> {
    const TABLE: &str = "\n    robot:\n";
    let at = text
        .find(TABLE)
        .context("the generated file has no `robot:` table")?
        + TABLE.len();
    let quoted = serde_json::to_string(service)?;
    Ok(format!(
        "{}      reset: {{service: {quoted}}}\n{}",
        &text[..at],
        &text[at..]
    ))
}

/// Runs `egtqc robot-config`.
pub fn run(args: RobotConfigArgs) -> Result<()> {
    let (task, sizes, history) = match (&args.task, &args.checkpoint) {
        (Some(task), _) => (task.clone(), None, 0),
        (None, Some(path)) => {
            let dir = checkpoint::locate(path);
            let meta = checkpoint::load_meta(&dir)
                .with_context(|| format!("reading checkpoint {}", dir.display()))?;
            // A robot file describes the robot: without the time feature (the node appends
            // it) and at the robot's period (the node holds a repeated action), so its sizes
            // are the trained task's unwrapped; a combination the node cannot serve is
            // refused here as there. The task interface holds the observation without the
            // goal; old checkpoints without one have the learner's input size.
            let robot = match &meta.task {
                Some(t) => {
                    let train = &meta.config.train;
                    train
                        .servable()
                        .with_context(|| format!("checkpoint {}", dir.display()))?;
                    Some(train.robot_interface(t))
                }
                None => None,
            };
            let sizes = robot.map_or((meta.obs_dim, 0, meta.act_dim), |t| {
                (t.obs_dim, t.goal_dim().unwrap_or(0), t.action_low.len())
            });
            // A policy trained with past actions in its input reads them last.
            let history = meta.config.train.action_history;
            (meta.config.train.task.clone(), Some(sizes), history)
        }
        (None, None) => unreachable!("clap requires --task or --checkpoint"),
    };
    let mut text = egtqc_tasks::robot_file::robot_file_with_history(&task, history)?;
    if let Some(service) = &args.reset_service {
        text = with_reset_service(&text, service)?;
    }
    // Read back what was written, as the node will: a file that does not parse or add up is
    // never handed out.
    let dir = tempfile::tempdir()?;
    let probe = dir.path().join("robot.yaml");
    std::fs::write(&probe, &text)?;
    let robot = RobotFile::load(&probe, "/egtqc_policy").context("the generated robot file")?;
    if let Some((obs, goal, act)) = sizes {
        robot
            .check_sizes(obs, goal, act)
            .context("the checkpoint's sizes")?;
    }
    match &args.out {
        Some(out) => {
            std::fs::write(out, &text).with_context(|| format!("writing {}", out.display()))?;
            eprintln!(
                "wrote {} ({} observation terms, {} outputs) for {task}",
                out.display(),
                robot.observation.len(),
                robot.outputs.len()
            );
        }
        None => print!("{text}"),
    }
    Ok(())
}
