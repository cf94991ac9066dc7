//! The entropy-guided discount factor γ_H, the contribution of EG-TQC.
//!
//! Each gradient step feeds the temperature loss J(α) = E[log α · (−log π − H_T)] (already
//! computed for the temperature update) into a momentum update:
//!
//! ```text
//! v   ← ω·v + η·J(α)
//! γ_H ← clip(γ_H + v, γ_min, γ_max)
//! ```
//!
//! This is the paper's `γ_H ← γ_H + ω·v + η·J(α)` with the velocity made explicit. The paper's
//! prose disagrees with itself about which way γ_H should move; the formula is implemented as
//! written and the trace (γ_H, v, J) is reported so the effect can be observed. State is kept in
//! `f64`: with η = 1e-8 a single step is far below the `f32` spacing near 0.99 (≈6e-8) and would
//! be rounded away.

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Invalid discount settings.
#[derive(Debug, Error, PartialEq)]
pub enum DiscountError {
    /// Bounds out of (0, 1] or reversed.
    #[error("discount range [{min}, {max}] must satisfy 0 < min <= max <= 1")]
    BadRange {
        /// Lower bound.
        min: f64,
        /// Upper bound.
        max: f64,
    },
    /// Initial value outside the range.
    #[error("initial discount {initial} lies outside [{min}, {max}]")]
    InitialOutOfRange {
        /// Initial value.
        initial: f64,
        /// Lower bound.
        min: f64,
        /// Upper bound.
        max: f64,
    },
    /// A fixed discount outside (0, 1].
    #[error("fixed discount {0} must lie in (0, 1]")]
    BadFixed(f64),
    /// Momentum outside [0, 1).
    #[error("momentum ω = {0} must lie in [0, 1)")]
    BadMomentum(f64),
    /// A non-finite rate.
    #[error("discount learning rate η = {0} must be finite")]
    BadRate(f64),
}

/// Parameters of the entropy-guided controller.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EntropyGuidedConfig {
    /// Lower clip γ_min.
    pub gamma_min: f64,
    /// Upper clip γ_max.
    pub gamma_max: f64,
    /// Initial γ_H. `None` starts at the middle of the range: the sign of J(α) changes over a
    /// run and the paper leaves the direction open, so the midpoint lets the controller move
    /// either way instead of starting pinned against a clip bound.
    #[serde(default)]
    pub initial: Option<f64>,
    /// Momentum ω.
    pub omega: f64,
    /// Rate η.
    pub eta: f64,
}

impl EntropyGuidedConfig {
    /// The paper's DeepMind Control settings: γ ∈ [0.97, 0.99], ω = 0.9, η = 1e-8.
    pub fn dmc() -> Self {
        Self {
            gamma_min: 0.97,
            gamma_max: 0.99,
            initial: None,
            omega: 0.9,
            eta: 1e-8,
        }
    }

    /// The paper's Fetch settings: γ ∈ [0.95, 0.99], ω = 0.9, η = 1e-7.
    pub fn fetch() -> Self {
        Self {
            gamma_min: 0.95,
            gamma_max: 0.99,
            eta: 1e-7,
            ..Self::dmc()
        }
    }

    /// The initial γ_H these settings start from.
    pub fn initial_gamma(&self) -> f64 {
        self.initial
            .unwrap_or(0.5 * (self.gamma_min + self.gamma_max))
    }

    /// Checks ranges and rates.
    ///
    /// # Errors
    /// A [`DiscountError`] naming the offending value.
    pub fn validate(&self) -> Result<(), DiscountError> {
        let (min, max) = (self.gamma_min, self.gamma_max);
        if !(min > 0.0 && min <= max && max <= 1.0) {
            return Err(DiscountError::BadRange { min, max });
        }
        let initial = self.initial_gamma();
        if !(min..=max).contains(&initial) {
            return Err(DiscountError::InitialOutOfRange { initial, min, max });
        }
        if !(0.0..1.0).contains(&self.omega) {
            return Err(DiscountError::BadMomentum(self.omega));
        }
        if !self.eta.is_finite() {
            return Err(DiscountError::BadRate(self.eta));
        }
        Ok(())
    }
}

/// The discount used by the critic target: fixed (plain TQC) or entropy-guided (EG-TQC).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "mode", rename_all = "kebab-case")]
pub enum DiscountConfig {
    /// Plain TQC with a constant γ.
    Fixed {
        /// The discount factor.
        gamma: f64,
    },
    /// EG-TQC.
    EntropyGuided(EntropyGuidedConfig),
}

impl DiscountConfig {
    /// Checks the settings.
    ///
    /// # Errors
    /// A [`DiscountError`] naming the offending value.
    pub fn validate(&self) -> Result<(), DiscountError> {
        match self {
            Self::Fixed { gamma } if !(*gamma > 0.0 && *gamma <= 1.0) => {
                Err(DiscountError::BadFixed(*gamma))
            }
            Self::Fixed { .. } => Ok(()),
            Self::EntropyGuided(c) => c.validate(),
        }
    }
}

/// One step of the controller, for metrics.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DiscountTrace {
    /// γ_H after the step (the value the critic target uses).
    pub gamma: f64,
    /// Velocity v after the step.
    pub velocity: f64,
    /// The J(α) that drove it.
    pub j_alpha: f64,
}

/// Discount state carried across gradient steps.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Discount {
    config: DiscountConfig,
    gamma: f64,
    velocity: f64,
}

impl Discount {
    /// Starts a discount schedule.
    ///
    /// # Errors
    /// Invalid settings ([`DiscountConfig::validate`]).
    pub fn new(config: DiscountConfig) -> Result<Self, DiscountError> {
        config.validate()?;
        let gamma = match config {
            DiscountConfig::Fixed { gamma } => gamma,
            DiscountConfig::EntropyGuided(c) => c.initial_gamma(),
        };
        Ok(Self {
            config,
            gamma,
            velocity: 0.0,
        })
    }

    /// Restores a saved state (checkpoints).
    ///
    /// # Errors
    /// Invalid settings, or a γ outside the configured range.
    pub fn restore(
        config: DiscountConfig,
        gamma: f64,
        velocity: f64,
    ) -> Result<Self, DiscountError> {
        let mut d = Self::new(config)?;
        if let DiscountConfig::EntropyGuided(c) = config {
            if !(c.gamma_min..=c.gamma_max).contains(&gamma) || !velocity.is_finite() {
                return Err(DiscountError::InitialOutOfRange {
                    initial: gamma,
                    min: c.gamma_min,
                    max: c.gamma_max,
                });
            }
            d.gamma = gamma;
            d.velocity = velocity;
        }
        Ok(d)
    }

    /// The settings.
    pub fn config(&self) -> &DiscountConfig {
        &self.config
    }

    /// The current γ.
    pub fn gamma(&self) -> f64 {
        self.gamma
    }

    /// The current velocity (0 for a fixed discount).
    pub fn velocity(&self) -> f64 {
        self.velocity
    }

    /// Feeds one J(α) value; returns the new state. A fixed discount ignores it.
    pub fn observe(&mut self, j_alpha: f64) -> DiscountTrace {
        if let DiscountConfig::EntropyGuided(c) = self.config {
            if j_alpha.is_finite() {
                self.velocity = c.omega * self.velocity + c.eta * j_alpha;
                self.gamma = (self.gamma + self.velocity).clamp(c.gamma_min, c.gamma_max);
            }
        }
        DiscountTrace {
            gamma: self.gamma,
            velocity: self.velocity,
            j_alpha,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn controller(initial: f64, eta: f64) -> Discount {
        Discount::new(DiscountConfig::EntropyGuided(EntropyGuidedConfig {
            initial: Some(initial),
            eta,
            ..EntropyGuidedConfig::dmc()
        }))
        .unwrap()
    }

    #[test]
    fn momentum_recursion_matches_hand_values() {
        let mut d = controller(0.98, 1e-3);
        let t1 = d.observe(2.0); // v = 2e-3, γ = 0.982
        assert!((t1.velocity - 2e-3).abs() < 1e-15 && (t1.gamma - 0.982).abs() < 1e-15);
        let t2 = d.observe(-1.0); // v = 0.9·2e-3 − 1e-3 = 8e-4, γ = 0.9828
        assert!((t2.velocity - 8e-4).abs() < 1e-15 && (t2.gamma - 0.9828).abs() < 1e-14);
    }

    #[test]
    fn gamma_is_clipped_but_velocity_is_kept() {
        let mut d = controller(0.989, 1e-2);
        let t = d.observe(1.0);
        assert_eq!(t.gamma, 0.99);
        assert!((t.velocity - 1e-2).abs() < 1e-15);
        for _ in 0..100 {
            d.observe(-5.0);
        }
        assert_eq!(d.gamma(), 0.97);
    }

    #[test]
    fn tiny_rates_still_move_gamma() {
        // 1000 steps of η·J = 1e-8 must accumulate, which f32 state would lose.
        let mut d = controller(0.98, 1e-8);
        for _ in 0..1000 {
            d.observe(1.0);
        }
        assert!(d.gamma() > 0.98 + 9e-5, "γ = {}", d.gamma());
    }

    #[test]
    fn fixed_discount_ignores_the_temperature_loss() {
        let mut d = Discount::new(DiscountConfig::Fixed { gamma: 0.99 }).unwrap();
        assert_eq!(d.observe(100.0).gamma, 0.99);
        assert_eq!(d.velocity(), 0.0);
    }

    #[test]
    fn invalid_settings_are_refused() {
        let bad = EntropyGuidedConfig {
            gamma_min: 0.99,
            gamma_max: 0.97,
            ..EntropyGuidedConfig::dmc()
        };
        assert!(matches!(
            bad.validate(),
            Err(DiscountError::BadRange { .. })
        ));
        assert!(Discount::new(DiscountConfig::Fixed { gamma: 1.5 }).is_err());
        assert_eq!(EntropyGuidedConfig::dmc().initial_gamma(), 0.98);
    }
}
