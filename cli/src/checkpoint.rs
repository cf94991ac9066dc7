//! `egtqc checkpoint`: what a checkpoint holds, recording the task interface in
//! checkpoints saved before checkpoints carried it, and exporting a policy without its
//! experience (what `zoo/` commits).

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::Subcommand;
use egtqc_core::checkpoint::{self, Checkpoint, Save};
use egtqc_core::env::dynamics::Dynamics;
use egtqc_core::env::{GoalRewardKind, ShiftedTasks, TaskInterface, TaskRegistry};
use serde_json::json;

/// Subcommands of `egtqc checkpoint`.
#[derive(Subcommand)]
pub enum CheckpointCommand {
    /// Record the task's interface (sizes, action bounds, control period, goal rule) in a
    /// checkpoint saved without one, building the task named in its configuration. Only
    /// meta.json changes; a checkpoint that already records an interface is left alone.
    Upgrade {
        /// Checkpoint directory (a run's `checkpoint/`, or the run directory itself).
        dir: PathBuf,
    },
    /// Write a copy of a checkpoint without its experience (no replay.safetensors): the
    /// networks, target critics, Adam moments, α, γ_H, configuration, interface and trainer
    /// progress, as a normal save writes them. What `zoo/` commits: the policy runs, is
    /// evaluated and learns online from it (from an empty replay buffer); `train --resume`
    /// refuses it (no buffer to resume with).
    Export {
        /// Checkpoint directory (a run's `checkpoint/`, or the run directory itself).
        dir: PathBuf,
        /// The new checkpoint folder (absent, or a checkpoint to replace).
        #[arg(long)]
        out: PathBuf,
        /// Leave the Adam moments out too (about half of `model.safetensors`; the zoo's
        /// entries of 3×512 networks): the same policy, critics, α and γ_H, and online
        /// learning from it starts with fresh optimisers.
        #[arg(long)]
        without_optimizer: bool,
    },
    /// Print the task, sizes, updates, γ_H and saved experience of a checkpoint.
    Info {
        /// Checkpoint directory (a run's `checkpoint/`, or the run directory itself).
        dir: PathBuf,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
}

/// Runs `egtqc checkpoint`.
pub fn run(cmd: CheckpointCommand) -> Result<()> {
    match cmd {
        CheckpointCommand::Upgrade { dir } => upgrade(&checkpoint::locate(&dir)),
        CheckpointCommand::Export {
            dir,
            out,
            without_optimizer,
        } => export(&checkpoint::locate(&dir), &out, !without_optimizer),
        CheckpointCommand::Info { dir, json } => info(&checkpoint::locate(&dir), json),
    }
}

/// Saves the learner of `dir` into `out` without experience. The learner's tensors go through
/// the same save as training's, so `model.safetensors` keeps the source's bytes (checked);
/// without the optimiser (`!optimizer`), every tensor it keeps is the source's (checked).
fn export(dir: &Path, out: &Path, optimizer: bool) -> Result<()> {
    let ckpt = load(dir)?;
    let Some(task) = ckpt.task_interface() else {
        bail!(
            "{} does not record its task interface; run `egtqc checkpoint upgrade {}` first",
            dir.display(),
            dir.display()
        );
    };
    let meta = &ckpt.meta;
    // A DMC checkpoint saved before interfaces carried the registry name (`walker-walk`) is
    // loaded as `dmc:walker-walk`, so the copy records the registry name.
    let mut save = Save {
        progress: meta.progress.clone(),
        ..Save::new(out, &meta.config, task, &ckpt.learner)
    };
    if !optimizer {
        save = save.without_optimizer();
    }
    checkpoint::save(save).with_context(|| format!("writing {}", out.display()))?;
    if !optimizer {
        return check_without_optimizer(&ckpt, dir, out);
    }
    let exported = checkpoint::load_meta(out)?;
    if exported.model_checksum != meta.model_checksum {
        bail!(
            "{}: {} differs from the source's (checksum {} vs {})",
            out.display(),
            checkpoint::MODEL_FILE,
            exported.model_checksum,
            meta.model_checksum
        );
    }
    println!(
        "{}: {} of {} ({} updates, {} byte-identical to the source's), without experience",
        out.display(),
        meta.config.algo().name(),
        task.name,
        meta.updates,
        checkpoint::MODEL_FILE
    );
    Ok(())
}

/// An export without the optimiser loads as the source's learner but for fresh optimisers:
/// networks, targets, α, γ_H and statistics bit for bit.
fn check_without_optimizer(source: &Checkpoint, source_dir: &Path, out: &Path) -> Result<()> {
    let copy = load(out)?;
    let (a, b) = (source.learner.export_state(), copy.learner.export_state());
    let same = a.actor == b.actor
        && a.critic == b.critic
        && a.critic_target == b.critic_target
        && a.log_alpha.to_bits() == b.log_alpha.to_bits()
        && a.gamma.to_bits() == b.gamma.to_bits()
        && a.velocity.to_bits() == b.velocity.to_bits()
        && source.learner.normalizer() == copy.learner.normalizer();
    if !same || copy.meta.optimizer || b.critic_adam.step != 0 {
        bail!(
            "{}: the copy without optimiser state is not the source's learner",
            out.display()
        );
    }
    let bytes = |dir: &Path| std::fs::metadata(dir.join(checkpoint::MODEL_FILE)).map(|m| m.len());
    println!(
        "{}: {} of {} ({} updates), without experience or optimiser state ({} of {} bytes)",
        out.display(),
        source.meta.config.algo().name(),
        copy.meta.task.as_ref().map_or("?", |t| t.name.as_str()),
        source.meta.updates,
        bytes(out)?,
        bytes(source_dir)?,
    );
    Ok(())
}

fn load(dir: &Path) -> Result<Checkpoint> {
    checkpoint::load(dir).with_context(|| format!("loading checkpoint {}", dir.display()))
}

/// One line about an interface: `fetch:reach (observation 10 + goal 3, action 4, …)`.
fn describe(task: &TaskInterface) -> String {
    let goal = match task.goal {
        Some(g) => {
            let reward = match g.reward {
                GoalRewardKind::Sparse => "sparse",
                GoalRewardKind::Dense => "dense",
            };
            format!(
                " + goal {} ({reward} reward, success within {})",
                g.goal_dim, g.distance_threshold
            )
        }
        None => String::new(),
    };
    format!(
        "{} (observation {}{goal}, action {}, {} steps per episode, {} s per step)",
        task.name,
        task.obs_dim,
        task.act_dim(),
        task.max_episode_steps,
        task.control_timestep
    )
}

fn upgrade(dir: &Path) -> Result<()> {
    // The whole checkpoint, so a damaged one is reported before its sidecar is touched.
    let ckpt = load(dir)?;
    if let Some(task) = ckpt.task_interface() {
        println!(
            "{}: already records the interface of {}; left unchanged",
            dir.display(),
            describe(task)
        );
        return Ok(());
    }
    let name = &ckpt.meta.config.train.task;
    // The task as the run file's wrappers present it to the policy (observation size, time
    // limit, control period); the robot shift changes none of these, so it is left out.
    let tasks = ShiftedTasks {
        dynamics: Dynamics::default(),
        ..ShiftedTasks::for_run(&egtqc_tasks::Registry, &ckpt.meta.config.train)
    };
    let env = tasks
        .make(name)
        .with_context(|| format!("building task {name}"))?;
    let task = TaskInterface::of(env.as_ref());
    let (_, changed) = checkpoint::record_task_interface(dir, &task)
        .with_context(|| format!("recording the interface of {name} in {}", dir.display()))?;
    if changed {
        println!(
            "{}: recorded the interface of {} in {} (tensor files unchanged)",
            dir.display(),
            describe(&task),
            checkpoint::META_FILE
        );
    } else {
        println!(
            "{}: already records an interface; left unchanged",
            dir.display()
        );
    }
    Ok(())
}

/// What the checkpoint holds of experience: kind and size.
fn replay(ckpt: &Checkpoint) -> Option<(&'static str, usize, Option<usize>)> {
    match (&ckpt.replay, &ckpt.her) {
        (Some(r), _) => Some(("plain", r.len(), None)),
        (None, Some(h)) => Some((
            "hindsight",
            h.len() + h.in_progress_len(),
            Some(h.episodes()),
        )),
        (None, None) => None,
    }
}

fn info(dir: &Path, as_json: bool) -> Result<()> {
    let ckpt = load(dir)?;
    let meta = &ckpt.meta;
    let learner = &ckpt.learner;
    let lc = learner.config();
    let gamma = learner.discount().gamma();
    let alpha = learner.temperature().alpha();
    let replay = replay(&ckpt);
    if as_json {
        let progress = meta
            .progress
            .as_ref()
            .map(|p| json!({"step": p.step, "episodes": p.episodes}));
        let replay = replay.map(
            |(kind, rows, episodes)| json!({"kind": kind, "rows": rows, "episodes": episodes}),
        );
        println!(
            "{}",
            json!({
                "checkpoint": dir.display().to_string(),
                "task": meta.config.train.task,
                "interface": meta.task,
                "algo": meta.config.algo().name(),
                "obs_dim": meta.obs_dim,
                "act_dim": meta.act_dim,
                "actor_hidden": lc.actor_hidden,
                "critic_hidden": lc.critic_hidden,
                "critics": lc.critics,
                "atoms": lc.atoms,
                "updates": meta.updates,
                "gamma_h": gamma,
                "alpha": alpha,
                "progress": progress,
                "replay": replay,
            })
        );
        return Ok(());
    }
    println!("checkpoint {}", dir.display());
    match &meta.task {
        Some(task) => println!("task: {}", describe(task)),
        None => println!(
            "task: {} (no interface recorded; `egtqc checkpoint upgrade` adds it)",
            meta.config.train.task
        ),
    }
    println!(
        "networks: {} inputs, {} actions; actor {:?}, {} critics {:?} × {} atoms ({})",
        meta.obs_dim,
        meta.act_dim,
        lc.actor_hidden,
        lc.critics,
        lc.critic_hidden,
        lc.atoms,
        meta.config.algo().name()
    );
    println!("updates: {}, γ_H {gamma:.5}, α {alpha:.5}", meta.updates);
    if let Some(p) = &meta.progress {
        println!("progress: {} steps, {} episodes", p.step, p.episodes);
    }
    match replay {
        Some((kind, rows, Some(episodes))) => {
            println!("replay: {kind}, {rows} steps ({episodes} complete episodes)")
        }
        Some((kind, rows, None)) => println!("replay: {kind}, {rows} transitions"),
        None => println!("replay: none"),
    }
    Ok(())
}
