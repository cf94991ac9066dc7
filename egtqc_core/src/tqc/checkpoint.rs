//! The learner's part of a checkpoint's `model.safetensors`: the code that names a learner's
//! tensors lives with the learner, so a new piece of learned state is saved where it is
//! defined, and the checkpoint module only hands this part its file.
//!
//! Tensors, in file order: `actor.*`, `critic.{n}.l{i}.*`, `critic_target.*` in PyTorch
//! `nn.Linear` layout and names ([`crate::naming`]; `safetensors.torch.load_file` gives a
//! state dict), the flat Adam moments `optim.{actor,critic,log_alpha}.{m,v}`, `log_alpha`
//! (F32), `gamma` and `velocity` (F64, see [`crate::discount`]), then the observation
//! statistics when the learner normalizes ([`crate::normalize`]). The gradient-step and Adam
//! step counters go in the sidecar ([`LearnerCounters`]).

use std::path::Path;

use super::{Learner, LearnerState};
use crate::actor::Actor;
use crate::checkpoint::{
    check_capacity, CheckpointError, CheckpointMeta, TensorReader, TensorWriter,
};
use crate::critic::critic_shape;
use crate::env::TaskInterface;
use crate::naming::{actor_tensors, critic_tensors};
use crate::nn::{Adam, AdamConfig};
use crate::normalize::ObsNormalizer;

/// What the sidecar records of a learner beside its tensors.
pub(crate) struct LearnerCounters {
    /// Gradient steps taken.
    pub(crate) updates: u64,
    /// Adam step counters of actor, critic, log α.
    pub(crate) adam_steps: [u64; 3],
}

/// The optimisers' tensor stems, in file order.
const OPTIMIZERS: [&str; 3] = ["actor", "critic", "log_alpha"];

impl Learner {
    /// Adds every learned tensor to `w` (see the module doc), in file order, the Adam
    /// moments only with `optimizer`; returns the counters the sidecar keeps (Adam steps 0
    /// without the moments: what a fresh optimiser starts from).
    pub(crate) fn write_tensors(&self, w: &mut TensorWriter, optimizer: bool) -> LearnerCounters {
        let state = self.export_state();
        let actor_shape = self.actor().net().shape();
        let cshape = self.critic().shape();
        w.flat(&actor_tensors(actor_shape, "actor"), &state.actor);
        w.flat(&critic_tensors(cshape, "critic"), &state.critic);
        let target = critic_tensors(cshape, "critic_target");
        w.flat(&target, &state.critic_target);
        let adams = [&state.actor_adam, &state.critic_adam, &state.alpha_adam];
        if optimizer {
            for (name, adam) in OPTIMIZERS.into_iter().zip(adams) {
                for (moment, v) in [("m", &adam.m), ("v", &adam.v)] {
                    w.f32s(format!("optim.{name}.{moment}"), vec![v.len()], v);
                }
            }
        }
        w.f32s("log_alpha", vec![1], &[state.log_alpha]);
        for (name, x) in [("gamma", state.gamma), ("velocity", state.velocity)] {
            w.f64s(name, vec![1], &[x]);
        }
        if let Some(n) = self.normalizer() {
            n.write_tensors(w);
        }
        LearnerCounters {
            updates: state.updates,
            adam_steps: adams.map(|a| if optimizer { a.step } else { 0 }),
        }
    }

    /// Rebuilds the learner that [`Learner::write_tensors`] wrote into `r`, with the shapes
    /// and counters of the sidecar `meta`, and the observation statistics its
    /// `[train.normalize]` asks for.
    ///
    /// # Errors
    /// A missing tensor or one of another shape, a state that is not a valid learner, or
    /// unusable statistics, each named.
    pub(crate) fn read_tensors(
        r: &TensorReader<'_>,
        meta: &CheckpointMeta,
    ) -> Result<Self, CheckpointError> {
        let (o, a) = (meta.obs_dim, meta.act_dim);
        let lc = &meta.config.learner;
        let actor_shape = Actor::shape(o, a, &lc.actor_hidden);
        let cshape = critic_shape(o, a, &lc.critic_hidden, lc.critics, lc.atoms);
        // Without the moments (an export for serving), fresh optimisers.
        let adam = |name: &str, lr: f32, len: usize, step: u64| -> Result<Adam, CheckpointError> {
            if !meta.optimizer {
                return Ok(Adam::new(AdamConfig::with_lr(lr), len));
            }
            Ok(Adam {
                config: AdamConfig::with_lr(lr),
                step,
                m: r.f32s(&format!("optim.{name}.m"), &[len])?,
                v: r.f32s(&format!("optim.{name}.v"), &[len])?,
            })
        };
        let (actor_len, critic_len) = (actor_shape.param_count(), cshape.param_count());
        let steps = meta.adam_steps;
        let state = LearnerState {
            actor: r.flat(&actor_tensors(&actor_shape, "actor"), actor_len)?,
            critic: r.flat(&critic_tensors(&cshape, "critic"), critic_len)?,
            critic_target: r.flat(&critic_tensors(&cshape, "critic_target"), critic_len)?,
            actor_adam: adam(OPTIMIZERS[0], lc.actor_lr, actor_len, steps[0])?,
            critic_adam: adam(OPTIMIZERS[1], lc.critic_lr, critic_len, steps[1])?,
            alpha_adam: adam(OPTIMIZERS[2], lc.alpha_lr, 1, steps[2])?,
            log_alpha: r.f32s("log_alpha", &[1])?[0],
            gamma: r.f64_scalar("gamma")?,
            velocity: r.f64_scalar("velocity")?,
            updates: meta.updates,
        };
        let mut learner = Learner::from_state(lc.clone(), o, a, state)?;
        let normalizer = match meta.config.train.normalize {
            Some(config) => {
                let goal_dim = meta.task.as_ref().and_then(TaskInterface::goal_dim);
                let obs_dim = o.saturating_sub(goal_dim.unwrap_or(0));
                Some(ObsNormalizer::read_tensors(r, config, obs_dim, goal_dim)?)
            }
            None => None,
        };
        learner.set_normalizer(normalizer)?;
        Ok(learner)
    }

    /// Checks the sizes a sidecar records before anything is allocated for them (issue 17's
    /// fuzzing: a huge `buffer_size` or `batch_size` aborted the process on its allocation).
    /// Every parameter, Adam moment and target weight is an F32 of the model file of
    /// `file_bytes`, so they cannot outnumber its bytes / 4; this also keeps the shape
    /// arithmetic from overflowing. The learner's minibatch buffers are probed too.
    ///
    /// # Errors
    /// [`CheckpointError::Meta`] on `sidecar`, saying which size cannot be.
    pub(crate) fn check_saved_sizes(
        meta: &CheckpointMeta,
        file_bytes: usize,
        sidecar: &Path,
    ) -> Result<(), CheckpointError> {
        let (o, a, lc) = (meta.obs_dim, meta.act_dim, &meta.config.learner);
        let sizes = |first: Option<usize>, hidden: &[usize], last: Option<usize>| {
            let mut s = vec![first?];
            s.extend_from_slice(hidden);
            s.push(last?);
            Some(s)
        };
        let actor = sizes(Some(o), &lc.actor_hidden, a.checked_mul(2));
        let critic = sizes(o.checked_add(a), &lc.critic_hidden, Some(lc.atoms));
        // Parameters and two Adam moments of the actor; critics, targets and two moments.
        let (actor_copies, critic_copies) = if meta.optimizer { (3, 4) } else { (1, 2) };
        let floats = actor
            .and_then(|s| checked_params(1, &s)?.checked_mul(actor_copies))
            .zip(critic.and_then(|s| checked_params(lc.critics, &s)?.checked_mul(critic_copies)))
            .and_then(|(x, y)| x.checked_add(y));
        if !matches!(floats, Some(n) if o > 0 && a > 0 && n <= file_bytes / 4) {
            return Err(CheckpointError::Meta {
                path: sidecar.to_path_buf(),
                message: format!(
                    "its sizes ({o} observations, {a} actions and the configured layers) need \
                     more parameters than the {file_bytes}-byte model file holds"
                ),
            });
        }
        // The learner keeps minibatch buffers of `batch_size` rows through every layer (a
        // generous estimate: 8 floats per unit), sized from the sidecar alone.
        let units = |hidden: &[usize], extra: usize| {
            hidden.iter().try_fold(extra, |t, &h| t.checked_add(h))
        };
        let per_row = units(&lc.actor_hidden, 3 * a + o)
            .zip(units(&lc.critic_hidden, lc.atoms).and_then(|u| u.checked_mul(lc.critics)))
            .and_then(|(x, y)| x.checked_add(y)?.checked_add(o + a)?.checked_mul(8 * 4));
        let per_row = per_row.unwrap_or(usize::MAX);
        check_capacity(lc.batch_size, per_row, "minibatch", sidecar)
    }
}

/// Parameters of an ensemble of `members` MLPs with layer `sizes`, `None` on overflow (the
/// count `EnsembleShape::param_count` gives when it does not overflow).
fn checked_params(members: usize, sizes: &[usize]) -> Option<usize> {
    sizes.windows(2).try_fold(0usize, |total, w| {
        let layer = w[0].checked_mul(w[1])?.checked_add(w[1])?;
        total.checked_add(layer.checked_mul(members)?)
    })
}
