//! `egtqc export onnx`: a checkpoint's deterministic policy as one ONNX file, for C++ stacks
//! (ros2_control controllers, Isaac ROS, rl_sar) that run onnxruntime or TensorRT instead of
//! egtqc. The graph and its metadata are `egtqc_onnx`'s; this module only reads and writes.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use egtqc_core::checkpoint;
use egtqc_onnx::{ExportOptions, InputTerm, RobotInterface};
use egtqc_robot::RobotFile;

/// Subcommands of `egtqc export`.
#[derive(Subcommand)]
pub enum ExportCommand {
    /// The deterministic policy (normalization and action scaling folded in) as an ONNX
    /// graph: input `observation` [N, obs(+goal)], output `action` [N, act] in the task's
    /// units; metadata_props say what the graph expects.
    Onnx(OnnxArgs),
}

/// Arguments of `egtqc export onnx`.
#[derive(Args)]
pub struct OnnxArgs {
    /// Checkpoint directory (a run's `checkpoint/`, or the run directory itself).
    checkpoint: PathBuf,
    /// The .onnx file to write (replaced whole if it exists).
    #[arg(short, long)]
    out: PathBuf,
    /// Also output `return_atoms` [N, kept]: the critics' truncated return distribution of
    /// (observation, action), sorted ascending.
    #[arg(long)]
    with_critic: bool,
    /// A robot file (the params file the node serves the policy with): its terms and the
    /// joints its outputs drive go into the metadata (`observation_terms`, `joint_names`),
    /// checked against the checkpoint's sizes.
    #[arg(long)]
    robot_file: Option<PathBuf>,
}

/// Runs `egtqc export`.
pub fn run(cmd: ExportCommand) -> Result<()> {
    match cmd {
        ExportCommand::Onnx(args) => onnx(&args),
    }
}

fn onnx(args: &OnnxArgs) -> Result<()> {
    let dir = checkpoint::locate(&args.checkpoint);
    let ckpt =
        checkpoint::load(&dir).with_context(|| format!("loading checkpoint {}", dir.display()))?;
    let robot = match &args.robot_file {
        Some(path) => Some(robot_interface(path, &ckpt)?),
        None => None,
    };
    let options = ExportOptions {
        with_critic: args.with_critic,
        robot,
    };
    let bytes = egtqc_onnx::export(&ckpt, &options)
        .with_context(|| format!("exporting checkpoint {} to ONNX", dir.display()))?;
    write_whole(&args.out, &bytes)?;
    let mut outputs = format!("action [N, {}]", ckpt.learner.act_dim());
    if args.with_critic {
        let kept = ckpt.learner.config().kept_atoms();
        outputs += &format!(", return_atoms [N, {kept}]");
    }
    println!(
        "wrote {} ({} bytes, opset {}): observation [N, {}] -> {outputs}; normalization {}",
        args.out.display(),
        bytes.len(),
        egtqc_onnx::OPSET,
        ckpt.learner.obs_dim(),
        if ckpt.learner.normalizer().is_some() {
            "folded in"
        } else {
            "none"
        },
    );
    Ok(())
}

/// The robot file at `path` as the export's robot interface, once it fits the checkpoint.
fn robot_interface(path: &Path, ckpt: &checkpoint::Checkpoint) -> Result<RobotInterface> {
    let file = RobotFile::load(path, egtqc_robot::file::DEFAULT_NODE)
        .with_context(|| format!("reading the robot file {}", path.display()))?;
    let act = ckpt.learner.act_dim();
    let goal = ckpt
        .meta
        .task
        .as_ref()
        .and_then(|t| t.goal.as_ref())
        .map_or(0, |g| g.goal_dim);
    let obs = ckpt.learner.obs_dim() - goal;
    file.check_sizes(obs, goal, act)
        .with_context(|| format!("the robot file {} and the checkpoint", path.display()))?;
    let part = |part: &'static str, terms: &[egtqc_robot::file::Term]| {
        terms
            .iter()
            .map(|t| InputTerm {
                part,
                name: t.name.clone(),
                kind: t.source.type_name().to_string(),
                size: t.width(act),
                reads: t.source.names(),
                scale: t.scale.clone(),
                offset: t.offset.clone(),
            })
            .collect::<Vec<_>>()
    };
    let mut terms = part("observation", &file.observation);
    terms.extend(part("desired_goal", &file.desired_goal));
    Ok(RobotInterface {
        terms,
        action_names: file
            .outputs
            .iter()
            .flat_map(|o| o.component_names())
            .collect(),
    })
}

/// Writes `bytes` to `path` through a temporary sibling and a rename, so that a reader (or a
/// controller reloading its policy) never sees half a model.
fn write_whole(path: &Path, bytes: &[u8]) -> Result<()> {
    if path.is_dir() {
        bail!(
            "{} is a folder; -o takes the .onnx file to write",
            path.display()
        );
    }
    let name = path
        .file_name()
        .with_context(|| format!("{} names no file", path.display()))?;
    let mut tmp_name = name.to_os_string();
    tmp_name.push(format!(".tmp-{}", std::process::id()));
    let tmp = path.with_file_name(tmp_name);
    std::fs::write(&tmp, bytes).with_context(|| format!("writing {}", path.display()))?;
    if let Err(e) = std::fs::rename(&tmp, path) {
        let _ = std::fs::remove_file(&tmp);
        return Err(e).with_context(|| format!("writing {}", path.display()));
    }
    Ok(())
}
