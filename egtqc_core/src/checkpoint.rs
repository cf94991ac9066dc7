//! Checkpoints: a safetensors file of every learned tensor plus a JSON sidecar.
//!
//! Layout of a checkpoint directory:
//! - `model.safetensors`: `actor.*`, `critic.{n}.l{i}.*`, `critic_target.*` in PyTorch
//!   `nn.Linear` layout and names (so `safetensors.torch.load_file` gives a state dict), the
//!   flat Adam moments `optim.{actor,critic,log_alpha}.{m,v}`, `log_alpha` (F32), and
//!   `gamma`, `velocity` (F64, see [`crate::discount`]).
//! - `replay.safetensors` (optional): the replay buffer's slots, with its cursor in the sidecar;
//!   for goal tasks the hindsight buffer's live rows (`her.*`), with its bookkeeping in the
//!   sidecar, so goal-task runs resume and online learning continues on the trained data.
//! - `meta.json`: format version, dimensions, the run configuration, counters, RNG state and
//!   an FNV-1a checksum of each tensor file. It is written last (after the tensor files are
//!   renamed into place), so a crash mid-save never leaves a sidecar describing a partial model.

use std::collections::HashMap;
use std::fs;
use std::path::{Path, PathBuf};

use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::actor::Actor;
use crate::critic::critic_shape;
use crate::her::{HerReplayBuffer, HerSnapshot};
use crate::memory::Memory;
use crate::naming::{actor_tensors, critic_tensors, NamedRange};
use crate::nn::{Adam, AdamConfig};
use crate::replay::ReplayBuffer;
use crate::rng::Rng;
use crate::run_config::RunConfig;
use crate::tqc::{Learner, LearnerState};

/// Version of the checkpoint layout.
pub const FORMAT_VERSION: u32 = 1;
/// Tensor file of a checkpoint directory.
pub const MODEL_FILE: &str = "model.safetensors";
/// Replay file of a checkpoint directory.
pub const REPLAY_FILE: &str = "replay.safetensors";
/// Sidecar of a checkpoint directory.
pub const META_FILE: &str = "meta.json";

/// Why a checkpoint could not be written or read.
#[derive(Debug, Error)]
pub enum CheckpointError {
    /// File system error.
    #[error("{path}: {source}")]
    Io {
        /// Path involved.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// The sidecar is missing fields or not JSON.
    #[error("{path}: not a valid checkpoint sidecar: {message}")]
    Meta {
        /// Path of meta.json.
        path: PathBuf,
        /// Parser message.
        message: String,
    },
    /// A layout this build cannot read.
    #[error(
        "checkpoint format version {found} is not supported (this build reads {FORMAT_VERSION})"
    )]
    Version {
        /// Version found.
        found: u32,
    },
    /// The file's bytes differ from what the sidecar recorded.
    #[error("{path}: checksum mismatch (file corrupt or from another save)")]
    Checksum {
        /// File.
        path: PathBuf,
    },
    /// The tensor file does not parse.
    #[error("{path}: invalid safetensors data: {message}")]
    Tensors {
        /// File.
        path: PathBuf,
        /// Parser message.
        message: String,
    },
    /// A tensor is absent.
    #[error("{path}: tensor {name} is missing")]
    MissingTensor {
        /// File.
        path: PathBuf,
        /// Tensor name.
        name: String,
    },
    /// A tensor has another shape or type than the configuration implies.
    #[error("{path}: tensor {name} is {found}, expected {expected}")]
    Mismatch {
        /// File.
        path: PathBuf,
        /// Tensor name.
        name: String,
        /// What was found.
        found: String,
        /// What was expected.
        expected: String,
    },
    /// The tensors do not form a valid learner.
    #[error("checkpoint does not fit its configuration: {0}")]
    Learner(#[from] crate::tqc::LearnerError),
    /// Invalid configuration inside the sidecar.
    #[error("checkpoint configuration is invalid: {0}")]
    Config(#[from] crate::run_config::RunConfigError),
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

/// The sidecar.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct CheckpointMeta {
    /// Layout version.
    pub format_version: u32,
    /// Observation size.
    pub obs_dim: usize,
    /// Action size.
    pub act_dim: usize,
    /// The run's configuration (learner shapes come from here).
    pub config: RunConfig,
    /// Gradient steps taken.
    pub updates: u64,
    /// Adam step counters of actor, critic, log α.
    pub adam_steps: [u64; 3],
    /// Trainer progress, absent for checkpoints saved outside the trainer.
    pub progress: Option<TrainerProgress>,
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

/// The scalar state of a saved [`HerReplayBuffer`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HerMeta {
    /// Observation size without the goal.
    pub obs_dim: usize,
    pub goal_dim: usize,
    pub head: usize,
    pub n_complete: usize,
    pub n_episodes: usize,
    pub cur_len: usize,
    pub cur_id: u64,
}

/// A loaded checkpoint.
#[derive(Debug)]
pub struct Checkpoint {
    /// The sidecar.
    pub meta: CheckpointMeta,
    /// The learner, ready to act or to keep training.
    pub learner: Learner,
    /// The replay buffer, when it was saved.
    pub replay: Option<ReplayBuffer>,
    /// The hindsight buffer of a goal task, when it was saved.
    pub her: Option<HerReplayBuffer>,
}

impl Checkpoint {
    /// The saved experience as the trainer's storage, if any was saved.
    pub fn take_memory(&mut self) -> Option<Memory> {
        match (self.replay.take(), self.her.take()) {
            (Some(r), _) => Some(Memory::Plain(r)),
            (None, Some(h)) => Some(Memory::Her(h)),
            (None, None) => None,
        }
    }
}

fn fnv1a(bytes: &[u8]) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!("{h:016x}")
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> CheckpointError + '_ {
    move |source| CheckpointError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn f32_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

fn f64_bytes(v: &[f64]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// Tensors to write: name, dtype, shape, bytes.
type Entry = (String, Dtype, Vec<usize>, Vec<u8>);

fn named_entries(names: &[NamedRange], flat: &[f32], out: &mut Vec<Entry>) {
    for t in names {
        out.push((
            t.name.clone(),
            Dtype::F32,
            t.shape.clone(),
            f32_bytes(&flat[t.range.clone()]),
        ));
    }
}

fn serialize(entries: &[Entry], path: &Path) -> Result<Vec<u8>, CheckpointError> {
    let tensor_err = |e: safetensors::SafeTensorError| CheckpointError::Tensors {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    let views = entries
        .iter()
        .map(|(name, dtype, shape, bytes)| {
            TensorView::new(*dtype, shape.clone(), bytes)
                .map(|v| (name.clone(), v))
                .map_err(tensor_err)
        })
        .collect::<Result<Vec<_>, _>>()?;
    let info = HashMap::from([("format".to_string(), "egtqc-checkpoint".to_string())]);
    safetensors::serialize(views, Some(info)).map_err(tensor_err)
}

/// Writes `bytes` to `path` through a temporary file and a rename, so readers never see a
/// half-written file.
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), CheckpointError> {
    let tmp = path.with_extension("tmp");
    fs::write(&tmp, bytes).map_err(io_err(&tmp))?;
    fs::rename(&tmp, path).map_err(io_err(path))
}

/// Saves `learner` (and optionally its experience, plain or hindsight, and the trainer's
/// progress) into `dir`.
///
/// # Errors
/// File system errors.
pub fn save(
    dir: &Path,
    config: &RunConfig,
    learner: &Learner,
    memory: Option<&Memory>,
    progress: Option<TrainerProgress>,
) -> Result<(), CheckpointError> {
    fs::create_dir_all(dir).map_err(io_err(dir))?;
    let state = learner.export_state();
    let actor_shape = learner.actor().net().shape();
    let cshape = learner.critic().shape();
    let mut entries = Vec::new();
    named_entries(
        &actor_tensors(actor_shape, "actor"),
        &state.actor,
        &mut entries,
    );
    named_entries(
        &critic_tensors(cshape, "critic"),
        &state.critic,
        &mut entries,
    );
    named_entries(
        &critic_tensors(cshape, "critic_target"),
        &state.critic_target,
        &mut entries,
    );
    for (name, adam) in [
        ("actor", &state.actor_adam),
        ("critic", &state.critic_adam),
        ("log_alpha", &state.alpha_adam),
    ] {
        entries.push((
            format!("optim.{name}.m"),
            Dtype::F32,
            vec![adam.m.len()],
            f32_bytes(&adam.m),
        ));
        entries.push((
            format!("optim.{name}.v"),
            Dtype::F32,
            vec![adam.v.len()],
            f32_bytes(&adam.v),
        ));
    }
    entries.push((
        "log_alpha".into(),
        Dtype::F32,
        vec![1],
        f32_bytes(&[state.log_alpha]),
    ));
    entries.push((
        "gamma".into(),
        Dtype::F64,
        vec![1],
        f64_bytes(&[state.gamma]),
    ));
    entries.push((
        "velocity".into(),
        Dtype::F64,
        vec![1],
        f64_bytes(&[state.velocity]),
    ));
    let model_path = dir.join(MODEL_FILE);
    let model = serialize(&entries, &model_path)?;
    write_atomic(&model_path, &model)?;

    let (mut replay_len, mut replay_cursor, mut replay_checksum) = (0, 0, String::new());
    let mut her_meta = None;
    let replay_path = dir.join(REPLAY_FILE);
    match memory.filter(|m| !m.is_empty() || matches!(m, Memory::Her(h) if h.in_progress_len() > 0))
    {
        Some(Memory::Her(her)) => {
            let snap = her.snapshot();
            let (o, g, a) = her.dims();
            let n = snap.rows();
            let f64s = |v: &[u64]| -> Vec<u8> {
                v.iter().flat_map(|&x| (x as f64).to_le_bytes()).collect()
            };
            let u32s = |v: &[u32]| -> Vec<u8> {
                v.iter().flat_map(|&x| (x as f64).to_le_bytes()).collect()
            };
            let entries: Vec<Entry> = vec![
                (
                    "her.obs".into(),
                    Dtype::F32,
                    vec![n, o],
                    f32_bytes(&snap.obs),
                ),
                (
                    "her.achieved_goal".into(),
                    Dtype::F32,
                    vec![n, g],
                    f32_bytes(&snap.achieved_goal),
                ),
                (
                    "her.desired_goal".into(),
                    Dtype::F32,
                    vec![n, g],
                    f32_bytes(&snap.desired_goal),
                ),
                (
                    "her.action".into(),
                    Dtype::F32,
                    vec![n, a],
                    f32_bytes(&snap.action),
                ),
                (
                    "her.reward".into(),
                    Dtype::F32,
                    vec![n],
                    f32_bytes(&snap.reward),
                ),
                (
                    "her.next_obs".into(),
                    Dtype::F32,
                    vec![n, o],
                    f32_bytes(&snap.next_obs),
                ),
                (
                    "her.next_achieved_goal".into(),
                    Dtype::F32,
                    vec![n, g],
                    f32_bytes(&snap.next_achieved_goal),
                ),
                (
                    "her.terminated".into(),
                    Dtype::F32,
                    vec![n],
                    f32_bytes(&snap.terminated),
                ),
                (
                    "her.episode_id".into(),
                    Dtype::F64,
                    vec![n],
                    f64s(&snap.ep_id),
                ),
                (
                    "her.episode_step".into(),
                    Dtype::F64,
                    vec![n],
                    u32s(&snap.ep_t),
                ),
                (
                    "her.episode_length".into(),
                    Dtype::F64,
                    vec![n],
                    u32s(&snap.ep_len),
                ),
            ];
            let bytes = serialize(&entries, &replay_path)?;
            write_atomic(&replay_path, &bytes)?;
            replay_checksum = fnv1a(&bytes);
            her_meta = Some(HerMeta {
                obs_dim: o,
                goal_dim: g,
                head: snap.head,
                n_complete: snap.n_complete,
                n_episodes: snap.n_episodes,
                cur_len: snap.cur_len,
                cur_id: snap.cur_id,
            });
        }
        Some(Memory::Plain(buf)) => {
            let (o, a) = buf.dims();
            let n = buf.len();
            let (cols, next) = buf.columns();
            let names = ["obs", "action", "reward", "next_obs", "terminated"];
            let shapes = [vec![n, o], vec![n, a], vec![n], vec![n, o], vec![n]];
            let entries: Vec<Entry> = names
                .iter()
                .zip(shapes)
                .zip(cols)
                .map(|((name, shape), col)| (name.to_string(), Dtype::F32, shape, f32_bytes(col)))
                .collect();
            let bytes = serialize(&entries, &replay_path)?;
            write_atomic(&replay_path, &bytes)?;
            replay_len = n;
            replay_cursor = next;
            replay_checksum = fnv1a(&bytes);
        }
        None => {
            if replay_path.exists() {
                fs::remove_file(&replay_path).map_err(io_err(&replay_path))?;
            }
        }
    }

    let meta = CheckpointMeta {
        format_version: FORMAT_VERSION,
        obs_dim: learner.obs_dim(),
        act_dim: learner.act_dim(),
        config: config.clone(),
        updates: state.updates,
        adam_steps: [
            state.actor_adam.step,
            state.critic_adam.step,
            state.alpha_adam.step,
        ],
        progress,
        replay_len,
        replay_cursor,
        model_checksum: fnv1a(&model),
        replay_checksum,
        her: her_meta,
    };
    let meta_path = dir.join(META_FILE);
    let json = serde_json::to_vec_pretty(&meta).map_err(|e| CheckpointError::Meta {
        path: meta_path.clone(),
        message: e.to_string(),
    })?;
    write_atomic(&meta_path, &json)
}

struct Reader<'a> {
    path: &'a Path,
    tensors: SafeTensors<'a>,
}

fn load_her(
    dir: &Path,
    meta: &CheckpointMeta,
    h: &HerMeta,
) -> Result<HerReplayBuffer, CheckpointError> {
    let path = dir.join(REPLAY_FILE);
    let bytes = read_checked(&path, &meta.replay_checksum)?;
    let r = parse_tensors(&path, &bytes)?;
    let n = h.n_complete + h.cur_len;
    let (o, g, a) = (h.obs_dim, h.goal_dim, meta.act_dim);
    let index = |name: &str| -> Result<Vec<f64>, CheckpointError> {
        Ok(r.raw(name, Dtype::F64, &[n])?
            .chunks_exact(8)
            .map(|b| f64::from_le_bytes(b.try_into().expect("8 bytes")))
            .collect())
    };
    let snap = HerSnapshot {
        head: h.head,
        n_complete: h.n_complete,
        n_episodes: h.n_episodes,
        cur_len: h.cur_len,
        cur_id: h.cur_id,
        obs: r.f32s("her.obs", &[n, o])?,
        achieved_goal: r.f32s("her.achieved_goal", &[n, g])?,
        desired_goal: r.f32s("her.desired_goal", &[n, g])?,
        action: r.f32s("her.action", &[n, a])?,
        reward: r.f32s("her.reward", &[n])?,
        next_obs: r.f32s("her.next_obs", &[n, o])?,
        next_achieved_goal: r.f32s("her.next_achieved_goal", &[n, g])?,
        terminated: r.f32s("her.terminated", &[n])?,
        ep_id: index("her.episode_id")?
            .into_iter()
            .map(|x| x as u64)
            .collect(),
        ep_t: index("her.episode_step")?
            .into_iter()
            .map(|x| x as u32)
            .collect(),
        ep_len: index("her.episode_length")?
            .into_iter()
            .map(|x| x as u32)
            .collect(),
    };
    let capacity = meta.config.train.buffer_size.max(n);
    let config = meta.config.train.her.unwrap_or_default();
    HerReplayBuffer::from_snapshot(capacity, o, g, a, config, &snap).map_err(|e| {
        CheckpointError::Tensors {
            path,
            message: e.to_string(),
        }
    })
}

impl Reader<'_> {
    fn raw(&self, name: &str, dtype: Dtype, shape: &[usize]) -> Result<&[u8], CheckpointError> {
        let t = self
            .tensors
            .tensor(name)
            .map_err(|_| CheckpointError::MissingTensor {
                path: self.path.to_path_buf(),
                name: name.to_string(),
            })?;
        if t.dtype() != dtype || t.shape() != shape {
            return Err(CheckpointError::Mismatch {
                path: self.path.to_path_buf(),
                name: name.to_string(),
                found: format!("{:?} {:?}", t.dtype(), t.shape()),
                expected: format!("{dtype:?} {shape:?}"),
            });
        }
        Ok(t.data())
    }

    fn f32s(&self, name: &str, shape: &[usize]) -> Result<Vec<f32>, CheckpointError> {
        let data = self.raw(name, Dtype::F32, shape)?;
        Ok(data
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes(b.try_into().expect("4 bytes")))
            .collect())
    }

    fn f64_scalar(&self, name: &str) -> Result<f64, CheckpointError> {
        let data = self.raw(name, Dtype::F64, &[1])?;
        Ok(f64::from_le_bytes(data.try_into().expect("8 bytes")))
    }

    fn flat(&self, names: &[NamedRange], len: usize) -> Result<Vec<f32>, CheckpointError> {
        let mut out = vec![0.0; len];
        for t in names {
            out[t.range.clone()].copy_from_slice(&self.f32s(&t.name, &t.shape)?);
        }
        Ok(out)
    }
}

fn read_checked(path: &Path, checksum: &str) -> Result<Vec<u8>, CheckpointError> {
    let bytes = fs::read(path).map_err(io_err(path))?;
    if fnv1a(&bytes) != checksum {
        return Err(CheckpointError::Checksum {
            path: path.to_path_buf(),
        });
    }
    Ok(bytes)
}

fn parse_tensors<'a>(path: &'a Path, bytes: &'a [u8]) -> Result<Reader<'a>, CheckpointError> {
    let tensors = SafeTensors::deserialize(bytes).map_err(|e| CheckpointError::Tensors {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    Ok(Reader { path, tensors })
}

/// Reads only the sidecar of a checkpoint directory.
///
/// # Errors
/// Missing or invalid `meta.json`, or an unsupported version.
pub fn load_meta(dir: &Path) -> Result<CheckpointMeta, CheckpointError> {
    let meta_path = dir.join(META_FILE);
    let text = fs::read_to_string(&meta_path).map_err(io_err(&meta_path))?;
    let meta: CheckpointMeta = serde_json::from_str(&text).map_err(|e| CheckpointError::Meta {
        path: meta_path.clone(),
        message: e.to_string(),
    })?;
    if meta.format_version != FORMAT_VERSION {
        return Err(CheckpointError::Version {
            found: meta.format_version,
        });
    }
    meta.config.validate()?;
    Ok(meta)
}

/// Loads a checkpoint directory written by [`save`].
///
/// # Errors
/// Missing files, checksum mismatches, unparsable tensors, or tensors that do not match the
/// recorded configuration — each named in the error.
pub fn load(dir: &Path) -> Result<Checkpoint, CheckpointError> {
    let meta = load_meta(dir)?;
    let (o, a) = (meta.obs_dim, meta.act_dim);
    let lc = &meta.config.learner;
    let model_path = dir.join(MODEL_FILE);
    let bytes = read_checked(&model_path, &meta.model_checksum)?;
    let r = parse_tensors(&model_path, &bytes)?;
    let actor_shape = Actor::shape(o, a, &lc.actor_hidden);
    let cshape = critic_shape(o, a, &lc.critic_hidden, lc.critics, lc.atoms);
    let adam = |name: &str, lr: f32, len: usize, step: u64| -> Result<Adam, CheckpointError> {
        Ok(Adam {
            config: AdamConfig::with_lr(lr),
            step,
            m: r.f32s(&format!("optim.{name}.m"), &[len])?,
            v: r.f32s(&format!("optim.{name}.v"), &[len])?,
        })
    };
    let state = LearnerState {
        actor: r.flat(
            &actor_tensors(&actor_shape, "actor"),
            actor_shape.param_count(),
        )?,
        critic: r.flat(&critic_tensors(&cshape, "critic"), cshape.param_count())?,
        critic_target: r.flat(
            &critic_tensors(&cshape, "critic_target"),
            cshape.param_count(),
        )?,
        actor_adam: adam(
            "actor",
            lc.actor_lr,
            actor_shape.param_count(),
            meta.adam_steps[0],
        )?,
        critic_adam: adam(
            "critic",
            lc.critic_lr,
            cshape.param_count(),
            meta.adam_steps[1],
        )?,
        alpha_adam: adam("log_alpha", lc.alpha_lr, 1, meta.adam_steps[2])?,
        log_alpha: r.f32s("log_alpha", &[1])?[0],
        gamma: r.f64_scalar("gamma")?,
        velocity: r.f64_scalar("velocity")?,
        updates: meta.updates,
    };
    let learner = Learner::from_state(lc.clone(), o, a, state)?;

    let replay =
        if meta.replay_len > 0 {
            let path = dir.join(REPLAY_FILE);
            let bytes = read_checked(&path, &meta.replay_checksum)?;
            let r = parse_tensors(&path, &bytes)?;
            let n = meta.replay_len;
            let obs = r.f32s("obs", &[n, o])?;
            let action = r.f32s("action", &[n, a])?;
            let reward = r.f32s("reward", &[n])?;
            let next_obs = r.f32s("next_obs", &[n, o])?;
            let terminated = r.f32s("terminated", &[n])?;
            let cols = [
                &obs[..],
                &action[..],
                &reward[..],
                &next_obs[..],
                &terminated[..],
            ];
            let capacity = meta.config.train.buffer_size.max(n);
            let buf = ReplayBuffer::from_columns(capacity, o, a, cols, meta.replay_cursor)
                .map_err(|e| CheckpointError::Tensors {
                    path: path.clone(),
                    message: e.to_string(),
                })?;
            Some(buf)
        } else {
            None
        };
    let her = match &meta.her {
        Some(h) => Some(load_her(dir, &meta, h)?),
        None => None,
    };
    Ok(Checkpoint {
        meta,
        learner,
        replay,
        her,
    })
}
