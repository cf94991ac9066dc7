//! # egtqc_core
//!
//! The EG-TQC learner and its offline training: Truncated Quantile Critics whose discount
//! factor is steered online by the temperature loss, the SAC-style actor and temperature,
//! replay and hindsight replay, the trainer with its collector, evaluation, metrics, run files
//! and checkpoints.
//!
//! It knows no simulator, bag format, terminal or middleware: tasks come in through
//! [`env::TaskRegistry`] (the MuJoCo ones from `egtqc_tasks`), recorded experience through
//! [`trainer::TransitionSource`], and progress goes out through [`trainer::TrainCallback`].

pub mod actor;
pub mod checkpoint;
pub mod collector;
pub mod config;
pub mod critic;
pub mod discount;
pub mod env;
pub mod eval;
pub mod hash;
pub mod her;
pub mod inference;
pub mod memory;
pub mod metrics;
pub mod naming;
pub mod nn;
pub mod normalize;
pub mod quantile;
pub mod replay;
pub mod rng;
pub mod run_config;
pub mod temperature;
pub mod tqc;
pub mod trainer;

pub use config::LearnerConfig;
pub use tqc::{Batch, Learner, LearnerState, UpdateStats};
