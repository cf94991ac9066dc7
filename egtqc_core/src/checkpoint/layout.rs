//! The on-disk layout of a checkpoint folder, the one description its writer ([`super::save`])
//! and its reader ([`super::load`]) share: the file names, the sidecar (`meta.json`:
//! [`CheckpointMeta`], [`HerMeta`], [`TrainerProgress`]), its checksums and its version.
//!
//! - `model.safetensors`: the learner's tensors (named by `crate::tqc`'s checkpoint part, in
//!   PyTorch `nn.Linear` layout and names, so `safetensors.torch.load_file` gives a state
//!   dict), with the observation statistics when the run normalizes (`crate::normalize`).
//! - `replay.safetensors` (optional): the experience, plain (`crate::replay`) or hindsight
//!   (`crate::her`), with its bookkeeping in the sidecar, so runs resume and online learning
//!   continues on the trained data.
//! - `meta.json`: format version, dimensions, the task's [`TaskInterface`] (absent in
//!   checkpoints saved before it was recorded; `egtqc checkpoint upgrade` adds it), the run
//!   configuration, counters, RNG state and an FNV-1a checksum of each tensor file.
//!
//! Which tensors a file holds is each part's business; what ties the three files together
//! (names, checksums, the sidecar's fields) is this module's.

use std::fs;
use std::path::{Path, PathBuf};

use egtqc_summary::RunDir;
use serde::{Deserialize, Serialize};

use super::error::{io_err, CheckpointError};
use crate::env::TaskInterface;
use crate::rng::Rng;
use crate::run_config::RunConfig;

/// Version of the checkpoint layout.
pub const FORMAT_VERSION: u32 = 1;
/// Tensor file of a checkpoint directory.
pub const MODEL_FILE: &str = "model.safetensors";
/// Replay file of a checkpoint directory.
pub const REPLAY_FILE: &str = "replay.safetensors";
/// Sidecar of a checkpoint directory.
pub const META_FILE: &str = "meta.json";

/// The checkpoint folder a path given by a user names: `path` itself when it holds a sidecar,
/// else the checkpoint of the run folder `path` ([`RunDir::checkpoint`]). Every command that
/// takes a checkpoint takes either, so `egtqc eval runs/x` loads `runs/x/checkpoint`.
pub fn locate(path: &Path) -> PathBuf {
    if path.join(META_FILE).exists() {
        path.to_path_buf()
    } else {
        RunDir::new(path).checkpoint()
    }
}

/// What may be in a checkpoint folder: its files, and what saves before the folder swap left
/// when interrupted (`<stem>.tmp`). Anything else makes a save refuse to replace the folder.
pub(super) const CHECKPOINT_ENTRIES: [&str; 6] = [
    MODEL_FILE,
    REPLAY_FILE,
    META_FILE,
    "model.tmp",
    "replay.tmp",
    "meta.tmp",
];

/// DeepMind Control tasks that checkpoints once recorded without the `dmc:` prefix: the
/// suite's task names as they were before interfaces carried the registry name. The list is
/// closed (tasks added since were always prefixed), so it lives here rather than in the task
/// crate, which the checkpoint reader must not depend on.
const LEGACY_DMC_TASKS: [&str; 8] = [
    "hopper-stand",
    "hopper-hop",
    "walker-stand",
    "walker-walk",
    "walker-run",
    "humanoid-stand",
    "humanoid-walk",
    "humanoid-run",
];

/// The registry name of a task interface name saved before interfaces carried it
/// (`walker-walk` → `dmc:walker-walk`); `None` for any other name.
pub fn legacy_task_name(name: &str) -> Option<String> {
    LEGACY_DMC_TASKS
        .contains(&name)
        .then(|| format!("dmc:{name}"))
}

/// Where the trainer stood when it saved, for exact resumption.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainerProgress {
    /// Environment steps done.
    pub step: u64,
    /// Episodes finished.
    pub episodes: u64,
    /// The trainer's random state.
    pub rng: Rng,
    /// Best evaluation mean return so far.
    pub best_eval_return: Option<f64>,
}

/// Where the policy node's online learner stood when it saved: what a node resuming from the
/// checkpoint (its autosave) continues counting from, and where in the stream of the saving
/// process the checkpoint falls, so the transitions recorded after it can be found again.
/// Recorded in the sidecar rather than beside the folder so it is swapped in with the
/// tensors it describes.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct OnlineProgress {
    /// Transitions the online learner stored since its session started from the served
    /// checkpoint, over every process that resumed it (the saving process's included).
    pub transitions: u64,
    /// Of those, the ones the saving process stored itself, since it was configured: the
    /// checkpoint holds the first `session_transitions` transitions that process built from
    /// its input stream (and so from its bag).
    pub session_transitions: u64,
    /// `model_checksum` of the checkpoint the online session started from: a checkpoint
    /// saved by a node resumes only a node that serves that very checkpoint.
    pub origin: String,
    /// Learner events (transitions and gaps) handled over the session, every process's:
    /// the checkpoint holds the effect of events 1..=`events` of the node's write-ahead log,
    /// and a resumed node replays the ones after it. Absent in checkpoints of nodes without
    /// the log, which then resume without replay.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub events: Option<u64>,
}

/// The sidecar.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct CheckpointMeta {
    /// Layout version.
    pub format_version: u32,
    /// Observation size.
    pub obs_dim: usize,
    /// Action size.
    pub act_dim: usize,
    /// What the policy needs to know of its task (sizes, action bounds, control period, goal
    /// rule); absent in checkpoints saved before it was recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub task: Option<TaskInterface>,
    /// The run's configuration (learner shapes come from here).
    pub config: RunConfig,
    /// Gradient steps taken.
    pub updates: u64,
    /// Adam step counters of actor, critic, log α.
    pub adam_steps: [u64; 3],
    /// Whether `model.safetensors` holds the optimisers' moments (`optim.*`). An export
    /// without them (`egtqc checkpoint export --without-optimizer`: a zoo entry of large
    /// networks, half the bytes) serves the same policy and resumes learning with fresh
    /// optimisers; absent (every other checkpoint): true, and the sidecar reads as before.
    #[serde(default = "saved", skip_serializing_if = "is_saved")]
    pub optimizer: bool,
    /// Trainer progress, absent for checkpoints saved outside the trainer.
    pub progress: Option<TrainerProgress>,
    /// Where the policy node's online learner stood, in checkpoints the node saved (absent
    /// in the trainer's, whose sidecars stay byte for byte what they were).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub online: Option<OnlineProgress>,
    /// Transitions in `replay.safetensors` (0: no replay file).
    pub replay_len: usize,
    /// The replay buffer's write cursor (slot of the next insertion).
    pub replay_cursor: usize,
    /// FNV-1a 64 of `model.safetensors`, hex.
    pub model_checksum: String,
    /// FNV-1a 64 of `replay.safetensors`, hex (empty without replay).
    pub replay_checksum: String,
    /// Bookkeeping of a saved hindsight buffer (goal tasks); its rows are in
    /// `replay.safetensors`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub her: Option<HerMeta>,
}

fn saved() -> bool {
    true
}

#[allow(clippy::trivially_copy_pass_by_ref)] // serde's `skip_serializing_if` passes a reference
fn is_saved(b: &bool) -> bool {
    *b
}

/// The scalar state of a saved [`HerReplayBuffer`](crate::her::HerReplayBuffer).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HerMeta {
    /// Observation size without the goal.
    pub obs_dim: usize,
    /// Goal size.
    pub goal_dim: usize,
    /// Ring slot of the oldest stored step.
    pub head: usize,
    /// Steps of complete episodes.
    pub n_complete: usize,
    /// Complete episodes stored.
    pub n_episodes: usize,
    /// Steps of the episode in progress.
    pub cur_len: usize,
    /// Id of the episode in progress.
    pub cur_id: u64,
}

impl CheckpointMeta {
    /// The task interface the checkpoint was saved with, if it records one.
    pub fn task_interface(&self) -> Option<&TaskInterface> {
        self.task.as_ref()
    }

    /// Checks that `task` fits this checkpoint: its observation plus goal is the networks'
    /// input, its action size theirs, and a saved hindsight buffer has its observation and
    /// goal sizes.
    ///
    /// # Errors
    /// [`CheckpointError::Interface`] naming the first size that differs.
    pub fn check_interface(&self, task: &TaskInterface) -> Result<(), CheckpointError> {
        let her = self.her.as_ref();
        check_interface(
            task,
            self.obs_dim,
            self.act_dim,
            her.map(|h| (h.obs_dim, h.goal_dim)),
        )
    }

    /// Reads a legacy interface name as the registry name its run configuration gives the
    /// task (see [`legacy_task_name`]), so every reader of old DMC checkpoints (the node's
    /// `--task` check, `egtqc checkpoint export`) sees `dmc:walker-walk`. A name the
    /// configuration does not confirm is left as it is, for the task checks to report.
    pub(super) fn read_legacy_task_name(&mut self) {
        let configured = &self.config.train.task;
        if let Some(task) = self.task.as_mut() {
            if legacy_task_name(&task.name).as_ref() == Some(configured) {
                task.name = configured.clone();
            }
        }
    }

    /// The sidecar as the bytes of `path`.
    pub(super) fn to_json(&self, path: &Path) -> Result<Vec<u8>, CheckpointError> {
        serde_json::to_vec_pretty(self).map_err(|e| CheckpointError::Meta {
            path: path.to_path_buf(),
            message: e.to_string(),
        })
    }

    /// The sidecar in `path`, of a layout this build reads.
    pub(super) fn read(path: &Path) -> Result<Self, CheckpointError> {
        let text = fs::read_to_string(path).map_err(io_err(path))?;
        let meta: Self = serde_json::from_str(&text).map_err(|e| CheckpointError::Meta {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        if meta.format_version != FORMAT_VERSION {
            return Err(CheckpointError::Version {
                found: meta.format_version,
            });
        }
        Ok(meta)
    }
}

/// The checks of [`CheckpointMeta::check_interface`], for a learner with `input` inputs and
/// `act_dim` actions and, for a hindsight buffer, its `(obs_dim, goal_dim)`.
pub(super) fn check_interface(
    task: &TaskInterface,
    input: usize,
    act_dim: usize,
    her: Option<(usize, usize)>,
) -> Result<(), CheckpointError> {
    let goal = task.goal_dim().unwrap_or(0);
    let mut sizes = vec![
        (
            "policy input (observation + goal)",
            task.policy_input_dim(),
            input,
        ),
        ("the action size", task.act_dim(), act_dim),
        (
            "the number of upper action bounds",
            task.action_high.len(),
            act_dim,
        ),
    ];
    if let Some((o, g)) = her {
        sizes.push(("the hindsight buffer's observation size", task.obs_dim, o));
        sizes.push(("the hindsight buffer's goal size", goal, g));
    }
    match sizes.into_iter().find(|(_, i, c)| i != c) {
        Some((what, interface, checkpoint)) => Err(CheckpointError::Interface {
            task: task.name.clone(),
            what,
            interface,
            checkpoint,
        }),
        None => Ok(()),
    }
}

/// The checksum a sidecar records of a tensor file: FNV-1a 64 of its bytes, hex.
pub(super) fn fnv1a(bytes: &[u8]) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!("{h:016x}")
}

/// The bytes of the tensor file `path`, which must be those the sidecar's `checksum` names.
pub(super) fn read_checked(path: &Path, checksum: &str) -> Result<Vec<u8>, CheckpointError> {
    let bytes = fs::read(path).map_err(io_err(path))?;
    if fnv1a(&bytes) != checksum {
        return Err(CheckpointError::Checksum {
            path: path.to_path_buf(),
        });
    }
    Ok(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_the_suite_names_of_old_checkpoints_are_legacy() {
        assert_eq!(
            legacy_task_name("walker-walk").as_deref(),
            Some("dmc:walker-walk")
        );
        assert_eq!(
            legacy_task_name("humanoid-run").as_deref(),
            Some("dmc:humanoid-run")
        );
        for name in [
            "dmc:walker-walk",
            "pendulum",
            "fetch:reach",
            "reach",
            "walker",
        ] {
            assert_eq!(legacy_task_name(name), None, "{name}");
        }
    }
}
