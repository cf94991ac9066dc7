//! Managed (lifecycle) nodes: rcl_lifecycle's state machine and the standard
//! `lifecycle_msgs` interface, shared by both egtqc nodes.
//!
//! - [`machine`]: states, transitions, the graph and how a change runs the node's
//!   [`Callbacks`], without I/O;
//! - [`services`]: `~/change_state`, `~/get_state`, `~/get_available_states`,
//!   `~/get_available_transitions`, `~/get_transition_graph` and `~/transition_event`;
//! - [`report`]: the `/diagnostics` entry of a node that is not active, naming the state
//!   and the last failed transition.
//!
//! A node starts in `unconfigured`; with the `autostart` parameter (default true) it
//! configures and activates itself at once, so plain launch files need no lifecycle manager.

pub mod machine;
pub mod report;
pub mod services;

use crate::endpoints::{Endpoint, Role};

pub use machine::{ids, Callbacks, Machine, Outcome, State};
pub use report::LifecycleReport;
pub use services::LifecycleServer;

/// The lifecycle's services and event topic, as [`LifecycleServer::create`] makes them on
/// every managed node (see [`crate::endpoints`]).
pub const ENDPOINTS: [Endpoint; 6] = {
    use egtqc_msgs::lifecycle::srv::{
        ChangeState, GetAvailableStates, GetAvailableTransitions, GetState,
    };
    use egtqc_msgs::lifecycle::TransitionEvent;
    use egtqc_msgs::{RosService, RosType};
    const fn serves(name: &'static str, type_name: &'static str, doc: &'static str) -> Endpoint {
        Endpoint {
            role: Role::Serves,
            name,
            type_name,
            qos: services::qos,
            history: None,
            when: "",
            doc,
        }
    }
    [
        serves(
            "~/change_state",
            ChangeState::TYPE_NAME,
            "Request a transition (`ros2 lifecycle set`).",
        ),
        serves("~/get_state", GetState::TYPE_NAME, "The current state."),
        serves(
            "~/get_available_states",
            GetAvailableStates::TYPE_NAME,
            "Every state of the machine.",
        ),
        serves(
            "~/get_available_transitions",
            GetAvailableTransitions::TYPE_NAME,
            "The transitions from the current state.",
        ),
        serves(
            "~/get_transition_graph",
            GetAvailableTransitions::TYPE_NAME,
            "Every transition of the machine.",
        ),
        Endpoint {
            role: Role::Publishes,
            name: "~/transition_event",
            type_name: TransitionEvent::TYPE_NAME,
            qos: services::qos,
            history: None,
            when: "",
            doc: "One event per state change.",
        },
    ]
};

/// The `autostart` parameter's name.
pub const AUTOSTART: &str = "autostart";

/// Runs `configure` then `activate` on `server` (the `autostart` path); stops at the first
/// that fails and returns whether both succeeded.
pub fn autostart(
    server: &mut LifecycleServer,
    callbacks: &mut impl Callbacks,
    stamp: impl Fn() -> u64,
) -> bool {
    server.trigger(ids::CONFIGURE, callbacks, &stamp)
        && server.trigger(ids::ACTIVATE, callbacks, &stamp)
}
