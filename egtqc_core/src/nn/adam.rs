//! Adam with PyTorch's exact update order, and Polyak averaging for target networks.

use serde::{Deserialize, Serialize};

/// Adam hyper-parameters (PyTorch defaults apart from the learning rate).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdamConfig {
    /// Step size.
    pub lr: f32,
    /// First-moment decay.
    #[serde(default = "default_beta1")]
    pub beta1: f32,
    /// Second-moment decay.
    #[serde(default = "default_beta2")]
    pub beta2: f32,
    /// Denominator guard.
    #[serde(default = "default_eps")]
    pub eps: f32,
}

fn default_beta1() -> f32 {
    0.9
}
fn default_beta2() -> f32 {
    0.999
}
fn default_eps() -> f32 {
    1e-8
}

impl AdamConfig {
    /// β = (0.9, 0.999), ε = 1e-8 and the given learning rate.
    pub fn with_lr(lr: f32) -> Self {
        Self {
            lr,
            beta1: default_beta1(),
            beta2: default_beta2(),
            eps: default_eps(),
        }
    }
}

/// Adam state for one flat parameter buffer.
#[derive(Clone, Debug, PartialEq)]
pub struct Adam {
    /// Hyper-parameters.
    pub config: AdamConfig,
    /// Steps taken.
    pub step: u64,
    /// First moments (PyTorch `exp_avg`).
    pub m: Vec<f32>,
    /// Second moments (PyTorch `exp_avg_sq`).
    pub v: Vec<f32>,
}

impl Adam {
    /// Fresh state for `len` parameters.
    pub fn new(config: AdamConfig, len: usize) -> Self {
        Self {
            config,
            step: 0,
            m: vec![0.0; len],
            v: vec![0.0; len],
        }
    }

    /// One step: `p -= lr/(1-β1ᵗ) · m / (√v/√(1-β2ᵗ) + ε)`, as `torch.optim.Adam` computes it.
    pub fn update(&mut self, params: &mut [f32], grads: &[f32]) {
        assert_eq!(params.len(), self.m.len(), "Adam state has another size");
        assert_eq!(grads.len(), self.m.len(), "gradient has another size");
        let step = self.begin_step();
        step.apply(params, grads, &mut self.m, &mut self.v);
    }

    /// Counts one step and returns its scalars. The caller then applies it to every part of
    /// the parameters with [`AdamStep::apply`] (possibly chunk by chunk on several threads: the
    /// update is element-wise, so any split gives the same bits as [`Adam::update`]).
    pub fn begin_step(&mut self) -> AdamStep {
        self.step += 1;
        let AdamConfig {
            lr,
            beta1,
            beta2,
            eps,
        } = self.config;
        let t = self.step as i32;
        let bias1 = 1.0 - beta1.powi(t);
        AdamStep {
            beta1,
            beta2,
            eps,
            step_size: lr / bias1,
            bias2_sqrt: (1.0 - beta2.powi(t)).sqrt(),
        }
    }
}

/// The scalars of one Adam step, shared by every chunk of the parameters.
#[derive(Clone, Copy, Debug)]
pub struct AdamStep {
    beta1: f32,
    beta2: f32,
    eps: f32,
    step_size: f32,
    bias2_sqrt: f32,
}

impl AdamStep {
    /// Applies the step to matching chunks of parameters, gradients and both moments.
    pub fn apply(&self, params: &mut [f32], grads: &[f32], m: &mut [f32], v: &mut [f32]) {
        let Self {
            beta1,
            beta2,
            eps,
            step_size,
            bias2_sqrt,
        } = *self;
        for (((p, &g), m), v) in params.iter_mut().zip(grads).zip(m).zip(v) {
            *m = beta1 * *m + (1.0 - beta1) * g;
            *v = beta2 * *v + (1.0 - beta2) * g * g;
            let denom = v.sqrt() / bias2_sqrt + eps;
            *p -= step_size * *m / denom;
        }
    }
}

/// `target ← (1−τ)·target + τ·online`, element-wise.
pub fn polyak_update(target: &mut [f32], online: &[f32], tau: f32) {
    assert_eq!(
        target.len(),
        online.len(),
        "target and online networks differ in size"
    );
    for (t, &o) in target.iter_mut().zip(online) {
        *t = (1.0 - tau) * *t + tau * o;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_steps_match_hand_computed_torch_values() {
        // torch.optim.Adam([p], lr=0.1) with p = [1.0, -2.0] and grads [0.5, -3.0] then
        // [0.25, 1.0]: after step 1 p = [0.9, -1.9] (the first step moves by lr·sign(g));
        // after step 2 the values below follow from the same formula in f64.
        let mut adam = Adam::new(AdamConfig::with_lr(0.1), 2);
        let mut p = [1.0f32, -2.0];
        adam.update(&mut p, &[0.5, -3.0]);
        assert!((p[0] - 0.9).abs() < 1e-6 && (p[1] + 1.9).abs() < 1e-6);
        adam.update(&mut p, &[0.25, 1.0]);
        let expect = |g1: f64, g2: f64, p1: f64| {
            let m = 0.9 * (0.1 * g1) + 0.1 * g2;
            let v = 0.999 * (0.001 * g1 * g1) + 0.001 * g2 * g2;
            p1 - 0.1 / (1.0 - 0.81) * m / (v.sqrt() / (1.0f64 - 0.998001).sqrt() + 1e-8)
        };
        assert!((p[0] as f64 - expect(0.5, 0.25, 0.9)).abs() < 1e-6);
        assert!((p[1] as f64 - expect(-3.0, 1.0, -1.9)).abs() < 1e-6);
        assert_eq!(adam.step, 2);
    }

    #[test]
    fn polyak_moves_target_by_tau() {
        let mut t = [0.0f32, 1.0];
        polyak_update(&mut t, &[1.0, 1.0], 0.25);
        assert_eq!(t, [0.25, 1.0]);
    }
}
