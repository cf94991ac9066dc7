//! sim_bridge: a MuJoCo task behind the topics a robot driver offers.
//!
//! [`bridge`] is the simulator side without any I/O (commands in, messages out), so its
//! behaviour (validation, watchdog, episode handling) is tested without DDS; [`node`] wires
//! it to ROS 2 and paces it.

pub mod bridge;
pub mod node;
pub mod timing;
