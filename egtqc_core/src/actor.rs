//! The tanh-squashed Gaussian policy.
//!
//! The network's last layer has `2·dim A` outputs: the means, then the raw log standard
//! deviations (clamped to [−20, 2]). An action is `a = tanh(μ + σ·ε)` with `ε ~ N(0, I)`
//! drawn by the caller, so the same noise can be replayed in tests. The log-density uses the
//! exact `log(1 − tanh²u) = 2·(log 2 − u − softplus(−2u))` rather than the common `+1e-6`
//! approximation, which biases the entropy of nearly saturated actions.

use num_traits::Float;

use crate::nn::{Ensemble, EnsembleShape, Workspace};
use crate::rng::Rng;

/// Lower clamp of the log standard deviation.
pub const LOG_STD_MIN: f64 = -20.0;
/// Upper clamp of the log standard deviation.
pub const LOG_STD_MAX: f64 = 2.0;

fn c<T: Float>(x: f64) -> T {
    T::from(x).expect("constant fits")
}

fn softplus<T: Float>(x: T) -> T {
    x.max(T::zero()) + (-x.abs()).exp().ln_1p()
}

/// Samples squashed actions from head outputs.
///
/// `heads` is `rows × 2A` (means then raw log-stds), `noise` is `rows × A`; writes `actions`
/// (`rows × A`) and `log_prob` (`rows`).
pub fn squashed_sample<T: Float>(
    heads: &[T],
    noise: &[T],
    act_dim: usize,
    actions: &mut [T],
    log_prob: &mut [T],
) {
    let half_log_2pi: T = c(0.5 * (2.0 * std::f64::consts::PI).ln());
    let ln2: T = c(std::f64::consts::LN_2);
    let two: T = c(2.0);
    let half: T = c(0.5);
    for (((h, e), a), lp) in heads
        .chunks_exact(2 * act_dim)
        .zip(noise.chunks_exact(act_dim))
        .zip(actions.chunks_exact_mut(act_dim))
        .zip(log_prob.iter_mut())
    {
        let mut sum = T::zero();
        for i in 0..act_dim {
            let ls = h[act_dim + i].max(c(LOG_STD_MIN)).min(c(LOG_STD_MAX));
            let u = h[i] + ls.exp() * e[i];
            a[i] = u.tanh();
            let log_jacobian = two * (ln2 - u - softplus(-two * u));
            sum = sum - half * e[i] * e[i] - ls - half_log_2pi - log_jacobian;
        }
        *lp = sum;
    }
}

/// Back-propagates d(loss)/d(action) and d(loss)/d(log π) of [`squashed_sample`] to the heads.
///
/// Uses ∂log π/∂u = 2·tanh u, ∂log π/∂log σ = −1 at fixed ε, and zero gradient for clamped
/// log-stds (as `torch.clamp`).
pub fn squashed_sample_backward<T: Float>(
    heads: &[T],
    noise: &[T],
    actions: &[T],
    grad_actions: &[T],
    grad_log_prob: &[T],
    act_dim: usize,
    grad_heads: &mut [T],
) {
    let two: T = c(2.0);
    for (((((h, e), a), ga), &glp), gh) in heads
        .chunks_exact(2 * act_dim)
        .zip(noise.chunks_exact(act_dim))
        .zip(actions.chunks_exact(act_dim))
        .zip(grad_actions.chunks_exact(act_dim))
        .zip(grad_log_prob)
        .zip(grad_heads.chunks_exact_mut(2 * act_dim))
    {
        for i in 0..act_dim {
            let raw = h[act_dim + i];
            let std = raw.max(c(LOG_STD_MIN)).min(c(LOG_STD_MAX)).exp();
            let g_u = ga[i] * (T::one() - a[i] * a[i]) + glp * two * a[i];
            gh[i] = g_u;
            let inside = raw >= c(LOG_STD_MIN) && raw <= c(LOG_STD_MAX);
            gh[act_dim + i] = if inside {
                g_u * std * e[i] - glp
            } else {
                T::zero()
            };
        }
    }
}

/// Buffers of one actor pass over a batch.
#[derive(Clone, Debug)]
pub struct ActorPass {
    net: Workspace<f32>,
    /// The noise ε used (`rows × A`).
    pub noise: Vec<f32>,
    /// Squashed actions in [−1, 1] (`rows × A`).
    pub actions: Vec<f32>,
    /// log π(a|s) (`rows`).
    pub log_prob: Vec<f32>,
    head_grad: Vec<f32>,
}

/// The policy network.
#[derive(Clone, Debug)]
pub struct Actor {
    net: Ensemble<f32>,
    act_dim: usize,
}

impl Actor {
    /// A freshly initialised actor with the given hidden sizes.
    pub fn new(obs_dim: usize, act_dim: usize, hidden: &[usize], rng: &mut Rng) -> Self {
        Self {
            net: Ensemble::init(Self::shape(obs_dim, act_dim, hidden), rng),
            act_dim,
        }
    }

    /// An actor around an existing network (whose output must be `2·act_dim`).
    pub fn from_net(net: Ensemble<f32>, act_dim: usize) -> Self {
        assert_eq!(
            net.shape().output(),
            2 * act_dim,
            "actor output must be 2·act_dim"
        );
        assert_eq!(net.shape().members(), 1, "an actor is a single network");
        Self { net, act_dim }
    }

    /// The network shape for these dimensions: one member, `2·A` outputs.
    pub fn shape(obs_dim: usize, act_dim: usize, hidden: &[usize]) -> EnsembleShape {
        let mut sizes = vec![obs_dim];
        sizes.extend_from_slice(hidden);
        sizes.push(2 * act_dim);
        EnsembleShape::new(1, sizes)
    }

    /// Action dimension.
    pub fn act_dim(&self) -> usize {
        self.act_dim
    }

    /// Observation dimension.
    pub fn obs_dim(&self) -> usize {
        self.net.shape().input()
    }

    /// The network (parameters in PyTorch layout).
    pub fn net(&self) -> &Ensemble<f32> {
        &self.net
    }

    /// Mutable network parameters.
    pub fn net_mut(&mut self) -> &mut Ensemble<f32> {
        &mut self.net
    }

    /// Buffers for passes of up to `capacity` rows.
    pub fn pass(&self, capacity: usize) -> ActorPass {
        let a = self.act_dim;
        ActorPass {
            net: Workspace::new(self.net.shape(), capacity),
            noise: vec![0.0; capacity * a],
            actions: vec![0.0; capacity * a],
            log_prob: vec![0.0; capacity],
            head_grad: vec![0.0; capacity * 2 * a],
        }
    }

    /// Samples actions for `rows` observations with the noise already in `pass.noise`.
    pub fn sample(&self, pass: &mut ActorPass, obs: &[f32], rows: usize) {
        let o = self.obs_dim();
        pass.net.input_mut()[..rows * o].copy_from_slice(&obs[..rows * o]);
        self.net.forward(&mut pass.net, rows);
        let a = self.act_dim;
        squashed_sample(
            pass.net.output(),
            &pass.noise[..rows * a],
            a,
            &mut pass.actions[..rows * a],
            &mut pass.log_prob[..rows],
        );
    }

    /// The deterministic action `tanh(μ(s))` of one observation, into `action`.
    pub fn act_deterministic(&self, pass: &mut ActorPass, obs: &[f32], action: &mut [f32]) {
        let o = self.obs_dim();
        pass.net.input_mut()[..o].copy_from_slice(&obs[..o]);
        self.net.forward(&mut pass.net, 1);
        for (a, &mu) in action.iter_mut().zip(&pass.net.output()[..self.act_dim]) {
            *a = mu.tanh();
        }
    }

    /// Gradients of a loss w.r.t. the actor parameters, given its gradients w.r.t. the sampled
    /// actions and log-probabilities of the last `sample` on `pass`.
    pub fn backward(
        &self,
        pass: &mut ActorPass,
        grad_actions: &[f32],
        grad_log_prob: &[f32],
        grads: &mut [f32],
    ) {
        let rows = pass.net.rows();
        let a = self.act_dim;
        squashed_sample_backward(
            pass.net.output(),
            &pass.noise[..rows * a],
            &pass.actions[..rows * a],
            &grad_actions[..rows * a],
            &grad_log_prob[..rows],
            a,
            &mut pass.head_grad[..rows * 2 * a],
        );
        pass.net
            .output_grad_mut()
            .copy_from_slice(&pass.head_grad[..rows * 2 * a]);
        self.net.backward(&mut pass.net, Some(grads), false);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// L = Σ wa·a + Σ wl·log π as a function of the heads, in f64.
    fn objective(heads: &[f64], noise: &[f64], a_dim: usize, wa: &[f64], wl: &[f64]) -> f64 {
        let rows = wl.len();
        let mut a = vec![0.0; rows * a_dim];
        let mut lp = vec![0.0; rows];
        squashed_sample(heads, noise, a_dim, &mut a, &mut lp);
        a.iter().zip(wa).map(|(x, w)| x * w).sum::<f64>()
            + lp.iter().zip(wl).map(|(x, w)| x * w).sum::<f64>()
    }

    #[test]
    fn log_prob_matches_change_of_variables_density() {
        // One dimension: log π(a) = log N(u; μ, σ) − log(1 − tanh²u), checked against the
        // naive formula where it is still accurate.
        let heads = [0.3f64, -0.7];
        let noise = [0.9f64];
        let mut a = [0.0];
        let mut lp = [0.0];
        squashed_sample(&heads, &noise, 1, &mut a, &mut lp);
        let sigma = (-0.7f64).exp();
        let u = 0.3 + sigma * 0.9;
        let gauss = -0.5 * 0.81 - sigma.ln() - 0.5 * (2.0 * std::f64::consts::PI).ln();
        let naive = gauss - (1.0 - u.tanh().powi(2)).ln();
        assert!((lp[0] - naive).abs() < 1e-12);
        assert!((a[0] - u.tanh()).abs() < 1e-15);
    }

    #[test]
    fn log_prob_stays_finite_when_tanh_saturates() {
        let heads = [30.0f32, 2.0];
        let noise = [1.0f32];
        let mut a = [0.0];
        let mut lp = [0.0];
        squashed_sample(&heads, &noise, 1, &mut a, &mut lp);
        assert_eq!(a[0], 1.0);
        assert!(lp[0].is_finite() && lp[0] > 50.0, "log π = {}", lp[0]);
    }

    #[test]
    fn sample_gradients_match_central_differences() {
        let mut rng = Rng::seed_from_u64(5);
        let (rows, a_dim) = (6, 3);
        let mut heads: Vec<f64> = (0..rows * 2 * a_dim).map(|_| rng.normal()).collect();
        heads[a_dim] = 2.5; // clamped from above: no gradient
        heads[2 * a_dim + a_dim + 1] = -21.0; // clamped from below
        let noise: Vec<f64> = (0..rows * a_dim).map(|_| rng.normal()).collect();
        let wa: Vec<f64> = (0..rows * a_dim).map(|_| rng.normal()).collect();
        let wl: Vec<f64> = (0..rows).map(|_| rng.normal()).collect();
        let mut a = vec![0.0; rows * a_dim];
        let mut lp = vec![0.0; rows];
        squashed_sample(&heads, &noise, a_dim, &mut a, &mut lp);
        let mut g = vec![0.0; heads.len()];
        squashed_sample_backward(&heads, &noise, &a, &wa, &wl, a_dim, &mut g);
        assert_eq!(g[a_dim], 0.0);
        assert_eq!(g[2 * a_dim + a_dim + 1], 0.0);
        let h = 1e-6;
        for i in 0..heads.len() {
            let mut hp = heads.clone();
            hp[i] += h;
            let up = objective(&hp, &noise, a_dim, &wa, &wl);
            hp[i] -= 2.0 * h;
            let down = objective(&hp, &noise, a_dim, &wa, &wl);
            let fd = (up - down) / (2.0 * h);
            assert!(
                (fd - g[i]).abs() < 1e-6 * (1.0 + fd.abs()),
                "head {i}: fd {fd} vs {}",
                g[i]
            );
        }
    }
}
