//! Hyper-parameters of the learner, with the paper's defaults.

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::discount::{DiscountConfig, DiscountError, EntropyGuidedConfig};

/// Inconsistent learner settings.
#[derive(Debug, Error, PartialEq)]
pub enum ConfigError {
    /// A problem with the discount settings.
    #[error(transparent)]
    Discount(#[from] DiscountError),
    /// Dropping at least as many atoms as each critic has.
    #[error("cannot drop {drop} of {atoms} atoms per critic")]
    DropTooLarge {
        /// Atoms dropped per critic.
        drop: usize,
        /// Atoms per critic.
        atoms: usize,
    },
    /// A count that must be positive is zero.
    #[error("{0} must be positive")]
    Zero(&'static str),
    /// A rate or coefficient outside its domain.
    #[error("{name} = {value} is out of range")]
    OutOfRange {
        /// Setting name.
        name: &'static str,
        /// Offending value.
        value: f64,
    },
}

fn default_hidden() -> Vec<usize> {
    vec![256, 256]
}
fn default_critics() -> usize {
    2
}
fn default_atoms() -> usize {
    25
}
fn default_drop() -> usize {
    2
}
fn default_batch() -> usize {
    256
}
fn default_lr() -> f32 {
    3e-4
}
fn default_tau() -> f32 {
    0.005
}
fn default_alpha() -> f32 {
    1.0
}
fn default_discount() -> DiscountConfig {
    DiscountConfig::EntropyGuided(EntropyGuidedConfig::dmc())
}

/// Everything the TQC/EG-TQC update needs. Defaults are the paper's (Table 1) and sb3-contrib's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LearnerConfig {
    /// Hidden layer sizes of the actor.
    #[serde(default = "default_hidden")]
    pub actor_hidden: Vec<usize>,
    /// Hidden layer sizes of each critic.
    #[serde(default = "default_hidden")]
    pub critic_hidden: Vec<usize>,
    /// Number of critics N.
    #[serde(default = "default_critics")]
    pub critics: usize,
    /// Atoms per critic M.
    #[serde(default = "default_atoms")]
    pub atoms: usize,
    /// Largest atoms dropped per critic d (the target keeps N·(M−d)).
    #[serde(default = "default_drop")]
    pub drop_per_net: usize,
    /// Minibatch size.
    #[serde(default = "default_batch")]
    pub batch_size: usize,
    /// Actor learning rate.
    #[serde(default = "default_lr")]
    pub actor_lr: f32,
    /// Critic learning rate.
    #[serde(default = "default_lr")]
    pub critic_lr: f32,
    /// Temperature learning rate.
    #[serde(default = "default_lr")]
    pub alpha_lr: f32,
    /// Polyak coefficient τ of the target critics.
    #[serde(default = "default_tau")]
    pub tau: f32,
    /// Initial temperature α.
    #[serde(default = "default_alpha")]
    pub initial_alpha: f32,
    /// Target entropy H_T; `None` means −dim A.
    #[serde(default)]
    pub target_entropy: Option<f32>,
    /// Discount: fixed (TQC) or entropy-guided (EG-TQC).
    #[serde(default = "default_discount")]
    pub discount: DiscountConfig,
}

impl Default for LearnerConfig {
    fn default() -> Self {
        Self {
            actor_hidden: default_hidden(),
            critic_hidden: default_hidden(),
            critics: default_critics(),
            atoms: default_atoms(),
            drop_per_net: default_drop(),
            batch_size: default_batch(),
            actor_lr: default_lr(),
            critic_lr: default_lr(),
            alpha_lr: default_lr(),
            tau: default_tau(),
            initial_alpha: default_alpha(),
            target_entropy: None,
            discount: default_discount(),
        }
    }
}

impl LearnerConfig {
    /// Target atoms kept per row: N·(M − d).
    pub fn kept_atoms(&self) -> usize {
        self.critics * (self.atoms - self.drop_per_net)
    }

    /// Checks the settings against each other.
    ///
    /// # Errors
    /// The first inconsistency found.
    pub fn validate(&self) -> Result<(), ConfigError> {
        for (name, v) in [
            ("critics", self.critics),
            ("atoms", self.atoms),
            ("batch_size", self.batch_size),
        ] {
            if v == 0 {
                return Err(ConfigError::Zero(name));
            }
        }
        if self.actor_hidden.contains(&0) || self.critic_hidden.contains(&0) {
            return Err(ConfigError::Zero("hidden layer size"));
        }
        if self.drop_per_net >= self.atoms {
            return Err(ConfigError::DropTooLarge {
                drop: self.drop_per_net,
                atoms: self.atoms,
            });
        }
        for (name, v) in [
            ("actor_lr", self.actor_lr),
            ("critic_lr", self.critic_lr),
            ("alpha_lr", self.alpha_lr),
            ("initial_alpha", self.initial_alpha),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(ConfigError::OutOfRange {
                    name,
                    value: v as f64,
                });
            }
        }
        if !(self.tau > 0.0 && self.tau <= 1.0) {
            return Err(ConfigError::OutOfRange {
                name: "tau",
                value: self.tau as f64,
            });
        }
        self.discount.validate()?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn toml_with_only_some_fields_takes_defaults() {
        let cfg: LearnerConfig = toml::from_str(
            r#"
            critics = 5
            [discount]
            mode = "fixed"
            gamma = 0.97
            "#,
        )
        .unwrap();
        assert_eq!(cfg.critics, 5);
        assert_eq!(cfg.atoms, 25);
        assert_eq!(cfg.discount, DiscountConfig::Fixed { gamma: 0.97 });
        assert_eq!(cfg.kept_atoms(), 5 * 23);
        let eg: LearnerConfig = toml::from_str(
            "[discount]\nmode = \"entropy-guided\"\ngamma_min = 0.95\ngamma_max = 0.99\nomega = 0.9\neta = 1e-7\n",
        )
        .unwrap();
        assert!(matches!(eg.discount, DiscountConfig::EntropyGuided(c) if c.eta == 1e-7));
        let round = toml::to_string(&eg).unwrap();
        assert_eq!(toml::from_str::<LearnerConfig>(&round).unwrap(), eg);
    }

    #[test]
    fn unknown_fields_and_bad_values_are_errors() {
        assert!(toml::from_str::<LearnerConfig>("critcs = 2").is_err());
        let cfg = LearnerConfig {
            drop_per_net: 25,
            ..LearnerConfig::default()
        };
        assert_eq!(
            cfg.validate(),
            Err(ConfigError::DropTooLarge {
                drop: 25,
                atoms: 25
            })
        );
        assert!(LearnerConfig::default().validate().is_ok());
    }
}
