//! egtqc_node (node `egtqc_policy`): serves a trained EG-TQC policy on ROS 2 and keeps
//! learning online, without the simulator: everything it needs of the task comes from the
//! checkpoint's task interface.
//!
//! - [`cli`]: the two binaries' command lines;
//! - [`endpoints`]: the topics and services of both, as one typed list;
//! - [`load`]: the checkpoint and its task interface;
//! - [`params`]: the node's parameters as one typed value;
//! - [`policy`]: the serving copy of actor and critic (and the input statistics of a policy
//!   trained with observation normalization), request validation, the return distribution of
//!   an action;
//! - [`policy_steps`]: the robot's observations checked and turned into the policy's steps
//!   (`egtqc_robot::policy_steps`), for a checkpoint trained with the time feature or action
//!   repeat;
//! - [`transitions`]: turns the observation stream and the applied actions into replay
//!   transitions;
//! - [`serving`]: the node without I/O — observations, requests, parameter changes, learner
//!   events and clock ticks in; commands, status, diagnostics and replies out;
//! - [`safety`]: safety while learning — episode scores, the rollback rule, the
//!   action-rate limit;
//! - [`online`]: the learner thread (updates, hot-swapped actor snapshots, checkpoints),
//!   driven by one ordered channel of events and [`online::Control`] orders, around an
//!   update budget without threads ([`online::budget`]);
//! - [`managed`]: the lifecycle (managed node) callbacks: `configure` loads the checkpoint,
//!   `activate`/`deactivate` start and stop commanding and learning, `cleanup` unloads;
//! - [`node`]: the DDS shell around [`managed`], [`serving`] and [`online`];
//! - [`summary`]: the JSON line printed on exit ([`summary::PolicySummary`], the type its
//!   readers deserialize).

#![warn(missing_docs)]

pub mod cli;
pub mod endpoints;
pub mod fleet;
pub mod load;
pub mod managed;
pub mod node;
pub mod online;
pub mod params;
pub mod policy;
pub mod policy_steps;
pub mod robot;
pub mod robot_io;
pub mod safety;
pub mod serving;
pub mod summary;
pub mod transitions;
