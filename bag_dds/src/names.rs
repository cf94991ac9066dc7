//! ROS 2 ↔ DDS names, as rmw maps them: topic `/a/b` is DDS topic `rt/a/b`, type
//! `pkg/msg/Name` is DDS type `pkg::msg::dds_::Name_`. Bags store the ROS forms; the wire
//! uses the DDS forms.

/// The ROS topic of a DDS topic name, or `None` for DDS topics that are not ROS topics
/// (services `rq/`/`rr/`, `ros_discovery_info`, plain DDS).
pub fn ros_topic(dds_name: &str) -> Option<String> {
    dds_name
        .strip_prefix("rt/")
        .filter(|rest| !rest.is_empty())
        .map(|rest| format!("/{rest}"))
}

/// A topic as the user typed it, made absolute (`chatter` → `/chatter`), as `ros2 bag record`
/// resolves names against the root namespace.
pub fn absolute_topic(name: &str) -> String {
    let trimmed = name.trim();
    if trimmed.starts_with('/') {
        trimmed.to_string()
    } else {
        format!("/{trimmed}")
    }
}

/// The DDS topic name of an absolute ROS topic.
pub fn dds_topic(ros_name: &str) -> String {
    format!("rt/{}", ros_name.trim_start_matches('/'))
}

/// The ROS type of a DDS type name (`pkg::msg::dds_::Name_` → `pkg/msg/Name`), or `None`
/// when it is not in rmw's form.
pub fn ros_type(dds_type: &str) -> Option<String> {
    let mut parts = dds_type.split("::");
    let (pkg, kind, dds, name) = (parts.next()?, parts.next()?, parts.next()?, parts.next()?);
    if parts.next().is_some() || dds != "dds_" || pkg.is_empty() || kind.is_empty() {
        return None;
    }
    let name = name.strip_suffix('_').filter(|n| !n.is_empty())?;
    Some(format!("{pkg}/{kind}/{name}"))
}

/// The DDS type name of a ROS type (`pkg/msg/Name` → `pkg::msg::dds_::Name_`), or `None` for
/// a name that is not `pkg/kind/Name`.
pub fn dds_type(ros_type: &str) -> Option<String> {
    let mut parts = ros_type.split('/');
    let (pkg, kind, name) = (parts.next()?, parts.next()?, parts.next()?);
    if parts.next().is_some() || [pkg, kind, name].iter().any(|p| p.is_empty()) {
        return None;
    }
    Some(format!("{pkg}::{kind}::dds_::{name}_"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn topics_map_both_ways() {
        assert_eq!(ros_topic("rt/egtqc/obs").as_deref(), Some("/egtqc/obs"));
        assert_eq!(ros_topic("rq/add_intsRequest"), None);
        assert_eq!(ros_topic("ros_discovery_info"), None);
        assert_eq!(ros_topic("rt/"), None);
        assert_eq!(dds_topic("/egtqc/obs"), "rt/egtqc/obs");
        assert_eq!(absolute_topic("chatter"), "/chatter");
        assert_eq!(absolute_topic("/a/b"), "/a/b");
    }

    #[test]
    fn types_map_both_ways() {
        let dds = "std_msgs::msg::dds_::Float64MultiArray_";
        let ros = "std_msgs/msg/Float64MultiArray";
        assert_eq!(ros_type(dds).as_deref(), Some(ros));
        assert_eq!(dds_type(ros).as_deref(), Some(dds));
        assert_eq!(ros_type("Float64MultiArray"), None);
        assert_eq!(ros_type("a::msg::x::Name_"), None);
        assert_eq!(ros_type("a::msg::dds_::_"), None);
        assert_eq!(dds_type("std_msgs/Float64"), None);
    }
}
