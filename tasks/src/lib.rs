//! # egtqc_tasks
//!
//! The MuJoCo tasks of egtqc, ported step-exactly from their Python originals and checked
//! against them by the parity tests: DeepMind Control hopper, walker and humanoid
//! (`dm_control` 1.0.50, [`dmc`]) and the Gymnasium-Robotics Fetch tasks (1.4.2, [`fetch`]),
//! on MuJoCo 3.17.0 through `mujoco-rs` ([`mujoco`]). [`Registry`] builds any of them, and
//! Pendulum, by name ([`TaskId`] is a parsed name); [`make_shifted`] builds one with its
//! physics or signals shifted ([`dynamics`]), and [`wrapper`] is the forwarding [`Env`]
//! wrapper that shift and other crates' task wrappers are written with. This is the only
//! crate of the workspace that links MuJoCo.
//!
//! [`Env`]: egtqc_core::env::Env

pub mod dmc;
pub mod dynamics;
pub mod fetch;
pub mod joints;
pub mod mujoco;
mod registry;
pub mod robot_file;
pub mod task_id;
pub mod wrapper;

pub use registry::{make, make_shifted, task_names, Registry};
pub use task_id::{DmcId, FetchId, TaskId};
