//! The messages egtqc puts on the wire, as Rust types whose serde layout is their CDR layout.
//!
//! Field order and types follow the `.msg`/`.srv` text exactly: CDR has no field names, so a
//! reordered field silently corrupts every peer. `tests/drift.rs` parses the interface files
//! and checks each Rust type against them, so the two cannot drift apart.
//!
//! [`definition`] and [`schema_text`] give the `ros2msg` text of every type, which MCAP
//! schemas need with all dependencies inlined.

mod definition;
mod egtqc;
mod standard;

pub use definition::{definition, parse_fields, schema_text, Field, FieldType, SchemaError};
pub use egtqc::{
    Experience, GetActionRequest, GetActionResponse, LearnerStatus, Observation, PolicyWeights,
};
pub use standard::{
    Clock, DiagnosticArray, DiagnosticLevel, DiagnosticStatus, Float64MultiArray, Header,
    JointState, KeyValue, MultiArrayDimension, MultiArrayLayout, SetBoolRequest, SetBoolResponse,
    Time, TriggerRequest, TriggerResponse,
};

/// A type with a ROS 2 name, serialisable as CDR through serde.
pub trait RosType: serde::Serialize + serde::de::DeserializeOwned + Clone + Send + 'static {
    /// Fully qualified name, e.g. `sensor_msgs/msg/JointState`.
    const TYPE_NAME: &'static str;
}

/// `(package, name)` of a service, for `ServiceTypeName::new`.
pub trait RosService {
    /// The request half (`pkg/srv/Name_Request`), sent by the client.
    type Request: RosType;
    /// The response half (`pkg/srv/Name_Response`), sent back by the server.
    type Response: RosType;
    /// Fully qualified name, e.g. `egtqc_msgs/srv/GetAction`.
    const TYPE_NAME: &'static str;
}

/// Service marker types.
pub mod srv {
    use super::*;

    /// `egtqc_msgs/srv/GetAction`.
    pub struct GetAction;
    impl RosService for GetAction {
        type Request = GetActionRequest;
        type Response = GetActionResponse;
        const TYPE_NAME: &'static str = "egtqc_msgs/srv/GetAction";
    }

    /// `std_srvs/srv/Trigger`.
    pub struct Trigger;
    impl RosService for Trigger {
        type Request = TriggerRequest;
        type Response = TriggerResponse;
        const TYPE_NAME: &'static str = "std_srvs/srv/Trigger";
    }

    /// `std_srvs/srv/SetBool`.
    pub struct SetBool;
    impl RosService for SetBool {
        type Request = SetBoolRequest;
        type Response = SetBoolResponse;
        const TYPE_NAME: &'static str = "std_srvs/srv/SetBool";
    }
}

/// Splits `pkg/msg/Name` (or `pkg/srv/Name`) into `(pkg, Name)`.
pub fn split_type_name(full: &str) -> Option<(&str, &str)> {
    let mut parts = full.split('/');
    match (parts.next(), parts.next(), parts.next(), parts.next()) {
        (Some(pkg), Some("msg" | "srv"), Some(name), None)
            if !pkg.is_empty() && !name.is_empty() =>
        {
            Some((pkg, name))
        }
        _ => None,
    }
}

macro_rules! ros_types {
    ($($ty:ty => $name:literal),* $(,)?) => {
        $(
            impl RosType for $ty {
                const TYPE_NAME: &'static str = $name;
            }
            #[cfg(feature = "ros2")]
            impl ros2_client::Message for $ty {}
        )*
    };
}

ros_types! {
    Time => "builtin_interfaces/msg/Time",
    Header => "std_msgs/msg/Header",
    JointState => "sensor_msgs/msg/JointState",
    MultiArrayDimension => "std_msgs/msg/MultiArrayDimension",
    MultiArrayLayout => "std_msgs/msg/MultiArrayLayout",
    Float64MultiArray => "std_msgs/msg/Float64MultiArray",
    Clock => "rosgraph_msgs/msg/Clock",
    KeyValue => "diagnostic_msgs/msg/KeyValue",
    DiagnosticStatus => "diagnostic_msgs/msg/DiagnosticStatus",
    DiagnosticArray => "diagnostic_msgs/msg/DiagnosticArray",
    TriggerRequest => "std_srvs/srv/Trigger_Request",
    TriggerResponse => "std_srvs/srv/Trigger_Response",
    SetBoolRequest => "std_srvs/srv/SetBool_Request",
    SetBoolResponse => "std_srvs/srv/SetBool_Response",
    Observation => "egtqc_msgs/msg/Observation",
    LearnerStatus => "egtqc_msgs/msg/LearnerStatus",
    Experience => "egtqc_msgs/msg/Experience",
    PolicyWeights => "egtqc_msgs/msg/PolicyWeights",
    GetActionRequest => "egtqc_msgs/srv/GetAction_Request",
    GetActionResponse => "egtqc_msgs/srv/GetAction_Response",
}

// Declared after `ros_types!` (macro_rules are in scope only below their definition), so the
// module lists its own types.
pub mod lifecycle;
pub mod robot;
pub mod scene;
