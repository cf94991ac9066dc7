//! Standard ROS 2 messages (builtin_interfaces, std_msgs, sensor_msgs, rosgraph_msgs,
//! diagnostic_msgs, std_srvs) in the subset egtqc uses.

use serde::{Deserialize, Serialize};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

/// `builtin_interfaces/msg/Time`.
///
/// A point in time as seconds and nanoseconds since the Unix epoch
/// (or since the start of simulated time, for a `/clock` source).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Time {
    /// Whole seconds since the epoch.
    pub sec: i32,
    /// Nanoseconds past `sec`, in `0..1_000_000_000`.
    pub nanosec: u32,
}

impl Time {
    /// Wall-clock now.
    pub fn now() -> Self {
        Self::from(SystemTime::now())
    }

    /// From nanoseconds since the epoch. `sec` is `i32` on the wire, so times past 2038
    /// (2^31 s) wrap.
    pub fn from_nanos(nanos: u64) -> Self {
        Self {
            sec: (nanos / 1_000_000_000) as i32,
            nanosec: (nanos % 1_000_000_000) as u32,
        }
    }

    /// Nanoseconds since the epoch (0 for times before it).
    pub fn as_nanos(&self) -> u64 {
        if self.sec < 0 {
            0
        } else {
            self.sec as u64 * 1_000_000_000 + u64::from(self.nanosec)
        }
    }
}

impl From<SystemTime> for Time {
    fn from(t: SystemTime) -> Self {
        let since = t.duration_since(UNIX_EPOCH).unwrap_or(Duration::ZERO);
        Self::from_nanos(since.as_nanos() as u64)
    }
}

/// `std_msgs/msg/Header`.
///
/// When, and in which coordinate frame, the data of a message holds.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// Time the data refers to (acquisition or simulation time, not publish time).
    pub stamp: Time,
    /// Coordinate frame the data is expressed in; empty when no frame applies.
    pub frame_id: String,
}

impl Header {
    /// A header stamped `stamp` in frame `frame_id`.
    pub fn new(stamp: Time, frame_id: impl Into<String>) -> Self {
        Self {
            stamp,
            frame_id: frame_id.into(),
        }
    }
}

/// `sensor_msgs/msg/JointState`.
///
/// The state of a set of joints. The arrays are parallel to
/// `name`; any of `position`, `velocity`, `effort` may be empty when not measured.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct JointState {
    /// `stamp`: time the joint state was measured (or simulated).
    pub header: Header,
    /// Joint names, one per entry of the other arrays.
    pub name: Vec<String>,
    /// Joint positions: rad for revolute joints, m for prismatic ones.
    pub position: Vec<f64>,
    /// Joint velocities: rad/s or m/s.
    pub velocity: Vec<f64>,
    /// Joint efforts: N·m for revolute joints, N for prismatic ones.
    pub effort: Vec<f64>,
}

/// `std_msgs/msg/MultiArrayDimension`.
///
/// One dimension of a multi-array's layout.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MultiArrayDimension {
    /// Name of the dimension, e.g. `joint`.
    pub label: String,
    /// Number of elements along this dimension.
    pub size: u32,
    /// Elements spanned by one step of this dimension, i.e. the product of this `size` and
    /// those of all inner dimensions.
    pub stride: u32,
}

/// `std_msgs/msg/MultiArrayLayout`.
///
/// How the flat `data` of a multi-array maps to dimensions.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MultiArrayLayout {
    /// Dimensions, outermost first; empty for a plain flat vector.
    pub dim: Vec<MultiArrayDimension>,
    /// Elements of padding at the start of `data` before the array proper.
    pub data_offset: u32,
}

/// `std_msgs/msg/Float64MultiArray`: the command type of a ros2_control forward controller.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Float64MultiArray {
    /// Shape of `data`; left empty by forward controllers, which read `data` as flat.
    pub layout: MultiArrayLayout,
    /// The elements, row-major after `layout.data_offset`; one command per controlled joint.
    pub data: Vec<f64>,
}

impl Float64MultiArray {
    /// A flat vector with the empty layout forward controllers expect.
    pub fn from_vec(data: Vec<f64>) -> Self {
        Self {
            layout: MultiArrayLayout::default(),
            data,
        }
    }
}

/// `rosgraph_msgs/msg/Clock`.
///
/// The simulated time, published on `/clock` for nodes with `use_sim_time`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Clock {
    /// Current simulated time.
    pub clock: Time,
}

/// `diagnostic_msgs/msg/KeyValue`.
///
/// One named value of a diagnostic status.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct KeyValue {
    /// What the value is, e.g. `steps`.
    pub key: String,
    /// The value, as text.
    pub value: String,
}

impl KeyValue {
    /// A pair whose value is `value` formatted with [`ToString`].
    pub fn new(key: impl Into<String>, value: impl ToString) -> Self {
        Self {
            key: key.into(),
            value: value.to_string(),
        }
    }
}

/// The `byte` constants of `diagnostic_msgs/msg/DiagnosticStatus`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
#[repr(u8)]
pub enum DiagnosticLevel {
    /// `OK`: the component works as intended.
    Ok = 0,
    /// `WARN`: it works, but something needs attention.
    Warn = 1,
    /// `ERROR`: it does not work.
    Error = 2,
    /// `STALE`: no recent information about it.
    Stale = 3,
}

/// `diagnostic_msgs/msg/DiagnosticStatus`.
///
/// The state of one component.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct DiagnosticStatus {
    /// Severity, a [`DiagnosticLevel`] as `u8` (a `byte` on the wire).
    pub level: u8,
    /// Name of the component the status is about.
    pub name: String,
    /// Human-readable summary of the status.
    pub message: String,
    /// Identifies the hardware the component runs on or drives; may be empty.
    pub hardware_id: String,
    /// Further named values, e.g. counters.
    pub values: Vec<KeyValue>,
}

/// `diagnostic_msgs/msg/DiagnosticArray`.
///
/// Statuses of several components, published on `/diagnostics`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct DiagnosticArray {
    /// `stamp`: time the statuses were taken.
    pub header: Header,
    /// One entry per component.
    pub status: Vec<DiagnosticStatus>,
}

/// `std_srvs/srv/Trigger` request. rosidl gives empty structs this one placeholder byte, and
/// peers expect it on the wire.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct TriggerRequest {
    /// rosidl's placeholder for an empty message; always 0 and ignored by servers.
    pub structure_needs_at_least_one_member: u8,
}

/// `std_srvs/srv/Trigger` response.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TriggerResponse {
    /// Whether the triggered action succeeded.
    pub success: bool,
    /// Informational text, e.g. why it failed.
    pub message: String,
}

/// `std_srvs/srv/SetBool` request.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct SetBoolRequest {
    /// The value to set, e.g. `true` to switch something on.
    pub data: bool,
}

/// `std_srvs/srv/SetBool` response.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct SetBoolResponse {
    /// Whether the value was set.
    pub success: bool,
    /// Informational text, e.g. why it was not set.
    pub message: String,
}
