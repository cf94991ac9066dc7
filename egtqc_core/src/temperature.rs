//! The learned entropy temperature α of SAC-style learners.

use crate::nn::{Adam, AdamConfig};

/// log α with its optimiser and the entropy target H_T.
#[derive(Clone, Debug, PartialEq)]
pub struct Temperature {
    /// log α (learned in log space so α stays positive).
    pub log_alpha: f32,
    /// Target entropy H_T (−dim A by default).
    pub target_entropy: f32,
    /// Adam state of log α.
    pub optimizer: Adam,
}

impl Temperature {
    /// α = `initial_alpha`, optimised with Adam.
    pub fn new(initial_alpha: f32, target_entropy: f32, adam: AdamConfig) -> Self {
        Self {
            log_alpha: initial_alpha.ln(),
            target_entropy,
            optimizer: Adam::new(adam, 1),
        }
    }

    /// α = exp(log α).
    pub fn alpha(&self) -> f32 {
        self.log_alpha.exp()
    }

    /// Computes J(α) = mean(log α · (−log π − H_T)) = log α · (entropy − H_T) from the batch's
    /// mean `entropy` = mean(−log π), takes one Adam step on log α, and returns J(α) evaluated
    /// before the step.
    pub fn update(&mut self, entropy: f64) -> f64 {
        let drive = entropy - self.target_entropy as f64;
        let j = self.log_alpha as f64 * drive;
        let mut p = [self.log_alpha];
        self.optimizer.update(&mut p, &[drive as f32]);
        self.log_alpha = p[0];
        j
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn alpha_falls_when_entropy_exceeds_the_target() {
        let mut t = Temperature::new(1.0, -2.0, AdamConfig::with_lr(0.01));
        // −log π = 3 > H_T = −2: dJ/dlog α = 5 > 0, so log α decreases.
        let j = t.update(3.0);
        assert_eq!(j, 0.0); // log α was 0
        assert!((t.log_alpha + 0.01).abs() < 1e-6);
        let j = t.update(3.0);
        assert!((j - (-0.01f64 * 5.0)).abs() < 1e-6);
    }
}
