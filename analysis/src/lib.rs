//! # egtqc_analysis
//!
//! What a recorded session or a training run means: [`episodes`] turns a bag's observations
//! back into episodes and transitions (and prefills a replay buffer from them), [`eval`]
//! scores a session and compares it with a policy, [`report`] writes report.md with figures,
//! and [`plot`] draws learning curves and the report's figures (SVG and PNG, with an embedded
//! font).

pub mod adaptation;
pub mod episodes;
pub mod eval;
pub mod plot;
pub mod report;
pub mod stats;
pub mod study;
