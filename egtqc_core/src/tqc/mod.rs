//! The TQC / EG-TQC learner: one gradient step of temperature, discount, critics and actor.
//!
//! Step order follows sb3-contrib's `TQC.train` with Algorithm 1 of the paper inserted:
//! 1. sample a_π, log π at s (kept for the actor loss);
//! 2. α used this step = exp(log α) *before* its update; J(α) is computed and log α stepped;
//! 3. γ_H is updated from that J(α) (EG-TQC; a no-op for fixed γ);
//! 4. the truncated target is built at s′ with the new γ_H;
//! 5. the critics take a quantile-Huber step;
//! 6. the actor loss α·log π − mean(Z(s, a_π)) uses the *updated* critics;
//! 7. the target critics are Polyak-averaged.
//!
//! All buffers are allocated when the learner is built; an update allocates nothing. Updates
//! are data-parallel over minibatch rows ([`Learner::with_threads`]).
//!
//! A learner may own an [`ObsNormalizer`] (run files with `[train.normalize]`): then
//! [`Learner::act`] rescales its input with it, and whoever samples a minibatch passes it
//! through [`Learner::normalize_batch`] before [`Learner::update`]. The update itself never
//! looks at raw observations, so it is the same code, golden-tested, either way.

mod checkpoint;
mod shard;

use rayon::prelude::*;
use thiserror::Error;

use crate::actor::{Actor, ActorPass};
use crate::config::{ConfigError, LearnerConfig};
use crate::critic::critic_shape;
use crate::discount::{Discount, DiscountTrace};
use crate::nn::adam::polyak_update;
use crate::nn::{Adam, AdamConfig, Ensemble, EnsembleShape};
use crate::normalize::ObsNormalizer;
use crate::rng::Rng;
use crate::temperature::Temperature;
use shard::{Nets, Shard};

/// Errors building a learner.
#[derive(Debug, Error)]
pub enum LearnerError {
    /// The configuration is inconsistent.
    #[error("invalid learner configuration")]
    Config(#[from] ConfigError),
    /// A state buffer of the wrong size.
    #[error("{what} has {got} values, the configuration needs {expected}")]
    StateSize {
        /// Which buffer.
        what: &'static str,
        /// Values given.
        got: usize,
        /// Values needed.
        expected: usize,
    },
    /// A network whose layer sizes do not match the configuration.
    #[error("the {what} network's shape does not match the configuration")]
    Shape {
        /// Which network.
        what: &'static str,
    },
    /// NaN or infinity in restored parameters.
    #[error("restored parameters contain NaN or infinity")]
    NonFinite,
    /// Normalization statistics for another input size.
    #[error("the normalizer is for inputs of {normalizer} values, the networks take {networks}")]
    NormalizerSize {
        /// The normalizer's input size.
        normalizer: usize,
        /// The networks' input size.
        networks: usize,
    },
    /// Zero-sized observation or action space.
    #[error("observation and action dimensions must be positive (got {obs_dim}, {act_dim})")]
    Dimensions {
        /// Observation size.
        obs_dim: usize,
        /// Action size.
        act_dim: usize,
    },
}

/// A minibatch of transitions, row-major, `rows` rows.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Batch {
    /// Number of transitions.
    pub rows: usize,
    /// `rows × obs_dim`.
    pub obs: Vec<f32>,
    /// `rows × act_dim`, squashed actions in [−1, 1].
    pub action: Vec<f32>,
    /// `rows`.
    pub reward: Vec<f32>,
    /// `rows × obs_dim`.
    pub next_obs: Vec<f32>,
    /// `rows`, 1.0 where the episode terminated (not merely truncated).
    pub terminated: Vec<f32>,
}

impl Batch {
    /// A zeroed batch of `rows` rows.
    pub fn zeros(rows: usize, obs_dim: usize, act_dim: usize) -> Self {
        Self {
            rows,
            obs: vec![0.0; rows * obs_dim],
            action: vec![0.0; rows * act_dim],
            reward: vec![0.0; rows],
            next_obs: vec![0.0; rows * obs_dim],
            terminated: vec![0.0; rows],
        }
    }
}

/// What one update did, for logs and metrics.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct UpdateStats {
    /// Quantile Huber loss of the critics (before their step).
    pub critic_loss: f64,
    /// Actor loss α·log π − mean Z.
    pub actor_loss: f64,
    /// J(α) before the temperature step.
    pub alpha_loss: f64,
    /// α used in this step's targets and actor loss.
    pub alpha: f64,
    /// Mean −log π(a|s) of the batch.
    pub entropy: f64,
    /// Discount state after this step.
    pub discount: DiscountTrace,
}

/// Preallocated per-update buffers.
#[derive(Clone, Debug)]
struct Scratch {
    shards: Vec<Shard>,
    noise_pi: Vec<f32>,
    noise_next: Vec<f32>,
    single: ActorPass,
    /// One normalized input of [`Learner::act`].
    input: Vec<f32>,
    actor_grads: Vec<f32>,
    critic_grads: Vec<f32>,
}

/// Runs `f` on every shard, in parallel on the current rayon pool when there are several.
fn for_each_shard(shards: &mut [Shard], f: impl Fn(&mut Shard) + Send + Sync) {
    if let [only] = shards {
        f(only);
    } else {
        shards.par_iter_mut().for_each(f);
    }
}

/// `total = Σ parts`, element-wise, in shard order.
fn sum_into<'a>(total: &mut [f32], mut parts: impl Iterator<Item = &'a [f32]>) {
    total.copy_from_slice(parts.next().expect("at least one shard"));
    for part in parts {
        for (t, &p) in total.iter_mut().zip(part) {
            *t += p;
        }
    }
}

/// Sums the shards' gradients (`grads_of`) into `total` and takes one Adam step on `params`,
/// in `parts` contiguous chunks on the current rayon pool when `parts > 1`. Both are
/// element-wise, so the bits do not depend on `parts`; summing and stepping chunk by chunk
/// reads each gradient while it is still in cache.
fn reduce_and_step(
    opt: &mut Adam,
    params: &mut [f32],
    total: &mut [f32],
    shards: &[Shard],
    grads_of: impl Fn(&Shard) -> &[f32] + Sync,
    parts: usize,
) {
    let step = opt.begin_step();
    let chunk = params.len().div_ceil(parts.max(1)).next_multiple_of(16);
    let apply = |i: usize, p: &mut [f32], t: &mut [f32], m: &mut [f32], v: &mut [f32]| {
        let lo = i * chunk;
        let hi = lo + p.len();
        sum_into(t, shards.iter().map(|sh| &grads_of(sh)[lo..hi]));
        step.apply(p, t, m, v);
    };
    if parts <= 1 {
        apply(0, params, total, &mut opt.m, &mut opt.v);
        return;
    }
    params
        .par_chunks_mut(chunk)
        .zip(total.par_chunks_mut(chunk))
        .zip(opt.m.par_chunks_mut(chunk))
        .zip(opt.v.par_chunks_mut(chunk))
        .enumerate()
        .for_each(|(i, (((p, t), m), v))| apply(i, p, t, m, v));
}

/// Validates `config` and the dimensions, and returns the actor and critic network shapes.
fn network_shapes(
    config: &LearnerConfig,
    obs_dim: usize,
    act_dim: usize,
) -> Result<(EnsembleShape, EnsembleShape), LearnerError> {
    config.validate()?;
    if obs_dim == 0 || act_dim == 0 {
        return Err(LearnerError::Dimensions { obs_dim, act_dim });
    }
    Ok((
        Actor::shape(obs_dim, act_dim, &config.actor_hidden),
        critic_shape(
            obs_dim,
            act_dim,
            &config.critic_hidden,
            config.critics,
            config.atoms,
        ),
    ))
}

/// The complete learner state.
#[derive(Clone, Debug)]
pub struct Learner {
    config: LearnerConfig,
    obs_dim: usize,
    act_dim: usize,
    actor: Actor,
    actor_opt: Adam,
    critic: Ensemble<f32>,
    critic_target: Ensemble<f32>,
    critic_opt: Adam,
    temperature: Temperature,
    discount: Discount,
    updates: u64,
    /// Input statistics applied when acting and to sampled minibatches (`None`: raw inputs).
    normalizer: Option<ObsNormalizer>,
    scratch: Scratch,
    threads: usize,
}

impl Learner {
    /// A freshly initialised learner (targets start as copies of the critics).
    ///
    /// # Errors
    /// Invalid configuration or zero dimensions.
    pub fn new(
        config: LearnerConfig,
        obs_dim: usize,
        act_dim: usize,
        rng: &mut Rng,
    ) -> Result<Self, LearnerError> {
        let (_, shape) = network_shapes(&config, obs_dim, act_dim)?;
        let actor = Actor::new(obs_dim, act_dim, &config.actor_hidden, rng);
        let critic = Ensemble::init(shape, rng);
        Self::from_parts(config, actor, critic.clone(), critic)
    }

    /// A learner around given networks, with fresh optimisers, α and discount.
    ///
    /// # Errors
    /// Invalid configuration, or networks whose shapes do not fit it.
    pub fn from_parts(
        config: LearnerConfig,
        actor: Actor,
        critic: Ensemble<f32>,
        critic_target: Ensemble<f32>,
    ) -> Result<Self, LearnerError> {
        let (obs_dim, act_dim) = (actor.obs_dim(), actor.act_dim());
        let (actor_shape, shape) = network_shapes(&config, obs_dim, act_dim)?;
        let expected = [
            ("critic", critic.shape() == &shape),
            ("critic_target", critic_target.shape() == &shape),
            ("actor", actor.net().shape() == &actor_shape),
        ];
        if let Some((what, _)) = expected.iter().find(|(_, ok)| !ok) {
            return Err(LearnerError::Shape { what });
        }
        let b = config.batch_size;
        let scratch = Scratch {
            shards: Vec::new(),
            noise_pi: vec![0.0; b * act_dim],
            noise_next: vec![0.0; b * act_dim],
            single: actor.pass(1),
            input: vec![0.0; obs_dim],
            actor_grads: vec![0.0; actor.net().params().len()],
            critic_grads: vec![0.0; critic.params().len()],
        };
        let target_entropy = config.target_entropy.unwrap_or(-(act_dim as f32));
        Ok(Self {
            actor_opt: Adam::new(
                AdamConfig::with_lr(config.actor_lr),
                actor.net().params().len(),
            ),
            critic_opt: Adam::new(AdamConfig::with_lr(config.critic_lr), critic.params().len()),
            temperature: Temperature::new(
                config.initial_alpha,
                target_entropy,
                AdamConfig::with_lr(config.alpha_lr),
            ),
            discount: Discount::new(config.discount).map_err(ConfigError::from)?,
            updates: 0,
            normalizer: None,
            obs_dim,
            act_dim,
            actor,
            critic,
            critic_target,
            config,
            scratch,
            threads: 0,
        }
        .with_threads(1))
    }

    /// Splits each minibatch over `threads` shards (data-parallel over rows, each shard at
    /// least 16 rows). Updates then run on the current rayon pool; call them inside
    /// `ThreadPool::install` with that many threads.
    pub fn with_threads(mut self, threads: usize) -> Self {
        self.set_threads(threads);
        self
    }

    /// See [`Learner::with_threads`]; reallocates the per-shard buffers.
    pub fn set_threads(&mut self, threads: usize) {
        let b = self.config.batch_size;
        let n = threads.clamp(1, (b / 16).max(1));
        if n == self.threads {
            return;
        }
        let nets = self.nets();
        let shards = (0..n)
            .map(|i| {
                let (start, end) = (i * b / n, (i + 1) * b / n);
                Shard::new(&nets, start, end - start)
            })
            .collect();
        self.scratch.shards = shards;
        self.threads = n;
    }

    /// Shards an update is split into.
    pub fn threads(&self) -> usize {
        self.threads
    }

    fn nets(&self) -> Nets<'_> {
        Nets {
            actor: &self.actor,
            critic: &self.critic,
            critic_target: &self.critic_target,
            atoms: self.config.atoms,
            kept: self.config.kept_atoms(),
        }
    }

    /// The settings.
    pub fn config(&self) -> &LearnerConfig {
        &self.config
    }
    /// Observation size.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }
    /// Action size.
    pub fn act_dim(&self) -> usize {
        self.act_dim
    }
    /// The policy.
    pub fn actor(&self) -> &Actor {
        &self.actor
    }
    /// The online critics.
    pub fn critic(&self) -> &Ensemble<f32> {
        &self.critic
    }
    /// The target critics.
    pub fn critic_target(&self) -> &Ensemble<f32> {
        &self.critic_target
    }
    /// The temperature.
    pub fn temperature(&self) -> &Temperature {
        &self.temperature
    }
    /// The discount schedule.
    pub fn discount(&self) -> &Discount {
        &self.discount
    }
    /// Gradient steps taken.
    pub fn updates(&self) -> u64 {
        self.updates
    }
    /// Adam states of actor and critics.
    pub fn optimizers(&self) -> (&Adam, &Adam) {
        (&self.actor_opt, &self.critic_opt)
    }

    /// A copy of every piece of learned state (parameters, optimiser moments, α, γ_H, v).
    pub fn export_state(&self) -> LearnerState {
        LearnerState {
            actor: self.actor.net().params().to_vec(),
            critic: self.critic.params().to_vec(),
            critic_target: self.critic_target.params().to_vec(),
            actor_adam: self.actor_opt.clone(),
            critic_adam: self.critic_opt.clone(),
            alpha_adam: self.temperature.optimizer.clone(),
            log_alpha: self.temperature.log_alpha,
            gamma: self.discount.gamma(),
            velocity: self.discount.velocity(),
            updates: self.updates,
        }
    }

    /// Rebuilds a learner from exported state.
    ///
    /// # Errors
    /// Invalid configuration, parameter counts that do not fit it, a non-finite value, or a
    /// discount outside the configured range.
    pub fn from_state(
        config: LearnerConfig,
        obs_dim: usize,
        act_dim: usize,
        state: LearnerState,
    ) -> Result<Self, LearnerError> {
        let (actor_shape, shape) = network_shapes(&config, obs_dim, act_dim)?;
        let checks = [
            ("actor", state.actor.len(), actor_shape.param_count()),
            ("critic", state.critic.len(), shape.param_count()),
            (
                "critic_target",
                state.critic_target.len(),
                shape.param_count(),
            ),
            (
                "actor Adam",
                state.actor_adam.m.len(),
                actor_shape.param_count(),
            ),
            (
                "critic Adam",
                state.critic_adam.m.len(),
                shape.param_count(),
            ),
            ("alpha Adam", state.alpha_adam.m.len(), 1),
        ];
        for (what, got, expected) in checks {
            if got != expected {
                return Err(LearnerError::StateSize {
                    what,
                    got,
                    expected,
                });
            }
        }
        let all_finite = [&state.actor, &state.critic, &state.critic_target]
            .iter()
            .all(|v| v.iter().all(|x| x.is_finite()))
            && state.log_alpha.is_finite();
        if !all_finite {
            return Err(LearnerError::NonFinite);
        }
        let actor = Actor::from_net(Ensemble::from_params(actor_shape, state.actor), act_dim);
        let critic = Ensemble::from_params(shape.clone(), state.critic);
        let target = Ensemble::from_params(shape, state.critic_target);
        let discount = Discount::restore(config.discount, state.gamma, state.velocity)
            .map_err(ConfigError::from)?;
        let mut learner = Self::from_parts(config, actor, critic, target)?;
        learner.actor_opt = state.actor_adam;
        learner.critic_opt = state.critic_adam;
        learner.temperature.optimizer = state.alpha_adam;
        learner.temperature.log_alpha = state.log_alpha;
        learner.discount = discount;
        learner.updates = state.updates;
        Ok(learner)
    }

    /// One gradient step on `batch`, drawing the policy noise from `rng`.
    ///
    /// # Panics
    /// If `batch.rows` differs from the configured batch size (buffers are sized for it).
    pub fn update(&mut self, batch: &Batch, rng: &mut Rng) -> UpdateStats {
        let n = batch.rows * self.act_dim;
        rng.fill_normal(&mut self.scratch.noise_pi[..n]);
        rng.fill_normal(&mut self.scratch.noise_next[..n]);
        self.update_with_current_noise(batch)
    }

    /// One gradient step with caller-supplied policy noise at s (`noise_pi`) and at s′
    /// (`noise_next`), each `rows × act_dim` — the reproducible core of [`Learner::update`].
    pub fn update_with_noise(
        &mut self,
        batch: &Batch,
        noise_pi: &[f32],
        noise_next: &[f32],
    ) -> UpdateStats {
        let n = batch.rows * self.act_dim;
        self.scratch.noise_pi[..n].copy_from_slice(&noise_pi[..n]);
        self.scratch.noise_next[..n].copy_from_slice(&noise_next[..n]);
        self.update_with_current_noise(batch)
    }

    fn update_with_current_noise(&mut self, batch: &Batch) -> UpdateStats {
        let rows = batch.rows;
        assert_eq!(
            rows, self.config.batch_size,
            "batch rows must equal the configured batch size"
        );
        let a = self.act_dim;
        let mut shards = std::mem::take(&mut self.scratch.shards);
        for shard in &mut shards {
            shard.take_noise(&self.scratch.noise_pi, &self.scratch.noise_next, a);
        }

        // 1. Policy at s, α-corrected target atoms at s′, critics at (s, a) — per shard.
        let alpha = self.temperature.alpha();
        {
            let nets = self.nets();
            for_each_shard(&mut shards, |sh| sh.forward(&nets, batch, alpha));
        }
        let entropy = -shards.iter().map(|sh| sh.log_prob_sum).sum::<f64>() / rows as f64;

        // 2–3. Temperature, then the discount from the same J(α).
        let alpha_loss = self.temperature.update(entropy);
        let discount = self.discount.observe(alpha_loss);

        // 4–5. Bellman targets with the new γ_H, critic gradients, one Adam step.
        {
            let nets = self.nets();
            for_each_shard(&mut shards, |sh| {
                sh.critic_gradients(&nets, batch, discount.gamma, rows)
            });
        }
        let critic_loss: f64 = shards.iter().map(|sh| sh.critic_loss).sum();
        reduce_and_step(
            &mut self.critic_opt,
            self.critic.params_mut(),
            &mut self.scratch.critic_grads,
            &shards,
            |sh| &sh.critic_grads,
            shards.len(),
        );

        // 6. Actor gradients through the updated critics, one Adam step.
        {
            let nets = self.nets();
            for_each_shard(&mut shards, |sh| {
                sh.actor_gradients(&nets, batch, alpha, rows)
            });
        }
        let mean_q = shards.iter().map(|sh| sh.q_sum).sum::<f64>()
            / (rows * self.config.critics * self.config.atoms) as f64;
        let actor_loss = alpha as f64 * -entropy - mean_q;
        // 7. The actor's step and the targets' Polyak average touch disjoint memory: on two
        // threads they run side by side.
        let parts = shards.len();
        let mut actor_step = || {
            reduce_and_step(
                &mut self.actor_opt,
                self.actor.net_mut().params_mut(),
                &mut self.scratch.actor_grads,
                &shards,
                |sh| &sh.actor_grads,
                1,
            )
        };
        let tau = self.config.tau;
        let mut targets =
            || polyak_update(self.critic_target.params_mut(), self.critic.params(), tau);
        if parts > 1 {
            rayon::join(actor_step, targets);
        } else {
            actor_step();
            targets();
        }
        self.updates += 1;
        self.scratch.shards = shards;

        UpdateStats {
            critic_loss,
            actor_loss,
            alpha_loss,
            alpha: alpha as f64,
            entropy,
            discount,
        }
    }

    /// The gradients of the last update (critic loss w.r.t. critics, actor loss w.r.t. actor),
    /// for tests against reference implementations.
    pub fn last_gradients(&self) -> (&[f32], &[f32]) {
        (&self.scratch.critic_grads, &self.scratch.actor_grads)
    }

    /// The last update's sampled policy actions and log-probabilities at s and s′, and the
    /// Bellman target atoms, gathered from all shards (for tests).
    pub fn last_samples(&self) -> LastSamples {
        let mut out = LastSamples::default();
        for sh in &self.scratch.shards {
            let r = sh.rows;
            out.actions
                .extend_from_slice(&sh.pi.actions[..r * self.act_dim]);
            out.log_prob.extend_from_slice(&sh.pi.log_prob[..r]);
            out.next_log_prob.extend_from_slice(&sh.next.log_prob[..r]);
            out.target.extend_from_slice(&sh.target);
        }
        out
    }

    /// The input statistics, when this learner normalizes.
    pub fn normalizer(&self) -> Option<&ObsNormalizer> {
        self.normalizer.as_ref()
    }

    /// The input statistics, to update them.
    pub fn normalizer_mut(&mut self) -> Option<&mut ObsNormalizer> {
        self.normalizer.as_mut()
    }

    /// Sets (or, with `None`, removes) the input statistics.
    ///
    /// # Errors
    /// [`LearnerError::NormalizerSize`] when they are for another input size.
    pub fn set_normalizer(
        &mut self,
        normalizer: Option<ObsNormalizer>,
    ) -> Result<(), LearnerError> {
        if let Some(n) = &normalizer {
            if n.input_dim() != self.obs_dim {
                return Err(LearnerError::NormalizerSize {
                    normalizer: n.input_dim(),
                    networks: self.obs_dim,
                });
            }
        }
        self.normalizer = normalizer;
        Ok(())
    }

    /// Rescales a sampled minibatch's observations with the input statistics (a no-op for a
    /// learner without them); call it between sampling and [`Learner::update`].
    pub fn normalize_batch(&self, batch: &mut Batch) {
        if let Some(n) = &self.normalizer {
            n.normalize_batch(batch);
        }
    }

    /// One action for one raw input (observation, then goal): stochastic (exploration) or
    /// `tanh(μ)` (evaluation); the input is normalized first when the learner normalizes.
    pub fn act(&mut self, obs: &[f32], deterministic: bool, rng: &mut Rng, action: &mut [f32]) {
        let obs = match &self.normalizer {
            Some(n) => {
                self.scratch.input.copy_from_slice(obs);
                n.normalize(&mut self.scratch.input);
                &self.scratch.input[..]
            }
            None => obs,
        };
        let pass = &mut self.scratch.single;
        if deterministic {
            self.actor.act_deterministic(pass, obs, action);
        } else {
            rng.fill_normal(&mut pass.noise);
            self.actor.sample(pass, obs, 1);
            action.copy_from_slice(&pass.actions[..self.act_dim]);
        }
    }
}

/// Everything a learner has learned, in flat buffers (layout: [`crate::nn::ensemble`]).
#[derive(Clone, Debug, PartialEq)]
pub struct LearnerState {
    /// Actor parameters.
    pub actor: Vec<f32>,
    /// Critic parameters.
    pub critic: Vec<f32>,
    /// Target critic parameters.
    pub critic_target: Vec<f32>,
    /// Actor optimiser.
    pub actor_adam: Adam,
    /// Critic optimiser.
    pub critic_adam: Adam,
    /// Temperature optimiser.
    pub alpha_adam: Adam,
    /// log α.
    pub log_alpha: f32,
    /// γ_H (or the fixed γ).
    pub gamma: f64,
    /// Discount velocity v.
    pub velocity: f64,
    /// Gradient steps taken.
    pub updates: u64,
}

/// Intermediate values of the last update.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LastSamples {
    /// a_π at s, `rows × A`.
    pub actions: Vec<f32>,
    /// log π(a_π|s).
    pub log_prob: Vec<f32>,
    /// log π(a′|s′).
    pub next_log_prob: Vec<f32>,
    /// Target atoms, `rows × kept`.
    pub target: Vec<f32>,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn batch(rows: usize, o: usize, a: usize, rng: &mut Rng) -> Batch {
        let mut b = Batch::zeros(rows, o, a);
        for v in b.obs.iter_mut().chain(&mut b.next_obs).chain(&mut b.reward) {
            *v = rng.normal() as f32;
        }
        for v in &mut b.action {
            *v = rng.uniform_range(-1.0, 1.0) as f32;
        }
        for (i, t) in b.terminated.iter_mut().enumerate() {
            *t = if i % 5 == 0 { 1.0 } else { 0.0 };
        }
        b
    }

    #[test]
    fn sharded_updates_agree_with_a_single_shard() {
        let config = LearnerConfig {
            actor_hidden: vec![32, 32],
            critic_hidden: vec![32, 32],
            batch_size: 64,
            ..LearnerConfig::default()
        };
        let mut rng = Rng::seed_from_u64(3);
        let one = Learner::new(config, 6, 2, &mut rng).unwrap();
        let mut four = one.clone().with_threads(4);
        let mut one = one;
        assert_eq!((one.threads(), four.threads()), (1, 4));
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        for step in 0..3 {
            let b = batch(64, 6, 2, &mut rng);
            let (mut r1, mut r4) = (Rng::seed_from_u64(step), Rng::seed_from_u64(step));
            let s1 = one.update(&b, &mut r1);
            let s4 = pool.install(|| four.update(&b, &mut r4));
            for (x, y) in [
                (s1.critic_loss, s4.critic_loss),
                (s1.actor_loss, s4.actor_loss),
                (s1.alpha_loss, s4.alpha_loss),
                (s1.discount.gamma, s4.discount.gamma),
            ] {
                assert!((x - y).abs() <= 1e-5 * (1.0 + x.abs()), "{x} vs {y}");
            }
        }
        let (p1, p4) = (one.export_state(), four.export_state());
        let max_abs_diff = |a: &[f32], b: &[f32]| {
            a.iter()
                .zip(b)
                .map(|(x, y)| (x - y).abs())
                .fold(0.0f32, f32::max)
        };
        for (what, a, b) in [
            ("critic", &p1.critic, &p4.critic),
            ("actor", &p1.actor, &p4.actor),
        ] {
            let d = max_abs_diff(a, b);
            assert!(d < 1e-5, "{what} parameters differ by {d}");
        }
    }
}
