//! # egtqc_core
//!
//! The EG-TQC learner: Truncated Quantile Critics whose discount factor is steered online by the
//! temperature loss, plus the replay buffer, tasks, trainer and checkpoints around it.

pub mod nn;
pub mod rng;
pub mod actor;
pub mod config;
pub mod critic;
pub mod discount;
pub mod quantile;
pub mod temperature;
pub mod tqc;

pub use config::LearnerConfig;
pub use tqc::{Batch, Learner, LearnerState, UpdateStats};
pub mod env;
pub mod replay;
pub mod bench;
pub mod naming;
pub mod checkpoint;
pub mod run_config;
pub mod eval;
pub mod metrics;
pub mod trainer;
