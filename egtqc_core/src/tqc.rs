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
//! All buffers are allocated when the learner is built; an update allocates nothing.

use thiserror::Error;

use crate::actor::{Actor, ActorPass};
use crate::config::{ConfigError, LearnerConfig};
use crate::critic::{critic_shape, evaluate, truncated_target};
use crate::discount::{Discount, DiscountTrace};
use crate::nn::adam::polyak_update;
use crate::nn::{Adam, AdamConfig, Ensemble, Workspace};
use crate::quantile::quantile_huber_loss;
use crate::rng::Rng;
use crate::temperature::Temperature;

/// Errors building a learner.
#[derive(Debug, Error)]
pub enum LearnerError {
    /// The configuration is inconsistent.
    #[error("invalid learner configuration: {0}")]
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
    /// NaN or infinity in restored parameters.
    #[error("restored parameters contain NaN or infinity")]
    NonFinite,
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
    pi: ActorPass,
    next: ActorPass,
    single: ActorPass,
    critic_ws: Workspace<f32>,
    target_ws: Workspace<f32>,
    actor_grads: Vec<f32>,
    critic_grads: Vec<f32>,
    loss_grad: Vec<f32>,
    target: Vec<f32>,
    sort_buf: Vec<f32>,
    grad_actions: Vec<f32>,
    grad_log_prob: Vec<f32>,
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
    scratch: Scratch,
}

impl Learner {
    /// A freshly initialised learner (targets start as copies of the critics).
    ///
    /// # Errors
    /// Invalid configuration or zero dimensions.
    pub fn new(config: LearnerConfig, obs_dim: usize, act_dim: usize, rng: &mut Rng) -> Result<Self, LearnerError> {
        config.validate()?;
        if obs_dim == 0 || act_dim == 0 {
            return Err(LearnerError::Dimensions { obs_dim, act_dim });
        }
        let actor = Actor::new(obs_dim, act_dim, &config.actor_hidden, rng);
        let shape = critic_shape(obs_dim, act_dim, &config.critic_hidden, config.critics, config.atoms);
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
        config.validate()?;
        let (obs_dim, act_dim) = (actor.obs_dim(), actor.act_dim());
        let shape = critic_shape(obs_dim, act_dim, &config.critic_hidden, config.critics, config.atoms);
        assert_eq!(critic.shape(), &shape, "critic shape does not match the configuration");
        assert_eq!(critic_target.shape(), &shape, "target shape does not match the configuration");
        assert_eq!(
            actor.net().shape(),
            &Actor::shape(obs_dim, act_dim, &config.actor_hidden),
            "actor shape does not match the configuration"
        );
        let b = config.batch_size;
        let scratch = Scratch {
            pi: actor.pass(b),
            next: actor.pass(b),
            single: actor.pass(1),
            critic_ws: Workspace::new(&shape, b),
            target_ws: Workspace::new(&shape, b),
            actor_grads: vec![0.0; actor.net().params().len()],
            critic_grads: vec![0.0; critic.params().len()],
            loss_grad: vec![0.0; b * config.critics * config.atoms],
            target: vec![0.0; b * config.kept_atoms()],
            sort_buf: Vec::with_capacity(config.critics * config.atoms),
            grad_actions: vec![0.0; b * act_dim],
            grad_log_prob: vec![0.0; b],
        };
        let target_entropy = config.target_entropy.unwrap_or(-(act_dim as f32));
        Ok(Self {
            actor_opt: Adam::new(AdamConfig::with_lr(config.actor_lr), actor.net().params().len()),
            critic_opt: Adam::new(AdamConfig::with_lr(config.critic_lr), critic.params().len()),
            temperature: Temperature::new(config.initial_alpha, target_entropy, AdamConfig::with_lr(config.alpha_lr)),
            discount: Discount::new(config.discount).map_err(ConfigError::from)?,
            updates: 0,
            obs_dim,
            act_dim,
            actor,
            critic,
            critic_target,
            config,
            scratch,
        })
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
    pub fn from_state(config: LearnerConfig, obs_dim: usize, act_dim: usize, state: LearnerState) -> Result<Self, LearnerError> {
        config.validate()?;
        if obs_dim == 0 || act_dim == 0 {
            return Err(LearnerError::Dimensions { obs_dim, act_dim });
        }
        let actor_shape = Actor::shape(obs_dim, act_dim, &config.actor_hidden);
        let shape = critic_shape(obs_dim, act_dim, &config.critic_hidden, config.critics, config.atoms);
        let checks = [
            ("actor", state.actor.len(), actor_shape.param_count()),
            ("critic", state.critic.len(), shape.param_count()),
            ("critic_target", state.critic_target.len(), shape.param_count()),
            ("actor Adam", state.actor_adam.m.len(), actor_shape.param_count()),
            ("critic Adam", state.critic_adam.m.len(), shape.param_count()),
            ("alpha Adam", state.alpha_adam.m.len(), 1),
        ];
        for (what, got, expected) in checks {
            if got != expected {
                return Err(LearnerError::StateSize { what, got, expected });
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
        let discount = Discount::restore(config.discount, state.gamma, state.velocity).map_err(ConfigError::from)?;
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
    pub fn update(&mut self, batch: &Batch, rng: &mut Rng) -> UpdateStats {
        let n = batch.rows * self.act_dim;
        rng.fill_normal(&mut self.scratch.pi.noise[..n]);
        rng.fill_normal(&mut self.scratch.next.noise[..n]);
        self.update_with_current_noise(batch)
    }

    /// One gradient step with caller-supplied policy noise at s (`noise_pi`) and at s′
    /// (`noise_next`), each `rows × act_dim` — the reproducible core of [`Learner::update`].
    pub fn update_with_noise(&mut self, batch: &Batch, noise_pi: &[f32], noise_next: &[f32]) -> UpdateStats {
        let n = batch.rows * self.act_dim;
        self.scratch.pi.noise[..n].copy_from_slice(&noise_pi[..n]);
        self.scratch.next.noise[..n].copy_from_slice(&noise_next[..n]);
        self.update_with_current_noise(batch)
    }

    fn update_with_current_noise(&mut self, batch: &Batch) -> UpdateStats {
        let rows = batch.rows;
        assert!(rows > 0 && rows <= self.config.batch_size, "batch of {rows} rows");
        let (o, a) = (self.obs_dim, self.act_dim);
        let s = &mut self.scratch;

        // 1. Policy at s.
        self.actor.sample(&mut s.pi, &batch.obs, rows);
        let log_prob = &s.pi.log_prob[..rows];
        let entropy = -log_prob.iter().map(|&x| x as f64).sum::<f64>() / rows as f64;

        // 2–3. Temperature, then the discount from the same J(α).
        let alpha = self.temperature.alpha();
        let alpha_loss = self.temperature.update(log_prob);
        let discount = self.discount.observe(alpha_loss);

        // 4. Truncated target at s′.
        self.actor.sample(&mut s.next, &batch.next_obs, rows);
        evaluate(&self.critic_target, &mut s.target_ws, &batch.next_obs, &s.next.actions, rows, o);
        let kept = self.config.kept_atoms();
        truncated_target(
            s.target_ws.output(),
            &s.next.log_prob[..rows],
            &batch.reward[..rows],
            &batch.terminated[..rows],
            discount.gamma,
            alpha,
            kept,
            &mut s.sort_buf,
            &mut s.target[..rows * kept],
        );

        // 5. Critic step.
        evaluate(&self.critic, &mut s.critic_ws, &batch.obs, &batch.action, rows, o);
        let width = self.config.critics * self.config.atoms;
        let loss_grad = &mut s.loss_grad[..rows * width];
        let critic_loss =
            quantile_huber_loss(s.critic_ws.output(), &s.target[..rows * kept], rows, self.config.atoms, loss_grad);
        s.critic_ws.output_grad_mut().copy_from_slice(loss_grad);
        self.critic.backward(&mut s.critic_ws, Some(&mut s.critic_grads), false);
        self.critic_opt.update(self.critic.params_mut(), &s.critic_grads);

        // 6. Actor step through the updated critics.
        evaluate(&self.critic, &mut s.critic_ws, &batch.obs, &s.pi.actions, rows, o);
        let atoms_per_row = width;
        let mut q_sum = 0.0f64;
        for v in s.critic_ws.output() {
            q_sum += *v as f64;
        }
        let mean_q = q_sum / (rows * atoms_per_row) as f64;
        let mean_log_prob = -entropy;
        let actor_loss = alpha as f64 * mean_log_prob - mean_q;
        let dq = -1.0 / (rows * atoms_per_row) as f32;
        s.critic_ws.output_grad_mut().iter_mut().for_each(|g| *g = dq);
        self.critic.backward(&mut s.critic_ws, None, true);
        let input_dim = o + a;
        for (r, ga) in s.grad_actions[..rows * a].chunks_exact_mut(a).enumerate() {
            ga.copy_from_slice(&s.critic_ws.input_grad()[r * input_dim + o..(r + 1) * input_dim]);
        }
        s.grad_log_prob[..rows].iter_mut().for_each(|g| *g = alpha / rows as f32);
        self.actor.backward(&mut s.pi, &s.grad_actions, &s.grad_log_prob, &mut s.actor_grads);
        self.actor_opt.update(self.actor.net_mut().params_mut(), &s.actor_grads);

        // 7. Targets.
        polyak_update(self.critic_target.params_mut(), self.critic.params(), self.config.tau);
        self.updates += 1;

        UpdateStats {
            critic_loss: critic_loss as f64,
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
    /// target atoms.
    pub fn last_samples(&self) -> LastSamples<'_> {
        let rows = self.scratch.pi.log_prob.len();
        LastSamples {
            actions: &self.scratch.pi.actions,
            log_prob: &self.scratch.pi.log_prob[..rows],
            next_log_prob: &self.scratch.next.log_prob,
            target: &self.scratch.target,
        }
    }

    /// One action for one observation: stochastic (exploration) or `tanh(μ)` (evaluation).
    pub fn act(&mut self, obs: &[f32], deterministic: bool, rng: &mut Rng, action: &mut [f32]) {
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

/// Views of the intermediate values of the last update.
#[derive(Debug)]
pub struct LastSamples<'a> {
    /// a_π at s, `rows × A`.
    pub actions: &'a [f32],
    /// log π(a_π|s).
    pub log_prob: &'a [f32],
    /// log π(a′|s′).
    pub next_log_prob: &'a [f32],
    /// Target atoms, `rows × kept`.
    pub target: &'a [f32],
}
