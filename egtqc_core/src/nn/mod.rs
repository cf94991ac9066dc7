//! Neural-network building blocks written for the TQC update: strided GEMM views, ensembles of
//! MLPs with hand-written backward passes, and Adam.

pub mod adam;
pub mod ensemble;
pub mod matmul;

pub use adam::{Adam, AdamConfig};
pub use ensemble::{Ensemble, EnsembleShape, Workspace};
