//! sim_bridge: a MuJoCo task behind the topics a robot driver offers.
//!
//! The simulator side has no I/O, so its behaviour is tested without DDS:
//! - [`bridge`]: commands in (validated, clipped, watchdog), observations, joint states and
//!   clock out, episodes rolled over;
//! - [`pacing`]: when to step (real time at a factor, or lockstep with the controller);
//! - [`params`]: the bridge's parameters as one typed value;
//! - [`report`]: `/diagnostics` and the exit summary;
//! - [`timing`]: the real-time loop's lateness.
//!
//! [`node`] is the thin DDS shell around them.

#![warn(missing_docs)]

pub mod bridge;
pub mod node;
pub mod pacing;
pub mod params;
pub mod report;
pub mod timing;
