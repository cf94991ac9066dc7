//! Runs ROS 2 launch YAML files without a ROS install (`egtqc launch`), and parses the
//! `--ros-args` that launchers hand to nodes (for `sim_bridge` and `egtqc_node`).
//!
//! Flow: [`mod@file`] parses the YAML, [`resolve`] applies arguments and substitutions and builds
//! [`command::NodeCommand`]s, [`supervisor`] runs and stops them.

pub mod cli;
pub mod command;
pub mod error;
pub mod file;
pub mod logging;
pub mod params;
pub mod resolve;
pub mod ros_args;
pub mod shell;
pub mod substitute;
pub mod supervisor;
pub mod yaml;

pub use error::LaunchError;
pub use params::ParamValue;
pub use ros_args::{split_ros_args, RosArgs};
