//! The messages of a robot that speaks only standard interfaces: what its drivers publish
//! (`sensor_msgs/Imu`, `nav_msgs/Odometry`, a goal as `geometry_msgs/PointStamped`, a
//! gamepad as `sensor_msgs/Joy` for a human's take-over) and what
//! its controllers take (`trajectory_msgs/JointTrajectory` for a joint trajectory controller,
//! `geometry_msgs/TwistStamped` for MoveIt Servo; a forward command controller takes
//! [`crate::Float64MultiArray`]).
//!
//! The texts the drift test checks these against are the Kilted files, copied verbatim into
//! `definitions/` (sensor_msgs and geometry_msgs 5.5.1 from the rclpy venv, nav_msgs and
//! trajectory_msgs 5.5.1 from their PyPI wheels). Fixed-size arrays (`float64[9]`,
//! `float64[36]`) are CDR tuples without a length, which [`fixed`] writes and reads.

use serde::{Deserialize, Serialize};

use crate::scene::{Duration, Point, Pose, Quaternion, Vector3};
use crate::{Header, RosType};

/// serde for `[f64; N]` as a CDR fixed-size array (a tuple of N elements, no length prefix),
/// for any N: serde's own array impls stop at 32 and `float64[36]` is a covariance.
pub mod fixed {
    use serde::de::{Error, SeqAccess, Visitor};
    use serde::ser::SerializeTuple;
    use serde::{Deserializer, Serializer};

    /// Writes the N values as one tuple.
    pub fn serialize<S: Serializer, const N: usize>(
        values: &[f64; N],
        serializer: S,
    ) -> Result<S::Ok, S::Error> {
        let mut tuple = serializer.serialize_tuple(N)?;
        for v in values {
            tuple.serialize_element(v)?;
        }
        tuple.end()
    }

    /// Reads exactly N values.
    pub fn deserialize<'de, D: Deserializer<'de>, const N: usize>(
        deserializer: D,
    ) -> Result<[f64; N], D::Error> {
        struct Fixed<const N: usize>;
        impl<'de, const N: usize> Visitor<'de> for Fixed<N> {
            type Value = [f64; N];
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                write!(f, "{N} float64 values")
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
                let mut out = [0.0; N];
                for (i, slot) in out.iter_mut().enumerate() {
                    *slot = seq
                        .next_element()?
                        .ok_or_else(|| A::Error::invalid_length(i, &self))?;
                }
                Ok(out)
            }
        }
        deserializer.deserialize_tuple(N, Fixed::<N>)
    }
}

/// `sensor_msgs/msg/Imu`: an inertial unit's orientation (in a fixed frame), angular velocity
/// and linear acceleration (in `header.frame_id`). A covariance whose first entry is −1 says
/// the driver does not provide that quantity.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Imu {
    /// `frame_id`: the IMU's frame.
    pub header: Header,
    /// Orientation of the IMU frame in a fixed frame.
    pub orientation: Quaternion,
    /// Row-major 3×3, about x, y, z.
    #[serde(with = "fixed")]
    pub orientation_covariance: [f64; 9],
    /// rad/s, in the IMU frame.
    pub angular_velocity: Vector3,
    /// Row-major 3×3.
    #[serde(with = "fixed")]
    pub angular_velocity_covariance: [f64; 9],
    /// m/s², in the IMU frame (gravity included, as accelerometers measure it).
    pub linear_acceleration: Vector3,
    /// Row-major 3×3.
    #[serde(with = "fixed")]
    pub linear_acceleration_covariance: [f64; 9],
}

/// `sensor_msgs/msg/Joy`: a gamepad's axes (usually in [−1, 1]) and buttons (0 or 1), as the
/// `joy` driver publishes them.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Joy {
    /// `stamp`: when the driver read the device.
    pub header: Header,
    /// The axes, in the device's order.
    pub axes: Vec<f32>,
    /// The buttons, in the device's order.
    pub buttons: Vec<i32>,
}

/// `geometry_msgs/msg/Twist`: a velocity, linear (m/s) and angular (rad/s).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Twist {
    /// m/s.
    pub linear: Vector3,
    /// rad/s.
    pub angular: Vector3,
}

/// `geometry_msgs/msg/TwistStamped`: what MoveIt Servo takes as a Cartesian command.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TwistStamped {
    /// `frame_id`: the frame the twist is expressed in.
    pub header: Header,
    /// The velocity.
    pub twist: Twist,
}

/// `geometry_msgs/msg/PointStamped`: a position in a frame (a goal, for goal tasks).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PointStamped {
    /// `frame_id`: the frame `point` is in.
    pub header: Header,
    /// The position, m.
    pub point: Point,
}

/// `geometry_msgs/msg/PoseWithCovariance`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseWithCovariance {
    /// The pose.
    pub pose: Pose,
    /// Row-major 6×6 over (x, y, z, rot x, rot y, rot z).
    #[serde(with = "fixed")]
    pub covariance: [f64; 36],
}

/// `geometry_msgs/msg/TwistWithCovariance`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TwistWithCovariance {
    /// The velocity.
    pub twist: Twist,
    /// Row-major 6×6.
    #[serde(with = "fixed")]
    pub covariance: [f64; 36],
}

impl Default for PoseWithCovariance {
    fn default() -> Self {
        Self {
            pose: Pose::default(),
            covariance: [0.0; 36],
        }
    }
}

impl Default for TwistWithCovariance {
    fn default() -> Self {
        Self {
            twist: Twist::default(),
            covariance: [0.0; 36],
        }
    }
}

/// `nav_msgs/msg/Odometry`: a body's pose in `header.frame_id` and its velocity in
/// `child_frame_id` (the body frame), as a mobile base or a state estimator publishes it.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Odometry {
    /// `frame_id`: the frame of the pose (`odom`).
    pub header: Header,
    /// The body frame, in which the twist is expressed.
    pub child_frame_id: String,
    /// Pose in `header.frame_id`.
    pub pose: PoseWithCovariance,
    /// Velocity in `child_frame_id`.
    pub twist: TwistWithCovariance,
}

/// `trajectory_msgs/msg/JointTrajectoryPoint`: the joints' targets at `time_from_start`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct JointTrajectoryPoint {
    /// One per joint name, or empty.
    pub positions: Vec<f64>,
    /// One per joint name, or empty.
    pub velocities: Vec<f64>,
    /// One per joint name, or empty.
    pub accelerations: Vec<f64>,
    /// One per joint name, or empty.
    pub effort: Vec<f64>,
    /// When the point is to be reached, counted from `header.stamp` of the trajectory.
    pub time_from_start: Duration,
}

/// `trajectory_msgs/msg/JointTrajectory`: what a ros2_control joint trajectory controller
/// takes on `/<controller>/joint_trajectory`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct JointTrajectory {
    /// `stamp`: when the trajectory starts (zero: on receipt).
    pub header: Header,
    /// The joints the points' arrays are ordered by.
    pub joint_names: Vec<String>,
    /// The waypoints.
    pub points: Vec<JointTrajectoryPoint>,
}

ros_types! {
    Imu => "sensor_msgs/msg/Imu",
    Joy => "sensor_msgs/msg/Joy",
    Twist => "geometry_msgs/msg/Twist",
    TwistStamped => "geometry_msgs/msg/TwistStamped",
    PointStamped => "geometry_msgs/msg/PointStamped",
    PoseWithCovariance => "geometry_msgs/msg/PoseWithCovariance",
    TwistWithCovariance => "geometry_msgs/msg/TwistWithCovariance",
    Odometry => "nav_msgs/msg/Odometry",
    JointTrajectoryPoint => "trajectory_msgs/msg/JointTrajectoryPoint",
    JointTrajectory => "trajectory_msgs/msg/JointTrajectory",
}
