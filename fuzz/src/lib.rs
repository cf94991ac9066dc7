//! # egtqc_fuzz
//!
//! What the decoder fuzz tests share: a seeded, deterministic [`Mutator`] that derives hostile
//! inputs from real valid ones (bit flips, byte insertions and deletions, truncation, splicing
//! of two inputs, 4- and 8-byte fields overwritten with boundary lengths and non-finite
//! floats, and for text formats numbers replaced by boundary values, structural tokens,
//! repeated lines and deep nesting), a [`Campaign`] runner that feeds each case to a decoder,
//! catches panics, measures the case's allocations and minimises what fails, and the
//! [`alloc::Counting`] global allocator that does the measuring.
//!
//! It depends on nothing but `std`, so any crate's tests can use it without a dependency
//! cycle; the fuzz targets themselves live in this crate's `tests/fuzz/` (one test binary,
//! one counting allocator), with the decoders as dev-dependencies.
//!
//! Every case is reproducible: its input depends only on the campaign seed
//! (`EGTQC_FUZZ_SEED`), the target name and the case index. `EGTQC_FUZZ_CASES` sets the
//! cases per target (default [`DEFAULT_CASES`]); `cargo xtask fuzz --cases N` runs long
//! campaigns and collects the per-target reports (`EGTQC_FUZZ_REPORT`).

pub mod alloc;
mod minimize;
mod mutate;
mod rng;
mod run;

pub use mutate::{Mode, Mutator, BOUNDARY_U32, BOUNDARY_U64};
pub use rng::Rng;
pub use run::{cases, seed, Campaign, Limit, Report, DEFAULT_CASES};
