//! `lifecycle_msgs`: the messages and services of a ROS 2 managed (lifecycle) node, as
//! `ros2 lifecycle`, launch's `LifecycleNode` and nav2's lifecycle manager speak them.
//!
//! Only the wire types live here; the state machine (which ids and labels exist, which
//! transitions are allowed) is `egtqc_ros::lifecycle`. The texts the drift test checks
//! these against are the Kilted files, copied verbatim into `definitions/lifecycle_msgs/`.

use serde::{Deserialize, Serialize};

use crate::{RosService, RosType};

/// `lifecycle_msgs/msg/State`: a state of the machine, e.g. `{3, "active"}`.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct State {
    /// One of the `PRIMARY_STATE_*` / `TRANSITION_STATE_*` ids.
    pub id: u8,
    /// Its text label, e.g. `unconfigured`.
    pub label: String,
}

/// `lifecycle_msgs/msg/Transition`: a transition by id and label, e.g. `{1, "configure"}`.
///
/// In a `change_state` request a non-empty label takes precedence over the id (rclcpp's
/// rule: `ros2 service call` leaves the id 0 when only the label is given).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Transition {
    /// One of the `TRANSITION_*` ids.
    pub id: u8,
    /// Its text label, e.g. `configure`, `shutdown`, `transition_success`.
    pub label: String,
}

/// `lifecycle_msgs/msg/TransitionDescription`: one edge of the state machine.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct TransitionDescription {
    /// The transition.
    pub transition: Transition,
    /// The state it starts from.
    pub start_state: State,
    /// The state it leads to.
    pub goal_state: State,
}

/// `lifecycle_msgs/msg/TransitionEvent`, published on `~/transition_event` for every state
/// change (the requested one and the one its callback's outcome leads to).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct TransitionEvent {
    /// When it happened, nanoseconds on the node's clock.
    pub timestamp: u64,
    /// The transition taken.
    pub transition: Transition,
    /// The state before.
    pub start_state: State,
    /// The state after.
    pub goal_state: State,
}

/// `lifecycle_msgs/srv/ChangeState` request.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ChangeStateRequest {
    /// The requested transition (by label if the label is non-empty, else by id).
    pub transition: Transition,
}

/// `lifecycle_msgs/srv/ChangeState` response.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ChangeStateResponse {
    /// Whether the transition ran and its callback succeeded.
    pub success: bool,
}

/// `lifecycle_msgs/srv/GetState` request: an empty struct, which rosidl gives one
/// placeholder byte that peers expect on the wire (as [`crate::TriggerRequest`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct GetStateRequest {
    /// rosidl's placeholder for an empty message; always 0 and ignored by servers.
    pub structure_needs_at_least_one_member: u8,
}

/// `lifecycle_msgs/srv/GetState` response.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct GetStateResponse {
    /// The state the node is in.
    pub current_state: State,
}

/// `lifecycle_msgs/srv/GetAvailableStates` request (empty: the placeholder byte).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct GetAvailableStatesRequest {
    /// rosidl's placeholder for an empty message; always 0 and ignored by servers.
    pub structure_needs_at_least_one_member: u8,
}

/// `lifecycle_msgs/srv/GetAvailableStates` response.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct GetAvailableStatesResponse {
    /// Every state of the machine.
    pub available_states: Vec<State>,
}

/// `lifecycle_msgs/srv/GetAvailableTransitions` request (also `~/get_transition_graph`'s;
/// empty: the placeholder byte).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct GetAvailableTransitionsRequest {
    /// rosidl's placeholder for an empty message; always 0 and ignored by servers.
    pub structure_needs_at_least_one_member: u8,
}

/// `lifecycle_msgs/srv/GetAvailableTransitions` response.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct GetAvailableTransitionsResponse {
    /// The transitions from the current state (`get_available_transitions`) or all of them
    /// (`get_transition_graph`).
    pub available_transitions: Vec<TransitionDescription>,
}

/// Service marker types of `lifecycle_msgs`.
pub mod srv {
    use super::*;

    /// `lifecycle_msgs/srv/ChangeState`.
    pub struct ChangeState;
    impl RosService for ChangeState {
        type Request = ChangeStateRequest;
        type Response = ChangeStateResponse;
        const TYPE_NAME: &'static str = "lifecycle_msgs/srv/ChangeState";
    }

    /// `lifecycle_msgs/srv/GetState`.
    pub struct GetState;
    impl RosService for GetState {
        type Request = GetStateRequest;
        type Response = GetStateResponse;
        const TYPE_NAME: &'static str = "lifecycle_msgs/srv/GetState";
    }

    /// `lifecycle_msgs/srv/GetAvailableStates`.
    pub struct GetAvailableStates;
    impl RosService for GetAvailableStates {
        type Request = GetAvailableStatesRequest;
        type Response = GetAvailableStatesResponse;
        const TYPE_NAME: &'static str = "lifecycle_msgs/srv/GetAvailableStates";
    }

    /// `lifecycle_msgs/srv/GetAvailableTransitions` (also the type of
    /// `~/get_transition_graph`).
    pub struct GetAvailableTransitions;
    impl RosService for GetAvailableTransitions {
        type Request = GetAvailableTransitionsRequest;
        type Response = GetAvailableTransitionsResponse;
        const TYPE_NAME: &'static str = "lifecycle_msgs/srv/GetAvailableTransitions";
    }
}

ros_types! {
    State => "lifecycle_msgs/msg/State",
    Transition => "lifecycle_msgs/msg/Transition",
    TransitionDescription => "lifecycle_msgs/msg/TransitionDescription",
    TransitionEvent => "lifecycle_msgs/msg/TransitionEvent",
    ChangeStateRequest => "lifecycle_msgs/srv/ChangeState_Request",
    ChangeStateResponse => "lifecycle_msgs/srv/ChangeState_Response",
    GetStateRequest => "lifecycle_msgs/srv/GetState_Request",
    GetStateResponse => "lifecycle_msgs/srv/GetState_Response",
    GetAvailableStatesRequest => "lifecycle_msgs/srv/GetAvailableStates_Request",
    GetAvailableStatesResponse => "lifecycle_msgs/srv/GetAvailableStates_Response",
    GetAvailableTransitionsRequest => "lifecycle_msgs/srv/GetAvailableTransitions_Request",
    GetAvailableTransitionsResponse => "lifecycle_msgs/srv/GetAvailableTransitions_Response",
}
