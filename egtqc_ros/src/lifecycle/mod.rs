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

pub use machine::{ids, Callbacks, Machine, Outcome, State};
pub use report::LifecycleReport;
pub use services::LifecycleServer;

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
