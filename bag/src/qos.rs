//! The QoS profile text rosbag2 stores per topic (`offered_qos_profiles`), in MCAP channel
//! metadata and in metadata.yaml, so `ros2 bag play` can republish with the recorded QoS.

/// rosbag2's "infinite" duration (`RMW_DURATION_INFINITE` split into sec / nsec).
pub const INFINITE: (i64, u32) = (9_223_372_036, 854_775_807);

/// One offered QoS profile, with rmw's numeric enum values (history 1 keep-last, 2 keep-all;
/// reliability 1 reliable, 2 best-effort; durability 1 transient-local, 2 volatile;
/// liveliness 1 automatic).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct QosSummary {
    /// 1 keep-last, 2 keep-all (3 "unknown" in some recorded bags).
    pub history: u8,
    /// Queue depth for keep-last.
    pub depth: u32,
    /// 1 reliable, 2 best-effort.
    pub reliability: u8,
    /// 1 transient-local, 2 volatile.
    pub durability: u8,
    /// `(sec, nsec)`; [`INFINITE`] for none.
    pub deadline: (i64, u32),
    /// `(sec, nsec)`; [`INFINITE`] for none.
    pub lifespan: (i64, u32),
    /// 1 automatic, 3 manual by topic.
    pub liveliness: u8,
    /// `(sec, nsec)`; [`INFINITE`] for none.
    pub liveliness_lease_duration: (i64, u32),
    /// Whether the topic name skips ROS namespace conventions.
    pub avoid_ros_namespace_conventions: bool,
}

impl Default for QosSummary {
    /// rclcpp's default publisher profile: keep last 10, reliable, volatile, no deadlines.
    fn default() -> Self {
        Self {
            history: 1,
            depth: 10,
            reliability: 1,
            durability: 2,
            deadline: INFINITE,
            lifespan: INFINITE,
            liveliness: 1,
            liveliness_lease_duration: INFINITE,
            avoid_ros_namespace_conventions: false,
        }
    }
}

impl QosSummary {
    /// Best-effort sensor data (`rclcpp::SensorDataQoS`: keep last 5, best effort, volatile).
    pub fn sensor_data() -> Self {
        Self {
            depth: 5,
            reliability: 2,
            ..Self::default()
        }
    }

    /// A latched topic (transient local), e.g. `/robot_description`.
    pub fn latched() -> Self {
        Self {
            depth: 1,
            durability: 1,
            ..Self::default()
        }
    }

    /// The YAML list rosbag2 writes for one publisher, byte for byte.
    pub fn to_yaml(&self) -> String {
        let d = |(sec, nsec): (i64, u32)| format!("\n    sec: {sec}\n    nsec: {nsec}");
        format!(
            "- history: {}\n  depth: {}\n  reliability: {}\n  durability: {}\n  deadline:{}\n  \
             lifespan:{}\n  liveliness: {}\n  liveliness_lease_duration:{}\n  \
             avoid_ros_namespace_conventions: {}",
            self.history,
            self.depth,
            self.reliability,
            self.durability,
            d(self.deadline),
            d(self.lifespan),
            self.liveliness,
            d(self.liveliness_lease_duration),
            self.avoid_ros_namespace_conventions
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yaml_matches_rosbag2_layout() {
        // The text of a Jazzy fixture's /test_topic1 (depth 0, reliable, volatile, infinite).
        let fixture = "- history: 3\n  depth: 0\n  reliability: 1\n  durability: 2\n  deadline:\n    sec: 9223372036\n    nsec: 854775807\n  lifespan:\n    sec: 9223372036\n    nsec: 854775807\n  liveliness: 1\n  liveliness_lease_duration:\n    sec: 9223372036\n    nsec: 854775807\n  avoid_ros_namespace_conventions: false";
        let qos = QosSummary {
            history: 3,
            depth: 0,
            ..QosSummary::default()
        };
        assert_eq!(qos.to_yaml(), fixture);
        let parsed = yaml_rust2::YamlLoader::load_from_str(&qos.to_yaml()).unwrap();
        assert_eq!(parsed[0][0]["depth"].as_i64(), Some(0));
        assert_eq!(parsed[0][0]["deadline"]["nsec"].as_i64(), Some(854_775_807));
    }
}
