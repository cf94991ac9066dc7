//! Cross-crate integration tests of egtqc, and the harness they share.
//!
//! The ROS 2 tests check the Rust nodes against a *real* ROS 2 peer: rclpy from the ROS 2
//! Kilted wheels, driven through `tools/ros_peer/peer.py` ([`RosPeer`]), which stands in for
//! the `ros2` CLI. `cargo xtask provision` creates its venv and builds the egtqc_msgs
//! interfaces for it; without them every [`RosPeer`] call fails and says so.
//!
//! Every participant, Rust or Python, stays on loopback ([`loopback_context`]; for rclpy the
//! Fast DDS loopback profile with `ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT`, set in one
//! place, [`PeerEnv`]) and on a per-test domain ([`test_domain_id`]), so parallel tests
//! neither leave 127.0.0.0/8 nor hear each other. Tests get the peer with
//! [`RosPeer::for_test`] and their temporary folders with [`nodes::scratch`].
// A test harness for this workspace's own tests, not a library for users: its helpers are
// documented where they are not obvious, and the workspace's missing_docs lint is off here.
#![allow(missing_docs)]

mod dds;
mod env;
pub mod listen;
pub mod nodes;
mod peer;
pub mod raw_dds;
pub mod victim;

pub use dds::{block_on_timeout, loopback_context, spawn_spinner, test_domain_id, DdsError};
pub use env::{workspace_root, PeerEnv};
pub use peer::{FailedRun, PeerError, PeerProcess, RosPeer};
