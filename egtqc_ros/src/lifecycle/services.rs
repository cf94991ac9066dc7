//! The DDS side of a managed node: the five lifecycle services and `~/transition_event`,
//! around a [`Machine`]. Queries are answered from the machine; a `change_state` runs the
//! node's [`Callbacks`] and publishes one `TransitionEvent` per state change, as
//! rcl_lifecycle does (it leaves `transition` and `timestamp` empty; here they are filled).
//!
//! The node polls [`LifecycleServer::serve`] from its loop, so callbacks run on the node's
//! own thread, between two rounds of its normal work.

use egtqc_msgs::lifecycle::srv::{
    ChangeState, GetAvailableStates, GetAvailableTransitions, GetState,
};
use egtqc_msgs::lifecycle::{
    ChangeStateRequest, ChangeStateResponse, GetAvailableStatesRequest, GetAvailableStatesResponse,
    GetAvailableTransitionsRequest, GetAvailableTransitionsResponse, GetStateRequest,
    GetStateResponse, TransitionEvent,
};
use ros2_client::{Publisher, Server};

use super::machine::{Callbacks, Change, Edge, Machine, State, GRAPH};
use crate::qos::default_profile;
use crate::{RosError, RosNode};

/// The QoS of the lifecycle's services and event topic (the default profile).
pub fn qos() -> ros2_client::QosProfile {
    default_profile()
}

/// The lifecycle entities of one node. Drop it before the [`RosNode`] it was made with.
pub struct LifecycleServer {
    change_state: Server<ChangeStateRequest, ChangeStateResponse>,
    get_state: Server<GetStateRequest, GetStateResponse>,
    get_available_states: Server<GetAvailableStatesRequest, GetAvailableStatesResponse>,
    get_available_transitions:
        Server<GetAvailableTransitionsRequest, GetAvailableTransitionsResponse>,
    get_transition_graph: Server<GetAvailableTransitionsRequest, GetAvailableTransitionsResponse>,
    transition_event: Publisher<TransitionEvent>,
    machine: Machine,
}

impl LifecycleServer {
    /// Creates `~/change_state`, `~/get_state`, `~/get_available_states`,
    /// `~/get_available_transitions`, `~/get_transition_graph` and `~/transition_event` on
    /// `node` (before its spinner starts), in `unconfigured`.
    ///
    /// # Errors
    /// Name or DDS errors.
    pub fn create(node: &mut RosNode) -> Result<Self, RosError> {
        Ok(Self {
            change_state: node.server::<ChangeState>("~/change_state", qos())?,
            get_state: node.server::<GetState>("~/get_state", qos())?,
            get_available_states: node
                .server::<GetAvailableStates>("~/get_available_states", qos())?,
            get_available_transitions: node
                .server::<GetAvailableTransitions>("~/get_available_transitions", qos())?,
            get_transition_graph: node
                .server::<GetAvailableTransitions>("~/get_transition_graph", qos())?,
            transition_event: node.publisher("~/transition_event", qos())?,
            machine: Machine::new(),
        })
    }

    /// The current state.
    pub fn state(&self) -> State {
        self.machine.state()
    }

    /// Answers the pending queries and at most one `change_state`, which runs `callbacks`
    /// (one per call, so the node can act on each change, publishing what a `deactivate`
    /// left to send, before the next). `stamp` gives the node's time (nanoseconds) for the
    /// events. Returns whether the state changed.
    pub fn serve(&mut self, callbacks: &mut impl Callbacks, stamp: impl Fn() -> u64) -> bool {
        let before = self.machine.state();
        self.answer_queries();
        if let Ok(Some((id, request))) = self.change_state.receive_request() {
            let change = self.machine.change(&request.transition, callbacks);
            self.report(&change, &stamp);
            let response = ChangeStateResponse {
                success: change.success,
            };
            if let Err(e) = self.change_state.send_response(id, response) {
                tracing::warn!("change_state response not sent: {e:?}");
            }
        }
        self.machine.state() != before
    }

    /// Runs the transition `id` without a request (`autostart`); returns whether it
    /// succeeded.
    pub fn trigger(
        &mut self,
        id: u8,
        callbacks: &mut impl Callbacks,
        stamp: impl Fn() -> u64,
    ) -> bool {
        let change = self.machine.trigger(id, callbacks);
        self.report(&change, &stamp);
        change.success
    }

    fn answer_queries(&mut self) {
        while let Ok(Some((id, _))) = self.get_state.receive_request() {
            let response = GetStateResponse {
                current_state: self.machine.state().to_msg(),
            };
            if let Err(e) = self.get_state.send_response(id, response) {
                tracing::warn!("get_state response not sent: {e:?}");
            }
        }
        while let Ok(Some((id, _))) = self.get_available_states.receive_request() {
            let response = GetAvailableStatesResponse {
                available_states: State::ALL.iter().map(|s| s.to_msg()).collect(),
            };
            if let Err(e) = self.get_available_states.send_response(id, response) {
                tracing::warn!("get_available_states response not sent: {e:?}");
            }
        }
        let available: Vec<Edge> = self.machine.available().collect();
        for (server, edges, what) in [
            (
                &self.get_available_transitions,
                &available[..],
                "get_available_transitions",
            ),
            (
                &self.get_transition_graph,
                &GRAPH[..],
                "get_transition_graph",
            ),
        ] {
            while let Ok(Some((id, _))) = server.receive_request() {
                let response = GetAvailableTransitionsResponse {
                    available_transitions: edges.iter().map(|e| e.to_description()).collect(),
                };
                if let Err(e) = server.send_response(id, response) {
                    tracing::warn!("{what} response not sent: {e:?}");
                }
            }
        }
    }

    /// Logs the change and publishes its events.
    fn report(&self, change: &Change, stamp: &impl Fn() -> u64) {
        if let Some(refusal) = &change.refusal {
            tracing::warn!("lifecycle transition refused: {refusal}");
            return;
        }
        if let (Some(first), Some(last)) = (change.steps.first(), change.steps.last()) {
            let how = if change.success { "" } else { " (failed)" };
            tracing::info!(
                "lifecycle: {} {} → {}{how}",
                first.label,
                first.start,
                last.goal
            );
        }
        for edge in &change.steps {
            let event = TransitionEvent {
                timestamp: stamp(),
                transition: edge.transition(),
                start_state: edge.start.to_msg(),
                goal_state: edge.goal.to_msg(),
            };
            if let Err(e) = self.transition_event.publish(event) {
                tracing::debug!("transition_event not published: {e:?}");
            }
        }
    }
}
