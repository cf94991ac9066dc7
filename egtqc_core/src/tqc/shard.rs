//! One shard of a minibatch: the rows a single thread carries through an update.
//!
//! An update is data-parallel over rows: every shard runs the forward and backward passes
//! of its rows with its own buffers, and the learner sums their gradients before each optimiser
//! step. Only three synchronisation points are needed per update (after the forward passes,
//! after the critic gradients, after the actor gradients), instead of one per matrix product.

use crate::actor::{Actor, ActorPass};
use crate::critic::{apply_bellman, evaluate, sorted_truncated_atoms};
use crate::nn::{Ensemble, Workspace};
use crate::quantile::quantile_huber_loss;
use crate::tqc::Batch;

/// The networks an update reads, shared by all shards.
pub(super) struct Nets<'a> {
    pub actor: &'a Actor,
    pub critic: &'a Ensemble<f32>,
    pub critic_target: &'a Ensemble<f32>,
    pub atoms: usize,
    pub kept: usize,
}

/// Buffers and partial results of one shard.
#[derive(Clone, Debug)]
pub(super) struct Shard {
    /// First batch row of this shard.
    pub start: usize,
    /// Rows in this shard.
    pub rows: usize,
    pub pi: ActorPass,
    pub next: ActorPass,
    critic_ws: Workspace<f32>,
    target_ws: Workspace<f32>,
    /// Target atoms: α-corrected sorted atoms after `forward`, Bellman targets after
    /// `critic_gradients`.
    pub target: Vec<f32>,
    sort_buf: Vec<f32>,
    loss_grad: Vec<f32>,
    grad_actions: Vec<f32>,
    grad_log_prob: Vec<f32>,
    pub critic_grads: Vec<f32>,
    pub actor_grads: Vec<f32>,
    /// Σ log π(a_π|s) over the shard's rows.
    pub log_prob_sum: f64,
    /// This shard's share of the mean critic loss.
    pub critic_loss: f64,
    /// Σ of all critic atoms at (s, a_π) over the shard's rows.
    pub q_sum: f64,
}

fn rows_of(v: &[f32], start: usize, rows: usize, width: usize) -> &[f32] {
    &v[start * width..(start + rows) * width]
}

impl Shard {
    /// Buffers for `rows` rows starting at `start`.
    pub fn new(nets: &Nets<'_>, start: usize, rows: usize) -> Self {
        let shape = nets.critic.shape();
        let a = nets.actor.act_dim();
        Self {
            start,
            rows,
            pi: nets.actor.pass(rows),
            next: nets.actor.pass(rows),
            critic_ws: Workspace::new(shape, rows),
            target_ws: Workspace::new(shape, rows),
            target: vec![0.0; rows * nets.kept],
            sort_buf: Vec::with_capacity(shape.members() * shape.output()),
            loss_grad: vec![0.0; rows * shape.members() * shape.output()],
            grad_actions: vec![0.0; rows * a],
            grad_log_prob: vec![0.0; rows],
            critic_grads: vec![0.0; nets.critic.params().len()],
            actor_grads: vec![0.0; nets.actor.net().params().len()],
            log_prob_sum: 0.0,
            critic_loss: 0.0,
            q_sum: 0.0,
        }
    }

    /// Copies this shard's rows of the full-batch policy noise.
    pub fn take_noise(&mut self, noise_pi: &[f32], noise_next: &[f32], act_dim: usize) {
        let n = self.rows * act_dim;
        self.pi.noise[..n].copy_from_slice(rows_of(noise_pi, self.start, self.rows, act_dim));
        self.next.noise[..n].copy_from_slice(rows_of(noise_next, self.start, self.rows, act_dim));
    }

    /// Phase 1: the policy at s, the α-corrected truncated target atoms at s′, and the critics
    /// at (s, a). `alpha` is the temperature before this step's update.
    pub fn forward(&mut self, nets: &Nets<'_>, batch: &Batch, alpha: f32) {
        let (o, a, r) = (nets.actor.obs_dim(), nets.actor.act_dim(), self.rows);
        let obs = rows_of(&batch.obs, self.start, r, o);
        let next_obs = rows_of(&batch.next_obs, self.start, r, o);
        nets.actor.sample(&mut self.pi, obs, r);
        self.log_prob_sum = self.pi.log_prob[..r].iter().map(|&x| x as f64).sum();
        nets.actor.sample(&mut self.next, next_obs, r);
        evaluate(
            nets.critic_target,
            &mut self.target_ws,
            next_obs,
            &self.next.actions,
            r,
            o,
        );
        sorted_truncated_atoms(
            self.target_ws.output(),
            &self.next.log_prob[..r],
            alpha,
            nets.kept,
            &mut self.sort_buf,
            &mut self.target[..r * nets.kept],
        );
        evaluate(
            nets.critic,
            &mut self.critic_ws,
            obs,
            rows_of(&batch.action, self.start, r, a),
            r,
            o,
        );
    }

    /// Phase 2: Bellman targets with this step's γ, the quantile Huber loss (this shard's share
    /// of the batch mean) and its gradients w.r.t. the critic parameters.
    pub fn critic_gradients(
        &mut self,
        nets: &Nets<'_>,
        batch: &Batch,
        gamma: f64,
        total_rows: usize,
    ) {
        let r = self.rows;
        let kept = nets.kept;
        apply_bellman(
            &mut self.target[..r * kept],
            &batch.reward[self.start..self.start + r],
            &batch.terminated[self.start..self.start + r],
            gamma,
        );
        let width = nets.critic.shape().members() * nets.atoms;
        let grad = &mut self.loss_grad[..r * width];
        let loss = quantile_huber_loss(
            self.critic_ws.output(),
            &self.target[..r * kept],
            r,
            nets.atoms,
            grad,
        );
        // The shard's loss is a mean over its own rows; weight it into the batch mean.
        let share = r as f32 / total_rows as f32;
        self.critic_loss = loss as f64 * r as f64 / total_rows as f64;
        for (dst, &g) in self.critic_ws.output_grad_mut().iter_mut().zip(grad.iter()) {
            *dst = g * share;
        }
        nets.critic
            .backward(&mut self.critic_ws, Some(&mut self.critic_grads), false);
    }

    /// Phase 3: the actor loss α·log π − mean Z(s, a_π) through the (updated) critics, and its
    /// gradients w.r.t. the actor parameters.
    pub fn actor_gradients(
        &mut self,
        nets: &Nets<'_>,
        batch: &Batch,
        alpha: f32,
        total_rows: usize,
    ) {
        let (o, a, r) = (nets.actor.obs_dim(), nets.actor.act_dim(), self.rows);
        let obs = rows_of(&batch.obs, self.start, r, o);
        evaluate(
            nets.critic,
            &mut self.critic_ws,
            obs,
            &self.pi.actions,
            r,
            o,
        );
        self.q_sum = self.critic_ws.output().iter().map(|&x| x as f64).sum();
        let width = nets.critic.shape().members() * nets.atoms;
        let dq = -1.0 / (total_rows * width) as f32;
        self.critic_ws
            .output_grad_mut()
            .iter_mut()
            .for_each(|g| *g = dq);
        nets.critic.backward(&mut self.critic_ws, None, true);
        let input = o + a;
        for (row, ga) in self.grad_actions[..r * a].chunks_exact_mut(a).enumerate() {
            ga.copy_from_slice(&self.critic_ws.input_grad()[row * input + o..(row + 1) * input]);
        }
        self.grad_log_prob[..r]
            .iter_mut()
            .for_each(|g| *g = alpha / total_rows as f32);
        nets.actor.backward(
            &mut self.pi,
            &self.grad_actions,
            &self.grad_log_prob,
            &mut self.actor_grads,
        );
    }
}
