//! # egtqc_analysis
//!
//! What a recorded session or a training run means: [`episodes`] turns a bag's observations
//! back into episodes and transitions (and prefills a replay buffer from them), [`eval`]
//! scores a session and compares it with a policy, [`report`] writes report.md with figures,
//! and [`plot`] draws learning curves ([`raster`] renders them to PNG).

pub mod episodes;
pub mod eval;
pub mod plot;
pub mod raster;
pub mod report;
