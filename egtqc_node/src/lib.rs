//! egtqc_node (node `egtqc_policy`): serves a trained EG-TQC policy on ROS 2 and keeps
//! learning online.
//!
//! - [`policy`]: the serving copy of actor and critic, request validation, the return
//!   distribution of an action;
//! - [`transitions`]: turns the observation stream and the applied actions into replay
//!   transitions;
//! - [`online`]: the learner thread (updates, hot-swapped actor snapshots, checkpoints);
//! - [`node`]: the ROS 2 wiring, watchdog and diagnostics.

pub mod node;
pub mod online;
pub mod policy;
pub mod transitions;
