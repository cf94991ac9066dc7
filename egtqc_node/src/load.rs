//! The checkpoint the node serves, with the task interface it was saved with: sizes, action
//! bounds and, for goal tasks, the goal rule HER relabels with. The node needs nothing else of
//! the task, so it runs without the simulator (and without linking MuJoCo).
//!
//! With `resume` the node continues from its autosave instead ([`resume`]): a checkpoint the
//! node itself saved, whose sidecar records the online session it belongs to
//! ([`OnlineProgress`]). Only an autosave of a session that started from the very checkpoint
//! the node is told to serve is taken; anything else (unreadable, of another task or
//! interface, of another checkpoint's session, a checkpoint that is no autosave) is refused
//! with a [`ResumeError`] that says which, and the node starts from its checkpoint.

use std::path::{Path, PathBuf};

use egtqc_core::checkpoint::{self, Checkpoint, CheckpointError, OnlineProgress};
use egtqc_core::env::{EnvSpec, TaskInterface};
use egtqc_core::memory::Memory;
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

/// Why an autosave is not resumed from (the node then starts from its checkpoint).
#[derive(Debug, Error)]
pub enum ResumeError {
    /// The checkpoint the autosave would be checked against cannot be read.
    #[error("the checkpoint to check the autosave against cannot be read")]
    Served(#[source] Box<LoadError>),
    /// The autosave does not load: missing or damaged files, checksums that disagree.
    #[error("autosave {dir} is unreadable or damaged")]
    Unreadable {
        /// The autosave folder.
        dir: PathBuf,
        /// What the loader said.
        #[source]
        source: Box<LoadError>,
    },
    /// A checkpoint without an online record: saved by the trainer or by an older node, so
    /// which session it belongs to and how far it got is unknown.
    #[error(
        "{dir} is a checkpoint but no autosave (its meta.json has no `online` record of the \
         session that saved it)"
    )]
    NotAnAutosave {
        /// The folder.
        dir: PathBuf,
    },
    /// The autosave is of another task than the checkpoint.
    #[error("autosave {dir} is of task {autosave}, the checkpoint of task {checkpoint}")]
    OtherTask {
        /// The autosave folder.
        dir: PathBuf,
        /// The autosave's task.
        autosave: String,
        /// The checkpoint's task.
        checkpoint: String,
    },
    /// Same task name, another interface (sizes, action bounds, control period, goal rule).
    #[error(
        "autosave {dir} has another interface of task {task} than the checkpoint (sizes, \
         action bounds, control period or goal rule differ)"
    )]
    OtherInterface {
        /// The autosave folder.
        dir: PathBuf,
        /// The task both name.
        task: String,
    },
    /// The autosave's session started from another checkpoint.
    #[error(
        "autosave {dir} continues a session that started from another checkpoint (model \
         checksum {origin}, the checkpoint's is {checkpoint})"
    )]
    OtherCheckpoint {
        /// The autosave folder.
        dir: PathBuf,
        /// The model checksum of the checkpoint its session started from.
        origin: String,
        /// The checkpoint's model checksum.
        checkpoint: String,
    },
}

/// A checkpoint ready to serve.
pub struct Loaded {
    /// Networks, configuration and (if saved) experience.
    pub checkpoint: Checkpoint,
    /// What the node knows of the task.
    pub interface: TaskInterface,
    /// The online session it continues, when it is an autosave taken by [`resume`] (`None`:
    /// a checkpoint served afresh, whose online record, if any, is not continued).
    pub resumed: Option<Resumed>,
}

/// The experience a learner continues on: the checkpoint's (plain or hindsight), else an
/// empty buffer of its run file's size. Continuing on the experience it was trained with
/// matters: a fresh, tiny buffer with updates on every step overfits and undoes the training.
pub fn memory(checkpoint: &mut Checkpoint, interface: &TaskInterface) -> Memory {
    let config = &checkpoint.meta.config;
    let (buffer, her) = (
        config.train.buffer_size,
        config.train.her.unwrap_or_default(),
    );
    checkpoint.take_memory().unwrap_or_else(|| {
        let spec = interface.spec();
        let goal_dim = interface.goal_dim().filter(|&g| g > 0);
        Memory::new(buffer, spec.obs_dim, spec.act_dim(), goal_dim, her)
    })
}

/// An autosave [`resume`] took.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Resumed {
    /// Its folder.
    pub dir: PathBuf,
    /// The session it records.
    pub online: OnlineProgress,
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
        resumed: None,
    })
}

/// Loads the autosave in `autosave` if it holds one of the online session that started
/// from `served` (checked against `expected_task` too); `Ok(None)` when there is none yet.
/// Only the served checkpoint's sidecar is read, so nothing is loaded twice.
///
/// # Errors
/// [`ResumeError`]: an unreadable served checkpoint or autosave, a checkpoint without an
/// online record, one of another task, interface or session.
pub fn resume(
    autosave: &Path,
    served: &Path,
    expected_task: Option<&str>,
) -> Result<Option<Loaded>, ResumeError> {
    if !exists(autosave) {
        return Ok(None);
    }
    let served_meta = checkpoint::load_meta(served).map_err(|source| {
        ResumeError::Served(Box::new(LoadError::Checkpoint {
            dir: served.to_path_buf(),
            source,
        }))
    })?;
    let served_task = served_meta
        .task_interface()
        .ok_or_else(|| {
            ResumeError::Served(Box::new(LoadError::NoTaskInterface {
                dir: served.to_path_buf(),
            }))
        })?
        .clone();
    let dir = autosave.to_path_buf();
    let mut loaded = load(autosave, expected_task).map_err(|source| ResumeError::Unreadable {
        dir: dir.clone(),
        source: Box::new(source),
    })?;
    let Some(online) = loaded.checkpoint.meta.online.clone() else {
        return Err(ResumeError::NotAnAutosave { dir });
    };
    if loaded.interface.name != served_task.name {
        return Err(ResumeError::OtherTask {
            dir,
            autosave: loaded.interface.name.clone(),
            checkpoint: served_task.name,
        });
    }
    if loaded.interface != served_task {
        return Err(ResumeError::OtherInterface {
            dir,
            task: served_task.name,
        });
    }
    if online.origin != served_meta.model_checksum {
        return Err(ResumeError::OtherCheckpoint {
            dir,
            origin: online.origin,
            checkpoint: served_meta.model_checksum,
        });
    }
    loaded.resumed = Some(Resumed { dir, online });
    Ok(Some(loaded))
}

/// Whether the checkpoint folder `dir` is there to read: the folder itself, or the previous
/// checkpoint an interrupted save set aside as `<name>.old-<pid>` (which the loader reads).
fn exists(dir: &Path) -> bool {
    if dir.exists() {
        return true;
    }
    let (Some(parent), Some(name)) = (dir.parent(), dir.file_name()) else {
        return false;
    };
    let parent = if parent.as_os_str().is_empty() {
        Path::new(".")
    } else {
        parent
    };
    let prefix = format!("{}.old-", name.to_string_lossy());
    std::fs::read_dir(parent).is_ok_and(|entries| {
        entries
            .flatten()
            .any(|e| e.file_name().to_string_lossy().starts_with(&prefix))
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

    /// An autosave of `task` in `dir` (a learner like [`saved`]'s), recording a session
    /// started from the checkpoint whose model checksum is `origin` (`None`: no record).
    fn autosaved(dir: &Path, task: &TaskInterface, origin: Option<&str>) {
        let mut config = RunConfig::parse(PENDULUM_TOML, "pendulum.toml").unwrap();
        config.learner.actor_hidden = vec![8];
        config.learner.critic_hidden = vec![8];
        let mut rng = Rng::seed_from_u64(1);
        let learner = Learner::new(config.learner.clone(), 3, 1, &mut rng).unwrap();
        let mut save = Save::new(dir, &config, task, &learner);
        if let Some(origin) = origin {
            save = save.with_online(OnlineProgress {
                transitions: 30,
                session_transitions: 10,
                origin: origin.into(),
                events: None,
            });
        }
        checkpoint::save(save).unwrap();
    }

    /// What `resume` takes and what it refuses, each refusal by its own error.
    #[test]
    fn resume_takes_only_an_autosave_of_this_checkpoints_session() {
        let tmp = tempfile::tempdir().unwrap();
        let served = tmp.path().join("checkpoint");
        saved(&served);
        let origin = checkpoint::load_meta(&served).unwrap().model_checksum;
        let auto = tmp.path().join("checkpoint-autosave");
        assert!(resume(&auto, &served, None).unwrap().is_none(), "none yet");

        let pendulum = TaskInterface::of(&Pendulum::new());
        autosaved(&auto, &pendulum, Some(&origin));
        let loaded = resume(&auto, &served, Some("pendulum")).unwrap().unwrap();
        let resumed = loaded.resumed.expect("an autosave");
        assert_eq!(
            (resumed.dir, resumed.online.transitions),
            (auto.clone(), 30)
        );
        assert_eq!(resumed.online.session_transitions, 10);

        let refusal = |task: &TaskInterface, origin: Option<&str>| {
            autosaved(&auto, task, origin);
            resume(&auto, &served, None).err().expect("refused")
        };
        let e = refusal(&pendulum, None);
        assert!(matches!(e, ResumeError::NotAnAutosave { .. }), "{e}");
        let e = refusal(&pendulum, Some("0123456789abcdef"));
        assert!(matches!(e, ResumeError::OtherCheckpoint { .. }), "{e}");
        assert!(e.to_string().contains(&origin), "{e}");
        let other = TaskInterface {
            name: "test:other".into(),
            ..pendulum.clone()
        };
        let e = refusal(&other, Some(&origin));
        assert!(
            matches!(&e, ResumeError::OtherTask { autosave, .. } if autosave == "test:other"),
            "{e}"
        );
        let weaker = TaskInterface {
            action_low: vec![-1.0],
            action_high: vec![1.0],
            ..pendulum.clone()
        };
        let e = refusal(&weaker, Some(&origin));
        assert!(matches!(e, ResumeError::OtherInterface { .. }), "{e}");

        // Damaged: a flipped byte in the model.
        autosaved(&auto, &pendulum, Some(&origin));
        let model = auto.join(checkpoint::MODEL_FILE);
        let mut bytes = std::fs::read(&model).unwrap();
        let at = bytes.len() - 3;
        bytes[at] ^= 0x40;
        std::fs::write(&model, bytes).unwrap();
        let e = resume(&auto, &served, None).err().unwrap();
        let ResumeError::Unreadable { source, .. } = &e else {
            panic!("{e}")
        };
        assert!(
            matches!(
                source.as_ref(),
                LoadError::Checkpoint {
                    source: CheckpointError::Checksum { .. },
                    ..
                }
            ),
            "{e}"
        );
        // The checkpoint it would be checked against is missing.
        let e = resume(&auto, &tmp.path().join("missing"), None)
            .err()
            .unwrap();
        assert!(matches!(e, ResumeError::Served(_)), "{e}");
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
