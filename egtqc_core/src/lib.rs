//! # egtqc_core
//!
//! The EG-TQC learner: Truncated Quantile Critics whose discount factor is steered online by the
//! temperature loss, plus the replay buffer, tasks, trainer and checkpoints around it.

pub mod actor;
pub mod config;
pub mod critic;
pub mod discount;
pub mod nn;
pub mod quantile;
pub mod rng;
pub mod temperature;
pub mod tqc;

pub use config::LearnerConfig;
pub use tqc::{Batch, Learner, LearnerState, UpdateStats};
pub mod bag;
pub mod bench;
pub mod bench_env;
pub mod checkpoint;
pub mod collector;
pub mod env;
pub mod eval;
pub mod her;
pub mod memory;
pub mod metrics;
pub mod naming;
pub mod plot;
pub mod raster;
pub mod replay;
pub mod run_config;
pub mod trainer;
