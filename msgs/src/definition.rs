//! `ros2msg` definition texts, a field parser, and the dependency-inlined schema text MCAP wants.

use std::collections::BTreeSet;

/// A `.msg`/`.srv` text problem, or a type we hold no definition for.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum SchemaError {
    /// [`schema_text`] was asked for a type, or reached a dependency, that this crate ships no
    /// definition text for; holds the fully qualified type name.
    #[error("no definition known for ROS type `{0}`")]
    UnknownType(String),
    /// A non-comment line has fewer than two words, or an array bracket that is unclosed or
    /// holds something other than a size or `<=N` bound.
    #[error("line {line} of `{type_name}` is not `TYPE NAME` or `TYPE NAME=VALUE`: {text:?}")]
    BadLine {
        /// The type whose definition text was being parsed.
        type_name: String,
        /// 1-based line number within that text.
        line: usize,
        /// The offending line as written, comment included.
        text: String,
    },
}

const DEFINITIONS: &[(&str, &str)] = &[
    (
        "builtin_interfaces/msg/Time",
        include_str!("../definitions/builtin_interfaces/msg/Time.msg"),
    ),
    (
        "std_msgs/msg/Header",
        include_str!("../definitions/std_msgs/msg/Header.msg"),
    ),
    (
        "std_msgs/msg/MultiArrayDimension",
        include_str!("../definitions/std_msgs/msg/MultiArrayDimension.msg"),
    ),
    (
        "std_msgs/msg/MultiArrayLayout",
        include_str!("../definitions/std_msgs/msg/MultiArrayLayout.msg"),
    ),
    (
        "std_msgs/msg/Float64MultiArray",
        include_str!("../definitions/std_msgs/msg/Float64MultiArray.msg"),
    ),
    (
        "sensor_msgs/msg/JointState",
        include_str!("../definitions/sensor_msgs/msg/JointState.msg"),
    ),
    (
        "rosgraph_msgs/msg/Clock",
        include_str!("../definitions/rosgraph_msgs/msg/Clock.msg"),
    ),
    (
        "diagnostic_msgs/msg/KeyValue",
        include_str!("../definitions/diagnostic_msgs/msg/KeyValue.msg"),
    ),
    (
        "diagnostic_msgs/msg/DiagnosticStatus",
        include_str!("../definitions/diagnostic_msgs/msg/DiagnosticStatus.msg"),
    ),
    (
        "diagnostic_msgs/msg/DiagnosticArray",
        include_str!("../definitions/diagnostic_msgs/msg/DiagnosticArray.msg"),
    ),
    (
        "std_srvs/srv/Trigger",
        include_str!("../definitions/std_srvs/srv/Trigger.srv"),
    ),
    (
        "std_srvs/srv/SetBool",
        include_str!("../definitions/std_srvs/srv/SetBool.srv"),
    ),
    (
        "lifecycle_msgs/msg/State",
        include_str!("../definitions/lifecycle_msgs/msg/State.msg"),
    ),
    (
        "lifecycle_msgs/msg/Transition",
        include_str!("../definitions/lifecycle_msgs/msg/Transition.msg"),
    ),
    (
        "lifecycle_msgs/msg/TransitionDescription",
        include_str!("../definitions/lifecycle_msgs/msg/TransitionDescription.msg"),
    ),
    (
        "lifecycle_msgs/msg/TransitionEvent",
        include_str!("../definitions/lifecycle_msgs/msg/TransitionEvent.msg"),
    ),
    (
        "lifecycle_msgs/srv/ChangeState",
        include_str!("../definitions/lifecycle_msgs/srv/ChangeState.srv"),
    ),
    (
        "lifecycle_msgs/srv/GetState",
        include_str!("../definitions/lifecycle_msgs/srv/GetState.srv"),
    ),
    (
        "lifecycle_msgs/srv/GetAvailableStates",
        include_str!("../definitions/lifecycle_msgs/srv/GetAvailableStates.srv"),
    ),
    (
        "lifecycle_msgs/srv/GetAvailableTransitions",
        include_str!("../definitions/lifecycle_msgs/srv/GetAvailableTransitions.srv"),
    ),
    (
        "builtin_interfaces/msg/Duration",
        include_str!("../definitions/builtin_interfaces/msg/Duration.msg"),
    ),
    (
        "geometry_msgs/msg/Vector3",
        include_str!("../definitions/geometry_msgs/msg/Vector3.msg"),
    ),
    (
        "geometry_msgs/msg/Point",
        include_str!("../definitions/geometry_msgs/msg/Point.msg"),
    ),
    (
        "geometry_msgs/msg/Quaternion",
        include_str!("../definitions/geometry_msgs/msg/Quaternion.msg"),
    ),
    (
        "geometry_msgs/msg/Pose",
        include_str!("../definitions/geometry_msgs/msg/Pose.msg"),
    ),
    (
        "geometry_msgs/msg/Transform",
        include_str!("../definitions/geometry_msgs/msg/Transform.msg"),
    ),
    (
        "geometry_msgs/msg/TransformStamped",
        include_str!("../definitions/geometry_msgs/msg/TransformStamped.msg"),
    ),
    (
        "tf2_msgs/msg/TFMessage",
        include_str!("../definitions/tf2_msgs/msg/TFMessage.msg"),
    ),
    (
        "std_msgs/msg/ColorRGBA",
        include_str!("../definitions/std_msgs/msg/ColorRGBA.msg"),
    ),
    (
        "sensor_msgs/msg/CompressedImage",
        include_str!("../definitions/sensor_msgs/msg/CompressedImage.msg"),
    ),
    (
        "visualization_msgs/msg/UVCoordinate",
        include_str!("../definitions/visualization_msgs/msg/UVCoordinate.msg"),
    ),
    (
        "visualization_msgs/msg/MeshFile",
        include_str!("../definitions/visualization_msgs/msg/MeshFile.msg"),
    ),
    (
        "visualization_msgs/msg/Marker",
        include_str!("../definitions/visualization_msgs/msg/Marker.msg"),
    ),
    (
        "visualization_msgs/msg/MarkerArray",
        include_str!("../definitions/visualization_msgs/msg/MarkerArray.msg"),
    ),
    (
        "sensor_msgs/msg/Imu",
        include_str!("../definitions/sensor_msgs/msg/Imu.msg"),
    ),
    (
        "sensor_msgs/msg/Joy",
        include_str!("../definitions/sensor_msgs/msg/Joy.msg"),
    ),
    (
        "geometry_msgs/msg/Twist",
        include_str!("../definitions/geometry_msgs/msg/Twist.msg"),
    ),
    (
        "geometry_msgs/msg/TwistStamped",
        include_str!("../definitions/geometry_msgs/msg/TwistStamped.msg"),
    ),
    (
        "geometry_msgs/msg/PointStamped",
        include_str!("../definitions/geometry_msgs/msg/PointStamped.msg"),
    ),
    (
        "geometry_msgs/msg/PoseWithCovariance",
        include_str!("../definitions/geometry_msgs/msg/PoseWithCovariance.msg"),
    ),
    (
        "geometry_msgs/msg/TwistWithCovariance",
        include_str!("../definitions/geometry_msgs/msg/TwistWithCovariance.msg"),
    ),
    (
        "nav_msgs/msg/Odometry",
        include_str!("../definitions/nav_msgs/msg/Odometry.msg"),
    ),
    (
        "trajectory_msgs/msg/JointTrajectoryPoint",
        include_str!("../definitions/trajectory_msgs/msg/JointTrajectoryPoint.msg"),
    ),
    (
        "trajectory_msgs/msg/JointTrajectory",
        include_str!("../definitions/trajectory_msgs/msg/JointTrajectory.msg"),
    ),
    (
        "egtqc_msgs/msg/Observation",
        include_str!("../msg/Observation.msg"),
    ),
    (
        "egtqc_msgs/msg/LearnerStatus",
        include_str!("../msg/LearnerStatus.msg"),
    ),
    (
        "egtqc_msgs/msg/Experience",
        include_str!("../msg/Experience.msg"),
    ),
    (
        "egtqc_msgs/msg/PolicyWeights",
        include_str!("../msg/PolicyWeights.msg"),
    ),
    (
        "egtqc_msgs/srv/GetAction",
        include_str!("../srv/GetAction.srv"),
    ),
];

/// The definition text of a message type (`pkg/msg/Name`), or of one half of a service
/// (`pkg/srv/Name_Request`, `pkg/srv/Name_Response`); `None` if we do not ship it.
pub fn definition(type_name: &str) -> Option<&'static str> {
    if let Some((_, text)) = DEFINITIONS.iter().find(|(name, _)| *name == type_name) {
        return Some(text);
    }
    let (service, half) = if let Some(s) = type_name.strip_suffix("_Request") {
        (s, 0)
    } else {
        (type_name.strip_suffix("_Response")?, 1)
    };
    let (_, text) = DEFINITIONS.iter().find(|(name, _)| *name == service)?;
    let mut parts = text.splitn(2, "\n---\n");
    let request = parts.next().unwrap_or("");
    // A request with no fields leaves the separator on the first line.
    let (request, response) = match request.strip_prefix("---\n") {
        Some(response) => ("", response),
        None => (request, parts.next().unwrap_or("")),
    };
    Some(if half == 0 { request } else { response })
}

/// The type of one field.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FieldType {
    /// A primitive (`float64`, `string`, `byte`, ...) or a fully qualified `pkg/msg/Name`.
    pub base: String,
    /// `None`: a scalar; `Some(None)`: an unbounded or bounded sequence; `Some(Some(n))`: a
    /// fixed-size array of n.
    pub array: Option<Option<usize>>,
}

impl FieldType {
    /// Whether the base type is a built-in primitive rather than a nested message, i.e. has no
    /// definition of its own to inline into a schema.
    pub fn is_primitive(&self) -> bool {
        is_primitive(&self.base)
    }
}

/// One field (constants are skipped: they take no bytes on the wire).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Field {
    /// The field name as written, e.g. `header`; it never reaches the wire (CDR is positional).
    pub name: String,
    /// The field's type, with the package of message types resolved.
    pub ty: FieldType,
}

const PRIMITIVES: &[&str] = &[
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32",
    "uint32", "int64", "uint64", "string", "wstring",
];

fn is_primitive(base: &str) -> bool {
    PRIMITIVES.contains(&base)
}

/// Parses the fields of `text`, the definition of `type_name` (whose package resolves
/// unqualified names). Comments, blank lines and constants are skipped; default values kept out.
///
/// # Errors
/// [`SchemaError::BadLine`] for a line that is not a field or constant.
pub fn parse_fields(type_name: &str, text: &str) -> Result<Vec<Field>, SchemaError> {
    let package = type_name.split('/').next().unwrap_or("");
    let mut fields = Vec::new();
    for (index, raw) in text.lines().enumerate() {
        let line = raw.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let bad = || SchemaError::BadLine {
            type_name: type_name.to_string(),
            line: index + 1,
            text: raw.to_string(),
        };
        let mut words = line.split_whitespace();
        let (Some(ty), Some(rest)) = (words.next(), words.next()) else {
            return Err(bad());
        };
        if rest.contains('=') || words.clone().next().is_some_and(|w| w.starts_with('=')) {
            continue; // a constant
        }
        let (base, array) = match ty.find('[') {
            None => (ty, None),
            Some(open) => {
                let inner = ty[open + 1..].strip_suffix(']').ok_or_else(bad)?;
                let array = if inner.is_empty() || inner.starts_with("<=") {
                    Some(None)
                } else {
                    Some(Some(inner.parse::<usize>().map_err(|_| bad())?))
                };
                (&ty[..open], array)
            }
        };
        // Bounded strings (`string<=10`) are strings on the wire.
        let base = base.split("<=").next().unwrap_or(base);
        let base = if is_primitive(base) {
            base.to_string()
        } else if base == "Header" {
            "std_msgs/msg/Header".to_string()
        } else {
            match base.split_once('/') {
                Some((pkg, name)) => format!("{pkg}/msg/{}", name.trim_start_matches("msg/")),
                None => format!("{package}/msg/{base}"),
            }
        };
        fields.push(Field {
            name: rest.to_string(),
            ty: FieldType { base, array },
        });
    }
    Ok(fields)
}

/// The `ros2msg` schema text of `type_name` with every dependency inlined after a
/// `=====` separator line and `MSG: pkg/Name`, as rosbag2 writes it.
///
/// # Errors
/// [`SchemaError::UnknownType`] when the type or one of its dependencies is not shipped.
pub fn schema_text(type_name: &str) -> Result<String, SchemaError> {
    let main = definition(type_name).ok_or_else(|| SchemaError::UnknownType(type_name.into()))?;
    let mut out = main.trim_end().to_string();
    out.push('\n');
    let mut seen = BTreeSet::new();
    let mut queue = dependencies(type_name, main)?;
    while let Some(dep) = queue.first().cloned() {
        queue.remove(0);
        if !seen.insert(dep.clone()) {
            continue;
        }
        let text = definition(&dep).ok_or_else(|| SchemaError::UnknownType(dep.clone()))?;
        out.push_str(&"=".repeat(80));
        out.push_str("\nMSG: ");
        out.push_str(&dep.replacen("/msg/", "/", 1));
        out.push('\n');
        out.push_str(text.trim_end());
        out.push('\n');
        queue.extend(dependencies(&dep, text)?);
    }
    Ok(out)
}

fn dependencies(type_name: &str, text: &str) -> Result<Vec<String>, SchemaError> {
    Ok(parse_fields(type_name, text)?
        .into_iter()
        .filter(|f| !f.ty.is_primitive())
        .map(|f| f.ty.base)
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn service_halves_split_on_the_separator() {
        assert_eq!(definition("std_srvs/srv/Trigger_Request"), Some(""));
        assert_eq!(
            definition("std_srvs/srv/Trigger_Response"),
            Some("bool success\nstring message\n")
        );
        assert_eq!(
            definition("std_srvs/srv/SetBool_Request"),
            Some("bool data")
        );
        assert!(definition("egtqc_msgs/srv/GetAction_Response")
            .unwrap()
            .contains("return_atoms"));
        assert_eq!(definition("nope/msg/Nope"), None);
    }

    #[test]
    fn fields_resolve_packages_arrays_and_skip_constants() {
        let text = definition("diagnostic_msgs/msg/DiagnosticStatus").unwrap();
        let fields = parse_fields("diagnostic_msgs/msg/DiagnosticStatus", text).unwrap();
        let names: Vec<_> = fields.iter().map(|f| f.name.as_str()).collect();
        assert_eq!(names, ["level", "name", "message", "hardware_id", "values"]);
        assert_eq!(fields[4].ty.base, "diagnostic_msgs/msg/KeyValue");
        assert_eq!(fields[4].ty.array, Some(None));
        let fixed = parse_fields("a/msg/B", "float64[9] covariance\nstring<=8 s\n").unwrap();
        assert_eq!(fixed[0].ty.array, Some(Some(9)));
        assert_eq!(fixed[1].ty.base, "string");
        assert!(matches!(
            parse_fields("a/msg/B", "float64\n"),
            Err(SchemaError::BadLine { line: 1, .. })
        ));
    }

    #[test]
    fn schema_text_inlines_each_dependency_once() {
        let text = schema_text("diagnostic_msgs/msg/DiagnosticArray").unwrap();
        for dep in [
            "std_msgs/Header",
            "builtin_interfaces/Time",
            "diagnostic_msgs/DiagnosticStatus",
            "diagnostic_msgs/KeyValue",
        ] {
            assert_eq!(
                text.matches(&format!("MSG: {dep}\n")).count(),
                1,
                "{dep} in\n{text}"
            );
        }
        assert!(text.starts_with("std_msgs/Header header\n"));
        assert_eq!(
            schema_text("x/msg/Y"),
            Err(SchemaError::UnknownType("x/msg/Y".into()))
        );
    }
}
