//! Trained policies to run without training: `egtqc demo --policy zoo/<task>` (or any
//! checkpoint folder). Resolves what `--policy` names, checks that it is a checkpoint the
//! node can serve before anything is launched, and copies it next to the demo's outputs, so
//! what the node learns online is saved there and never inside `zoo/`.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use egtqc_core::checkpoint::{self, META_FILE, MODEL_FILE, REPLAY_FILE};
use egtqc_summary::RunDir;

/// The repository's `zoo/` folder (what `--policy zoo/<task>` refers to when run from the
/// repository).
fn repository_zoo() -> PathBuf {
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR"));
    manifest.parent().unwrap_or(manifest).join("zoo")
}

/// The entries of a zoo folder that hold a checkpoint, by name.
fn zoo_entries(zoo: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(zoo)
        .map(|d| {
            d.filter_map(|e| e.ok())
                .filter(|e| RunDir::new(e.path()).checkpoint().join(META_FILE).is_file())
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .collect()
        })
        .unwrap_or_default();
    names.sort();
    names
}

/// What to pass instead of a folder that is not a checkpoint.
fn hint() -> String {
    let names = zoo_entries(&repository_zoo());
    if names.is_empty() {
        "pass a run's checkpoint folder (RUN/checkpoint) or the run folder".into()
    } else {
        let entries: Vec<String> = names.iter().map(|n| format!("zoo/{n}")).collect();
        format!(
            "pass a zoo entry ({}) or a run's checkpoint folder",
            entries.join(", ")
        )
    }
}

/// A trained policy named by `--policy`, checked.
pub struct Policy {
    /// Its checkpoint folder.
    pub dir: PathBuf,
    /// The task it was trained on (the one the demo simulates).
    pub task: String,
    /// Learner (`eg-tqc`, `tqc`).
    algo: &'static str,
    /// Gradient steps it was trained with.
    updates: u64,
    /// Its discount γ_H.
    gamma: f64,
    /// Transitions of saved experience (0: none).
    experience: usize,
}

impl Policy {
    /// The checkpoint `path` names (the folder itself, or its `checkpoint/`), loaded whole to
    /// check it, with its recorded task interface, against `--task` when given.
    ///
    /// # Errors
    /// A path that is no checkpoint (saying what to pass instead), a checkpoint that does not
    /// load, one without a task interface, one trained with wrappers the node cannot combine on a
    /// robot ([`egtqc_core::run_config::NotServable`]), or one of another task than
    /// `expected_task`.
    pub fn resolve(path: &Path, expected_task: Option<&str>) -> Result<Self> {
        if !path.is_dir() {
            bail!("--policy {}: no such folder; {}", path.display(), hint());
        }
        let dir = checkpoint::locate(path);
        if !dir.join(META_FILE).is_file() {
            bail!(
                "--policy {} is not a checkpoint: neither {} nor {} exists; {}",
                path.display(),
                path.join(META_FILE).display(),
                RunDir::new(path).checkpoint().join(META_FILE).display(),
                hint()
            );
        }
        let ckpt = checkpoint::load(&dir)
            .with_context(|| format!("--policy {}: loading the checkpoint", dir.display()))?;
        if ckpt.task_interface().is_none() {
            bail!(
                "--policy {} does not record its task interface, which the node needs; add it \
                 with `egtqc checkpoint upgrade {}`",
                dir.display(),
                dir.display()
            );
        }
        // The demo serves the policy through the node: a combination of wrappers it cannot
        // undo on a robot is refused before any process starts.
        ckpt.meta
            .config
            .train
            .servable()
            .with_context(|| format!("--policy {}", dir.display()))?;
        let task = ckpt.meta.config.train.task.clone();
        if let Some(expected) = expected_task {
            if expected != task {
                bail!(
                    "--task {expected}, but the policy {} was trained on {task} (with --policy \
                     the demo runs the policy's task; drop --task)",
                    dir.display()
                );
            }
        }
        let experience = match (&ckpt.replay, &ckpt.her) {
            (Some(r), _) => r.len(),
            (None, Some(h)) => h.len() + h.in_progress_len(),
            (None, None) => 0,
        };
        Ok(Self {
            dir,
            task,
            algo: ckpt.meta.config.algo().name(),
            updates: ckpt.meta.updates,
            gamma: ckpt.learner.discount().gamma(),
            experience,
        })
    }

    /// One line on what is served and what online learning starts from.
    pub fn describe(&self) -> String {
        let experience = if self.experience == 0 {
            "no saved experience: the node learns online from an empty replay buffer".to_string()
        } else {
            format!(
                "online learning continues on its {} saved transitions",
                self.experience
            )
        };
        format!(
            "policy: {} {}, {} updates, γ_H {:.4}; {experience}",
            self.task, self.algo, self.updates, self.gamma
        )
    }

    /// Copies the checkpoint's files into `dst` (replacing an earlier copy, and the online
    /// checkpoint an earlier demo saved beside it). A `dst` that is the policy itself is left
    /// as it is.
    ///
    /// # Errors
    /// File system errors.
    pub fn copy_to(&self, dst: &Path) -> Result<()> {
        let same = |a: &Path, b: &Path| match (a.canonicalize(), b.canonicalize()) {
            (Ok(a), Ok(b)) => a == b,
            _ => false,
        };
        if same(&self.dir, dst) {
            return Ok(());
        }
        let online = dst.with_file_name("checkpoint-online");
        for old in [dst, online.as_path()] {
            if old.exists() {
                std::fs::remove_dir_all(old)
                    .with_context(|| format!("removing the earlier {}", old.display()))?;
            }
        }
        std::fs::create_dir_all(dst).with_context(|| format!("creating {}", dst.display()))?;
        for name in [META_FILE, MODEL_FILE, REPLAY_FILE] {
            let from = self.dir.join(name);
            if name == REPLAY_FILE && !from.exists() {
                continue;
            }
            std::fs::copy(&from, dst.join(name))
                .with_context(|| format!("copying {} to {}", from.display(), dst.display()))?;
        }
        Ok(())
    }
}
