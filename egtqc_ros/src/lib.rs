//! The ROS 2 plumbing both egtqc nodes share, on top of `ros2-client` (RustDDS).
//!
//! - [`context`]: the DDS participant, bound to loopback unless the user opens other
//!   interfaces, on the domain of `ROS_DOMAIN_ID`;
//! - [`node`]: a node whose names follow ROS rules (`~/private`, relative, absolute,
//!   remapped), with typed publishers, subscriptions and servers for [`egtqc_msgs`] types;
//! - [`qos`]: the profiles the topics use;
//! - [`params`]: typed access to declared parameters that `ros2 param` can change;
//! - [`diagnostics`]: `diagnostic_msgs/DiagnosticArray` building;
//! - [`stop`]: SIGINT/SIGTERM and `--duration` as one stop condition.

pub mod cli;
pub mod context;
pub mod diagnostics;
pub mod node;
pub mod params;
pub mod qos;
pub mod setup;
pub mod stop;
pub mod throttle;
pub mod topics;

pub use context::{domain_id_from_env, open_context, Network};
pub use node::{NodeSetup, RosNode};
pub use setup::node_setup;
pub use stop::Stop;
pub use throttle::Throttle;

/// Errors of setting up ROS 2 entities.
#[derive(Debug, thiserror::Error)]
pub enum RosError {
    #[error("ROS_DOMAIN_ID={value:?} is not a domain id (an integer 0..=232)")]
    DomainId { value: String },
    #[error(
        "`{0}` is not a network choice: use `loopback`, `all`, or comma-separated IP addresses"
    )]
    Network(String),
    #[error("cannot create the DDS participant: {0}")]
    Participant(String),
    #[error("invalid ROS name `{name}`: {reason}")]
    Name { name: String, reason: String },
    #[error("`{0}` is not a fully qualified ROS type name like pkg/msg/Name")]
    TypeName(String),
    #[error("cannot create {what}: {source}")]
    Create {
        what: String,
        #[source]
        source: ros2_client::CreateError,
    },
    #[error("cannot create node `{name}`: {message}")]
    Node { name: String, message: String },
    #[error("{0}")]
    Argument(String),
    #[error("bad parameter: {0}")]
    Param(String),
    #[error("cannot install the signal handler: {0}")]
    Signal(#[from] std::io::Error),
}
