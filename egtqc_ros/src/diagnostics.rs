//! `diagnostic_msgs/DiagnosticArray` for `/diagnostics`, the topic rqt_robot_monitor and
//! diagnostic aggregators read.

use egtqc_msgs::{DiagnosticArray, DiagnosticLevel, DiagnosticStatus, Header, KeyValue, Time};

/// One status entry under the node's name.
pub fn status(
    level: DiagnosticLevel,
    name: &str,
    message: impl Into<String>,
    hardware_id: &str,
    values: Vec<KeyValue>,
) -> DiagnosticStatus {
    DiagnosticStatus {
        level: level as u8,
        name: name.to_string(),
        message: message.into(),
        hardware_id: hardware_id.to_string(),
        values,
    }
}

/// An array stamped now (wall time).
pub fn array(status: Vec<DiagnosticStatus>) -> DiagnosticArray {
    array_at(Time::now(), status)
}

/// An array stamped `stamp` (the node's clock, simulated time included).
pub fn array_at(stamp: Time, status: Vec<DiagnosticStatus>) -> DiagnosticArray {
    DiagnosticArray {
        header: Header::new(stamp, ""),
        status,
    }
}
