//! QoS profiles. Everything is reliable, volatile, keep-last 10 (the ROS 2 default, so `ros2
//! topic echo` and rclpy defaults match), except that control-loop publishers must never
//! wait for a slow subscriber: they fail fast and the caller counts the drop; and latched
//! topics keep their last message for late subscribers.

use std::time::Duration;

use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::QosProfile;

/// Reliable, volatile, keep-last 10; `publish` waits at most 100 ms for buffer space.
pub fn default_profile() -> QosProfile {
    QosProfile::publisher_default()
        .reliability_reliable(WhenFull::Wait(Duration::from_millis(100)))
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 10 })
}

/// As [`default_profile`], but `publish` returns at once when the window is full: for
/// publishers inside a real-time loop.
pub fn control_loop_profile() -> QosProfile {
    default_profile().reliability_reliable(WhenFull::Fail)
}

/// Reliable, transient local, keep-last 1: a latched topic, whose last message a subscriber
/// that joins later still gets (static geometry for RViz and Foxglove, like
/// `/robot_description`). Volatile subscribers match it too.
pub fn latched_profile() -> QosProfile {
    default_profile()
        .durability(Durability::TransientLocal)
        .history(History::KeepLast { depth: 1 })
}
