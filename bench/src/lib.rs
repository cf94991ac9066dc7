//! # egtqc_bench
//!
//! The measurements behind BENCHMARKS.md, in one home: [`update`] (TQC updates/s and the GEMM
//! ceiling on Hopper shapes), [`train`] (the training loop's steps/s around it),
//! [`inference`] (single-request latency), [`collect`] (environment steps/s with parallel
//! copies) and [`bag`] (bag writing). `egtqc bench …` prints them; `cargo xtask bench` runs them next to
//! their Python peers (the `*.py` files beside this crate) and writes the tables.

pub mod bag;
pub mod collect;
pub mod inference;
pub mod train;
pub mod update;
pub mod wal;
