//! # egtqc_analysis
//!
//! What a recorded session or a training run means: [`episodes`] turns a bag's observations
//! back into episodes and transitions (and prefills a replay buffer from them), [`eval`]
//! scores a session and compares it with a policy, [`report`] writes report.md with figures,
//! and [`plot`] draws learning curves and the report's figures (SVG and PNG, with an embedded
//! font). [`aggregate`] is `egtqc report` without its I/O (runs' evaluations in, tables and
//! figures out, with [`stats`]' statistics), [`results`] the results.csv it reads and writes.

pub mod adaptation;
pub mod aggregate;
pub mod episodes;
pub mod eval;
pub mod plot;
pub mod report;
pub mod results;
pub mod stats;
