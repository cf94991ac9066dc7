//! The ROS 2 plumbing both egtqc nodes share, on top of `ros2-client` (RustDDS).
//!
//! - [`context`]: the DDS participant, bound to loopback unless the user opens other
//!   interfaces, on the domain of `ROS_DOMAIN_ID`;
//! - [`node`]: a node whose names follow ROS rules (`~/private`, relative, absolute,
//!   remapped), with typed publishers, subscriptions and servers for [`egtqc_msgs`] types;
//! - [`qos`]: the profiles the topics use;
//! - [`endpoints`]: each node's topics and services as one typed list, and what a node
//!   created, so that a test holds the list to the node;
//! - [`params`]: typed access to declared parameters that `ros2 param` can change;
//! - [`clock`]: the node's clock, wall or simulated (`use_sim_time`, fed by `/clock`);
//! - [`diagnostics`]: `diagnostic_msgs/DiagnosticArray` building;
//! - [`lifecycle`]: managed nodes (rcl_lifecycle's state machine, the `lifecycle_msgs`
//!   services and `~/transition_event`);
//! - [`recording`]: the session bag of `--record DIR`, over `egtqc_bag`'s recorder;
//! - [`security`]: DDS Security from `ROS_SECURITY_*` (SROS2 keystores), feature `security`;
//! - [`stop`]: SIGINT/SIGTERM and `--duration` as one stop condition;
//! - [`cli`], [`setup`], [`topics`], [`throttle`]: the flags, `--ros-args`, names and
//!   rate-limited logging both nodes share.

#![warn(missing_docs)]

pub mod cli;
pub mod clock;
pub mod context;
pub mod diagnostics;
pub mod endpoints;
pub mod lifecycle;
pub mod node;
pub mod params;
pub mod qos;
pub mod recording;
pub mod security;
pub mod setup;
pub mod stop;
pub mod throttle;
pub mod topics;

pub use context::{domain_id_from_env, open_context, open_context_in, Network};
pub use node::{NodeSetup, ParamChange, RosNode};
pub use recording::{BagTopic, Recording, RecordingError};
pub use setup::{node_setup, node_setup_claiming};
pub use stop::Stop;
pub use throttle::Throttle;

/// `error` and what caused it, as one line: `cannot create /x: permission denied`.
///
/// Errors in this workspace print only their own message and return their cause from
/// [`std::error::Error::source`] (the Rust API guidelines' rule, so that anyhow's `{:#}` and
/// tracing print each cause once). A node's log line, service reply or status text is where
/// the whole chain is wanted, and this writes it. A cause whose text the message already
/// ends with (a foreign error that prints its own source) is not repeated.
pub fn with_causes(error: &dyn std::error::Error) -> String {
    let mut text = error.to_string();
    let mut source = error.source();
    while let Some(cause) = source {
        let cause_text = cause.to_string();
        if !text.ends_with(&cause_text) {
            text.push_str(": ");
            text.push_str(&cause_text);
        }
        source = cause.source();
    }
    text
}

/// Errors of setting up ROS 2 entities.
#[derive(Debug, thiserror::Error)]
pub enum RosError {
    /// `ROS_DOMAIN_ID` is not a domain id.
    #[error("ROS_DOMAIN_ID={value:?} is not a domain id (an integer 0..=232)")]
    DomainId {
        /// The variable's value.
        value: String,
    },
    /// `--network` is not a network choice.
    #[error(
        "`{0}` is not a network choice: use `loopback`, `all`, or comma-separated IP addresses"
    )]
    Network(String),
    /// DDS Security was asked for (`ROS_SECURITY_*`) and cannot be had as asked.
    #[error(transparent)]
    Security(#[from] security::SecurityError),
    /// RustDDS could not create the participant.
    #[error("cannot create the DDS participant: {0}")]
    Participant(String),
    /// A name ROS would reject.
    #[error("invalid ROS name `{name}`: {reason}")]
    Name {
        /// The name as given.
        name: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A message or service type name that is not `pkg/msg/Name`.
    #[error("`{0}` is not a fully qualified ROS type name like pkg/msg/Name")]
    TypeName(String),
    /// ros2-client refused to create an entity.
    #[error("cannot create {what}")]
    Create {
        /// The entity (topic or service name).
        what: String,
        /// ros2-client's reason.
        #[source]
        source: ros2_client::CreateError,
    },
    /// ros2-client refused to create the node.
    #[error("cannot create node `{name}`: {message}")]
    Node {
        /// Fully qualified node name.
        name: String,
        /// ros2-client's reason.
        message: String,
    },
    /// A bad command-line argument.
    #[error("{0}")]
    Argument(String),
    /// A parameter override or value that does not fit its declaration.
    #[error("bad parameter: {0}")]
    Param(String),
    /// SIGINT/SIGTERM handlers could not be registered.
    #[error("cannot install the signal handler")]
    Signal(#[from] std::io::Error),
    /// A thread could not be started.
    #[error("cannot start {what}")]
    Thread {
        /// Which thread.
        what: &'static str,
        /// The operating system's reason.
        #[source]
        source: std::io::Error,
    },
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn with_causes_prints_the_chain_once() {
        let io = std::io::Error::other("disk full");
        let e = RosError::Thread {
            what: "the learner",
            source: io,
        };
        assert_eq!(with_causes(&e), "cannot start the learner: disk full");
        // A cause the message already ends with (a foreign error printing its own source).
        #[derive(Debug, thiserror::Error)]
        #[error("outer: disk full")]
        struct Repeats(#[source] std::io::Error);
        let e = Repeats(std::io::Error::other("disk full"));
        assert_eq!(with_causes(&e), "outer: disk full");
    }
}
