//! The topics and services of each node as one typed list ([`Endpoint`]), and what a
//! [`crate::RosNode`] actually created ([`Created`]).
//!
//! Each node crate lists its endpoints (`egtqc_node::node::ENDPOINTS`,
//! `sim_bridge::node::ENDPOINTS`, the lifecycle's [`crate::lifecycle::ENDPOINTS`]) with the
//! names, message types and QoS functions its shell creates them with. The book's reference
//! page (`docs/book/src/reference/topics.md`) is generated from those lists, and each node's
//! tests create its shell on DDS and compare what it created ([`crate::RosNode::created`])
//! with its list ([`check_created`]), so the list cannot drift from the node.

use ros2_client::qos::{Durability, History, Reliability};
use ros2_client::QosProfile;

/// What a node does on an endpoint.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Role {
    /// It publishes the topic.
    Publishes,
    /// It subscribes to the topic.
    Subscribes,
    /// It serves the service.
    Serves,
    /// It calls the service (a client).
    Calls,
}

impl Role {
    /// How the reference page says it.
    pub fn describe(self) -> &'static str {
        match self {
            Role::Publishes => "publishes",
            Role::Subscribes => "subscribes",
            Role::Serves => "serves",
            Role::Calls => "calls",
        }
    }
}

/// One topic or service of a node, as its shell creates it.
#[derive(Clone, Copy, Debug)]
pub struct Endpoint {
    /// Publisher, subscription or server.
    pub role: Role,
    /// The name as the node passes it (`~/status` is private: `/<node>/status`); a name in
    /// `<…>` stands for names a robot file or the task gives.
    pub name: &'static str,
    /// The ROS type (`std_msgs/msg/Float64MultiArray`, `std_srvs/srv/Trigger`).
    pub type_name: &'static str,
    /// The QoS it is created with.
    pub qos: fn() -> QosProfile,
    /// The history in words where its depth depends on the session (`qos` then gives the
    /// rest of the profile, and [`check_created`] leaves the depth alone).
    pub history: Option<&'static str>,
    /// When the node creates it (empty: always).
    pub when: &'static str,
    /// What goes over it.
    pub doc: &'static str,
}

impl Endpoint {
    /// An endpoint whose history is the QoS function's own (most of them).
    pub const fn new(
        role: Role,
        name: &'static str,
        type_name: &'static str,
        qos: fn() -> QosProfile,
        when: &'static str,
        doc: &'static str,
    ) -> Self {
        Self {
            role,
            name,
            type_name,
            qos,
            history: None,
            when,
            doc,
        }
    }
}

/// An entity a [`crate::RosNode`] created.
#[derive(Clone, Debug, PartialEq)]
pub struct Created {
    /// Publisher, subscription or server.
    pub role: Role,
    /// The name as passed to the node (before resolution and remaps).
    pub name: String,
    /// Its ROS type.
    pub type_name: &'static str,
    /// Its QoS.
    pub qos: QosProfile,
}

/// `reliable`, `best effort`.
pub fn reliability(qos: &QosProfile) -> &'static str {
    match qos.reliability {
        Reliability::BestEffort => "best effort",
        Reliability::Reliable { .. } => "reliable",
    }
}

/// `volatile`, `transient local`.
pub fn durability(qos: &QosProfile) -> &'static str {
    match qos.durability {
        Durability::Volatile => "volatile",
        Durability::TransientLocal => "transient local",
    }
}

/// `keep last 10`, `keep all`.
pub fn history(qos: &QosProfile) -> String {
    match qos.history {
        History::KeepLast { depth } => format!("keep last {depth}"),
        History::KeepAll => "keep all".into(),
    }
}

/// Equal profiles; with `depth: false`, equal but for the history depth.
fn same_qos(a: &QosProfile, b: &QosProfile, depth: bool) -> bool {
    let mut a = a.clone();
    if !depth {
        a.history = b.history;
    }
    a == *b
}

/// Checks that `created` holds exactly the endpoints of `list` whose `when` is in `active`
/// (`""` for the unconditional ones), with their names, types and QoS.
///
/// # Errors
/// Every difference, one per line.
pub fn check_created(
    created: &[Created],
    list: &[Endpoint],
    active: &[&str],
) -> Result<(), String> {
    let mut problems = Vec::new();
    let expected: Vec<&Endpoint> = list.iter().filter(|e| active.contains(&e.when)).collect();
    for e in &expected {
        let found = created
            .iter()
            .find(|c| c.role == e.role && c.name == e.name);
        match found {
            None => problems.push(format!(
                "{} {} is listed but not created",
                e.role.describe(),
                e.name
            )),
            Some(c) if c.type_name != e.type_name => problems.push(format!(
                "{}: created as {}, listed as {}",
                e.name, c.type_name, e.type_name
            )),
            Some(c) if !same_qos(&c.qos, &(e.qos)(), e.history.is_none()) => {
                problems.push(format!(
                    "{}: created with {:?}, listed with {:?}",
                    e.name,
                    c.qos,
                    (e.qos)()
                ))
            }
            Some(_) => {}
        }
    }
    for c in created {
        if !expected
            .iter()
            .any(|e| e.role == c.role && e.name == c.name)
        {
            problems.push(format!(
                "{} {} ({}) is created but not listed",
                c.role.describe(),
                c.name,
                c.type_name
            ));
        }
    }
    if problems.is_empty() {
        Ok(())
    } else {
        Err(problems.join("\n"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::qos::{default_profile, latched_profile};

    const LIST: [Endpoint; 2] = [
        Endpoint {
            role: Role::Publishes,
            name: "/a",
            type_name: "std_msgs/msg/Float64MultiArray",
            qos: default_profile,
            history: None,
            when: "",
            doc: "",
        },
        Endpoint {
            role: Role::Serves,
            name: "~/b",
            type_name: "std_srvs/srv/Trigger",
            qos: latched_profile,
            history: Some("keep last (one version)"),
            when: "sometimes",
            doc: "",
        },
    ];

    fn created(name: &str, type_name: &'static str, qos: QosProfile) -> Created {
        Created {
            role: if name == "/a" {
                Role::Publishes
            } else {
                Role::Serves
            },
            name: name.into(),
            type_name,
            qos,
        }
    }

    #[test]
    fn every_difference_between_list_and_node_is_named() {
        let a = created("/a", "std_msgs/msg/Float64MultiArray", default_profile());
        assert_eq!(
            check_created(std::slice::from_ref(&a), &LIST, &[""]),
            Ok(())
        );
        // A conditional endpoint counts only when its condition is active.
        let err = check_created(std::slice::from_ref(&a), &LIST, &["", "sometimes"]);
        assert!(err.unwrap_err().contains("~/b is listed but not created"));
        // Its depth is free (`history` says it in words), the rest of its QoS is not.
        let deep = latched_profile().history(ros2_client::qos::History::KeepLast { depth: 7 });
        let b = created("~/b", "std_srvs/srv/Trigger", deep);
        assert_eq!(
            check_created(&[a.clone(), b], &LIST, &["", "sometimes"]),
            Ok(())
        );
        let wrong = created("/a", "std_msgs/msg/Float64MultiArray", latched_profile());
        assert!(check_created(&[wrong], &LIST, &[""])
            .unwrap_err()
            .contains("created with"));
        let typed = created("/a", "std_msgs/msg/String", default_profile());
        assert!(check_created(&[typed], &LIST, &[""])
            .unwrap_err()
            .contains("listed as"));
        let extra = created("/c", "x/msg/Y", default_profile());
        assert!(check_created(&[a, extra], &LIST, &[""])
            .unwrap_err()
            .contains("/c (x/msg/Y) is created but not listed"));
        assert_eq!(history(&default_profile()), "keep last 10");
        assert_eq!(durability(&latched_profile()), "transient local");
        assert_eq!(
            reliability(&default_profile().reliability_best_effort()),
            "best effort"
        );
    }
}
