//! The checkpoint the node serves, with the task interface it was saved with: sizes, action
//! bounds and, for goal tasks, the goal rule HER relabels with. The node needs nothing else of
//! the task, so it runs without the simulator (and without linking MuJoCo).

use std::path::{Path, PathBuf};

use egtqc_core::checkpoint::{self, Checkpoint, CheckpointError};
use egtqc_core::env::{EnvSpec, TaskInterface};
use thiserror::Error;

/// Why a checkpoint cannot be served.
#[derive(Debug, Error)]
pub enum LoadError {
    /// Unreadable or corrupt, or its task interface does not fit its networks.
    #[error("loading checkpoint {dir}")]
    Checkpoint {
        /// Checkpoint folder.
        dir: PathBuf,
        /// What the checkpoint loader said.
        #[source]
        source: CheckpointError,
    },
    /// Saved before checkpoints recorded their task interface.
    #[error(
        "checkpoint {dir} does not record its task interface (it was saved by an older \
         egtqc); add it once with `egtqc checkpoint upgrade {dir}`, then start the node again"
    )]
    NoTaskInterface {
        /// Checkpoint folder.
        dir: PathBuf,
    },
    /// `--task` names another task than the checkpoint's.
    #[error("--task {expected} but the checkpoint was trained on {found}")]
    TaskMismatch {
        /// What `--task` said.
        expected: String,
        /// The checkpoint's task.
        found: String,
    },
}

/// A checkpoint ready to serve.
pub struct Loaded {
    /// Networks, configuration and (if saved) experience.
    pub checkpoint: Checkpoint,
    /// What the node knows of the task.
    pub interface: TaskInterface,
}

impl Loaded {
    /// The task's registry name.
    pub fn task(&self) -> &str {
        &self.interface.name
    }

    /// The task's static facts (observation size, action bounds).
    pub fn spec(&self) -> EnvSpec {
        self.interface.spec()
    }

    /// Goal size; 0 for plain tasks.
    pub fn goal_dim(&self) -> usize {
        self.interface.goal_dim().unwrap_or(0)
    }
}

/// Loads the checkpoint in `dir` and checks it against `expected_task`. A DMC checkpoint
/// saved before interfaces carried the registry name (`walker-walk`) is read as
/// `dmc:walker-walk` by the checkpoint loader itself.
///
/// # Errors
/// [`LoadError`]: an unreadable or corrupt checkpoint, one without a task interface, an
/// interface that does not fit the networks, or a task other than `expected_task`.
pub fn load(dir: &Path, expected_task: Option<&str>) -> Result<Loaded, LoadError> {
    let checkpoint_error = |source| LoadError::Checkpoint {
        dir: dir.to_path_buf(),
        source,
    };
    let checkpoint = checkpoint::load(dir).map_err(checkpoint_error)?;
    let interface =
        checkpoint
            .task_interface()
            .cloned()
            .ok_or_else(|| LoadError::NoTaskInterface {
                dir: dir.to_path_buf(),
            })?;
    if let Some(expected) = expected_task {
        if expected != interface.name {
            return Err(LoadError::TaskMismatch {
                expected: expected.to_string(),
                found: interface.name,
            });
        }
    }
    checkpoint
        .meta
        .check_interface(&interface)
        .map_err(checkpoint_error)?;
    if checkpoint.replay.is_none() && checkpoint.her.is_none() {
        // A policy exported without its experience (`zoo/`, `egtqc checkpoint export`).
        tracing::info!(
            "{} holds no saved experience (no {}): online learning starts from an empty \
             replay buffer",
            dir.display(),
            checkpoint::REPLAY_FILE
        );
    }
    Ok(Loaded {
        checkpoint,
        interface,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use egtqc_core::checkpoint::Save;
    use egtqc_core::env::pendulum::Pendulum;
    use egtqc_core::rng::Rng;
    use egtqc_core::run_config::{RunConfig, PENDULUM_TOML};
    use egtqc_core::Learner;

    /// A small Pendulum checkpoint in `dir`, without experience.
    fn saved(dir: &Path) {
        let mut config = RunConfig::parse(PENDULUM_TOML, "pendulum.toml").unwrap();
        config.learner.actor_hidden = vec![8];
        config.learner.critic_hidden = vec![8];
        let mut rng = Rng::seed_from_u64(1);
        let learner = Learner::new(config.learner.clone(), 3, 1, &mut rng).unwrap();
        let task = TaskInterface::of(&Pendulum::new());
        checkpoint::save(Save::new(dir, &config, &task, &learner)).unwrap();
    }

    #[test]
    fn loads_the_recorded_interface_and_checks_the_task() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("checkpoint");
        saved(&dir);
        let loaded = load(&dir, Some("pendulum")).unwrap();
        assert_eq!(loaded.task(), "pendulum");
        assert_eq!((loaded.spec().obs_dim, loaded.goal_dim()), (3, 0));
        assert_eq!(loaded.interface.action_high, [2.0]);
        let err = load(&dir, Some("fetch:reach")).err().unwrap();
        assert!(
            matches!(&err, LoadError::TaskMismatch { found, .. } if found == "pendulum"),
            "{err}"
        );
        let err = load(&tmp.path().join("missing"), None).err().unwrap();
        assert!(matches!(err, LoadError::Checkpoint { .. }), "{err}");
    }

    /// Rewrites the sidecar of the checkpoint `dir` as `edit` says (it has no checksum).
    fn edit_meta(dir: &Path, edit: impl FnOnce(&mut serde_json::Value)) {
        let meta_path = dir.join(checkpoint::META_FILE);
        let mut meta: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&meta_path).unwrap()).unwrap();
        edit(&mut meta);
        std::fs::write(&meta_path, meta.to_string()).unwrap();
    }

    #[test]
    fn an_old_dmc_interface_name_is_read_as_the_registry_name() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("checkpoint");
        saved(&dir);
        // A DMC checkpoint saved before the interface carried the `dmc:` prefix.
        let named = |interface: &'static str| {
            move |meta: &mut serde_json::Value| {
                meta["config"]["train"]["task"] = "dmc:walker-walk".into();
                meta["task"]["name"] = interface.into();
            }
        };
        edit_meta(&dir, named("walker-walk"));
        let loaded = load(&dir, Some("dmc:walker-walk")).unwrap();
        assert_eq!(loaded.task(), "dmc:walker-walk");
        // Any other disagreement is left for the task check to report.
        edit_meta(&dir, named("hopper-hop"));
        let err = load(&dir, Some("dmc:walker-walk")).err().unwrap();
        assert!(
            matches!(&err, LoadError::TaskMismatch { found, .. } if found == "hopper-hop"),
            "{err}"
        );
    }

    #[test]
    fn a_checkpoint_without_interface_says_how_to_upgrade_it() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("old");
        saved(&dir);
        // What checkpoints saved before the interface was recorded look like.
        edit_meta(&dir, |meta| {
            assert!(meta.as_object_mut().unwrap().remove("task").is_some());
        });
        let err = load(&dir, None).err().unwrap();
        assert!(matches!(err, LoadError::NoTaskInterface { .. }), "{err}");
        let message = err.to_string();
        assert!(
            message.contains(&format!("egtqc checkpoint upgrade {}", dir.display())),
            "{message}"
        );
    }
}
