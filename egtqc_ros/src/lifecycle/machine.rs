//! The lifecycle state machine of rcl_lifecycle's default graph, without I/O.
//!
//! States, transitions, ids and labels are those of `lifecycle_msgs` and rcl_lifecycle (in
//! its registration order, which `get_available_states` and `get_transition_graph` report).
//! A change runs as rclcpp runs it: the requested transition leads to an intermediate state
//! (`configuring`, ...), whose callback's outcome picks the `transition_success`,
//! `transition_failure` or `transition_error` edge out of it; an error lands in
//! `errorprocessing`, whose `on_error` outcome leads back to `unconfigured` (success) or to
//! `finalized`. Every state change taken is returned, so the shell can publish one
//! `TransitionEvent` per change.

use egtqc_msgs::lifecycle as msg;

/// A state of the machine, with the id `lifecycle_msgs/msg/State` gives it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum State {
    /// `PRIMARY_STATE_UNKNOWN`: not set yet.
    Unknown = 0,
    /// `PRIMARY_STATE_UNCONFIGURED`: created, nothing loaded.
    Unconfigured = 1,
    /// `PRIMARY_STATE_INACTIVE`: configured, not processing.
    Inactive = 2,
    /// `PRIMARY_STATE_ACTIVE`: processing.
    Active = 3,
    /// `PRIMARY_STATE_FINALIZED`: shut down, waiting to be destroyed.
    Finalized = 4,
    /// `TRANSITION_STATE_CONFIGURING`: `on_configure` runs.
    Configuring = 10,
    /// `TRANSITION_STATE_CLEANINGUP`: `on_cleanup` runs.
    CleaningUp = 11,
    /// `TRANSITION_STATE_SHUTTINGDOWN`: `on_shutdown` runs.
    ShuttingDown = 12,
    /// `TRANSITION_STATE_ACTIVATING`: `on_activate` runs.
    Activating = 13,
    /// `TRANSITION_STATE_DEACTIVATING`: `on_deactivate` runs.
    Deactivating = 14,
    /// `TRANSITION_STATE_ERRORPROCESSING`: `on_error` runs.
    ErrorProcessing = 15,
}

impl State {
    /// Every state, in rcl_lifecycle's order (what `get_available_states` lists).
    pub const ALL: [State; 11] = [
        State::Unknown,
        State::Unconfigured,
        State::Inactive,
        State::Active,
        State::Finalized,
        State::Configuring,
        State::CleaningUp,
        State::ShuttingDown,
        State::Activating,
        State::Deactivating,
        State::ErrorProcessing,
    ];

    /// The `lifecycle_msgs/msg/State` id.
    pub fn id(self) -> u8 {
        self as u8
    }

    /// rcl_lifecycle's label, e.g. `unconfigured`.
    pub fn label(self) -> &'static str {
        match self {
            State::Unknown => "unknown",
            State::Unconfigured => "unconfigured",
            State::Inactive => "inactive",
            State::Active => "active",
            State::Finalized => "finalized",
            State::Configuring => "configuring",
            State::CleaningUp => "cleaningup",
            State::ShuttingDown => "shuttingdown",
            State::Activating => "activating",
            State::Deactivating => "deactivating",
            State::ErrorProcessing => "errorprocessing",
        }
    }

    /// The state of an id, if it is one.
    pub fn from_id(id: u8) -> Option<State> {
        State::ALL.into_iter().find(|s| s.id() == id)
    }

    /// Whether changes may be requested in it (a primary state other than `unknown`).
    pub fn is_primary(self) -> bool {
        matches!(
            self,
            State::Unconfigured | State::Inactive | State::Active | State::Finalized
        )
    }

    /// As a message.
    pub fn to_msg(self) -> msg::State {
        msg::State {
            id: self.id(),
            label: self.label().to_string(),
        }
    }
}

impl std::fmt::Display for State {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.label())
    }
}

/// The `TRANSITION_*` ids of `lifecycle_msgs/msg/Transition` this machine uses.
pub mod ids {
    /// `configure`: unconfigured → configuring.
    pub const CONFIGURE: u8 = 1;
    /// `cleanup`: inactive → cleaningup.
    pub const CLEANUP: u8 = 2;
    /// `activate`: inactive → activating.
    pub const ACTIVATE: u8 = 3;
    /// `deactivate`: active → deactivating.
    pub const DEACTIVATE: u8 = 4;
    /// `shutdown` from unconfigured.
    pub const UNCONFIGURED_SHUTDOWN: u8 = 5;
    /// `shutdown` from inactive.
    pub const INACTIVE_SHUTDOWN: u8 = 6;
    /// `shutdown` from active.
    pub const ACTIVE_SHUTDOWN: u8 = 7;
}

/// Label of the public shutdown transitions (the same from every primary state).
pub const SHUTDOWN_LABEL: &str = "shutdown";

/// One edge of the graph.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Edge {
    /// Transition id.
    pub id: u8,
    /// Transition label.
    pub label: &'static str,
    /// Where it starts.
    pub start: State,
    /// Where it leads.
    pub goal: State,
}

impl Edge {
    const fn new(id: u8, label: &'static str, start: State, goal: State) -> Self {
        Self {
            id,
            label,
            start,
            goal,
        }
    }

    /// As a `TransitionDescription`.
    pub fn to_description(self) -> msg::TransitionDescription {
        msg::TransitionDescription {
            transition: self.transition(),
            start_state: self.start.to_msg(),
            goal_state: self.goal.to_msg(),
        }
    }

    /// The transition's id and label as a message.
    pub fn transition(self) -> msg::Transition {
        msg::Transition {
            id: self.id,
            label: self.label.to_string(),
        }
    }
}

const SUCCESS: &str = "transition_success";
const FAILURE: &str = "transition_failure";
const ERROR: &str = "transition_error";

/// rcl_lifecycle's default graph, in its registration order (`get_transition_graph`).
pub const GRAPH: [Edge; 25] = {
    use State::*;
    [
        Edge::new(ids::CONFIGURE, "configure", Unconfigured, Configuring),
        Edge::new(10, SUCCESS, Configuring, Inactive),
        Edge::new(11, FAILURE, Configuring, Unconfigured),
        Edge::new(12, ERROR, Configuring, ErrorProcessing),
        Edge::new(ids::CLEANUP, "cleanup", Inactive, CleaningUp),
        Edge::new(20, SUCCESS, CleaningUp, Unconfigured),
        Edge::new(21, FAILURE, CleaningUp, Inactive),
        Edge::new(22, ERROR, CleaningUp, ErrorProcessing),
        Edge::new(ids::ACTIVATE, "activate", Inactive, Activating),
        Edge::new(30, SUCCESS, Activating, Active),
        Edge::new(31, FAILURE, Activating, Inactive),
        Edge::new(32, ERROR, Activating, ErrorProcessing),
        Edge::new(ids::DEACTIVATE, "deactivate", Active, Deactivating),
        Edge::new(40, SUCCESS, Deactivating, Inactive),
        Edge::new(41, FAILURE, Deactivating, Active),
        Edge::new(42, ERROR, Deactivating, ErrorProcessing),
        Edge::new(
            ids::UNCONFIGURED_SHUTDOWN,
            SHUTDOWN_LABEL,
            Unconfigured,
            ShuttingDown,
        ),
        Edge::new(
            ids::INACTIVE_SHUTDOWN,
            SHUTDOWN_LABEL,
            Inactive,
            ShuttingDown,
        ),
        Edge::new(ids::ACTIVE_SHUTDOWN, SHUTDOWN_LABEL, Active, ShuttingDown),
        Edge::new(50, SUCCESS, ShuttingDown, Finalized),
        Edge::new(51, FAILURE, ShuttingDown, Finalized),
        Edge::new(52, ERROR, ShuttingDown, ErrorProcessing),
        Edge::new(60, SUCCESS, ErrorProcessing, Unconfigured),
        Edge::new(61, FAILURE, ErrorProcessing, Finalized),
        Edge::new(62, ERROR, ErrorProcessing, Finalized),
    ]
};

/// What a transition callback reports (rclcpp's `CallbackReturn`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Outcome {
    /// It did what it should: the transition completes.
    Success,
    /// It could not, and nothing needs cleaning up: back to the state it started from.
    Failure,
    /// It failed in a way that needs `on_error`.
    Error,
}

impl Outcome {
    /// The label of the edge out of the intermediate state this outcome takes.
    pub fn label(self) -> &'static str {
        match self {
            Outcome::Success => SUCCESS,
            Outcome::Failure => FAILURE,
            Outcome::Error => ERROR,
        }
    }
}

/// What a node does on each transition. `from` is the primary state the change started in.
pub trait Callbacks {
    /// `configuring`: load what the node needs.
    fn on_configure(&mut self) -> Outcome;
    /// `activating`: start processing.
    fn on_activate(&mut self) -> Outcome;
    /// `deactivating`: stop processing, keep what was loaded.
    fn on_deactivate(&mut self) -> Outcome;
    /// `cleaningup`: drop what was loaded.
    fn on_cleanup(&mut self) -> Outcome;
    /// `shuttingdown`, from `from`: release everything before the node goes.
    fn on_shutdown(&mut self, from: State) -> Outcome;
    /// `errorprocessing`, after a callback that started in `from` reported an error: put
    /// things right; [`Outcome::Success`] returns to `unconfigured`, anything else finalizes.
    fn on_error(&mut self, from: State) -> Outcome;
}

/// Why a requested transition did not start; the state is unchanged.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum Refusal {
    /// No transition of that label leaves the current state.
    #[error("no transition labelled `{label}` from state {state}")]
    Label {
        /// The requested label.
        label: String,
        /// The current state.
        state: State,
    },
    /// No transition of that id leaves the current state.
    #[error("no transition {id} from state {state}")]
    Id {
        /// The requested id.
        id: u8,
        /// The current state.
        state: State,
    },
}

/// The result of a requested change.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Change {
    /// What `change_state` answers: the transition ran and its callback succeeded.
    pub success: bool,
    /// Every state change taken, in order (empty when refused).
    pub steps: Vec<Edge>,
    /// Why nothing happened, if it was refused.
    pub refusal: Option<Refusal>,
}

/// The machine: the current state and the rules.
#[derive(Clone, Debug)]
pub struct Machine {
    state: State,
}

impl Default for Machine {
    fn default() -> Self {
        Self::new()
    }
}

impl Machine {
    /// A machine in `unconfigured`, where a node starts.
    pub fn new() -> Self {
        Self {
            state: State::Unconfigured,
        }
    }

    /// The current state.
    pub fn state(&self) -> State {
        self.state
    }

    /// The transitions out of the current state (`get_available_transitions`).
    pub fn available(&self) -> impl Iterator<Item = Edge> + '_ {
        GRAPH.iter().copied().filter(|e| e.start == self.state)
    }

    /// The edge a request names: by label when the label is non-empty (rclcpp's rule),
    /// else by id; only edges out of the current state count.
    ///
    /// # Errors
    /// [`Refusal`] when no such edge leaves the current state.
    pub fn resolve(&self, request: &msg::Transition) -> Result<Edge, Refusal> {
        if request.label.is_empty() {
            self.available()
                .find(|e| e.id == request.id)
                .ok_or(Refusal::Id {
                    id: request.id,
                    state: self.state,
                })
        } else {
            self.available()
                .find(|e| e.label == request.label)
                .ok_or_else(|| Refusal::Label {
                    label: request.label.clone(),
                    state: self.state,
                })
        }
    }

    /// Runs the change `request` names, with the node's callbacks.
    pub fn change(&mut self, request: &msg::Transition, callbacks: &mut impl Callbacks) -> Change {
        match self.resolve(request) {
            Ok(edge) => self.run(edge, callbacks),
            Err(refusal) => Change {
                success: false,
                steps: Vec::new(),
                refusal: Some(refusal),
            },
        }
    }

    /// Runs the transition of id `id` (the `autostart` path and tests).
    pub fn trigger(&mut self, id: u8, callbacks: &mut impl Callbacks) -> Change {
        let request = msg::Transition {
            id,
            label: String::new(),
        };
        self.change(&request, callbacks)
    }

    fn run(&mut self, edge: Edge, callbacks: &mut impl Callbacks) -> Change {
        let from = self.state;
        let mut steps = vec![edge];
        self.state = edge.goal;
        let outcome = Self::callback(edge.goal, from, callbacks);
        steps.push(self.follow(outcome));
        if outcome == Outcome::Error {
            let recovery = callbacks.on_error(from);
            steps.push(self.follow(recovery));
        }
        Change {
            success: outcome == Outcome::Success,
            steps,
            refusal: None,
        }
    }

    fn callback(intermediate: State, from: State, callbacks: &mut impl Callbacks) -> Outcome {
        match intermediate {
            State::Configuring => callbacks.on_configure(),
            State::Activating => callbacks.on_activate(),
            State::Deactivating => callbacks.on_deactivate(),
            State::CleaningUp => callbacks.on_cleanup(),
            State::ShuttingDown => callbacks.on_shutdown(from),
            // Public edges only lead to the five states above.
            _ => Outcome::Error,
        }
    }

    /// Takes the edge out of the (intermediate) current state that `outcome` labels.
    fn follow(&mut self, outcome: Outcome) -> Edge {
        let state = self.state;
        // Every intermediate state has all three outcome edges (see GRAPH).
        let edge = GRAPH
            .iter()
            .copied()
            .find(|e| e.start == state && e.label == outcome.label())
            .unwrap_or(Edge::new(0, "", state, State::Finalized));
        self.state = edge.goal;
        edge
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Callbacks that answer from a script and log what ran.
    #[derive(Default)]
    struct Script {
        configure: Vec<Outcome>,
        error: Vec<Outcome>,
        ran: Vec<String>,
    }

    impl Callbacks for Script {
        fn on_configure(&mut self) -> Outcome {
            self.ran.push("configure".into());
            self.configure.pop().unwrap_or(Outcome::Success)
        }
        fn on_activate(&mut self) -> Outcome {
            self.ran.push("activate".into());
            Outcome::Success
        }
        fn on_deactivate(&mut self) -> Outcome {
            self.ran.push("deactivate".into());
            Outcome::Success
        }
        fn on_cleanup(&mut self) -> Outcome {
            self.ran.push("cleanup".into());
            Outcome::Success
        }
        fn on_shutdown(&mut self, from: State) -> Outcome {
            self.ran.push(format!("shutdown from {from}"));
            Outcome::Success
        }
        fn on_error(&mut self, from: State) -> Outcome {
            self.ran.push(format!("error from {from}"));
            self.error.pop().unwrap_or(Outcome::Success)
        }
    }

    fn by_label(label: &str) -> msg::Transition {
        msg::Transition {
            id: 0,
            label: label.into(),
        }
    }

    fn path(change: &Change) -> Vec<(u8, &'static str)> {
        change
            .steps
            .iter()
            .map(|e| (e.id, e.goal.label()))
            .collect()
    }

    #[test]
    fn ids_and_labels_are_lifecycle_msgs_ones() {
        let states: Vec<(u8, &str)> = State::ALL.iter().map(|s| (s.id(), s.label())).collect();
        assert_eq!(
            states,
            [
                (0, "unknown"),
                (1, "unconfigured"),
                (2, "inactive"),
                (3, "active"),
                (4, "finalized"),
                (10, "configuring"),
                (11, "cleaningup"),
                (12, "shuttingdown"),
                (13, "activating"),
                (14, "deactivating"),
                (15, "errorprocessing"),
            ]
        );
        for s in State::ALL {
            assert_eq!(State::from_id(s.id()), Some(s));
        }
        assert_eq!(State::from_id(5), None);
        // The State.msg constants, read from the shipped interface text.
        let text = egtqc_msgs::definition("lifecycle_msgs/msg/State").unwrap();
        for s in State::ALL {
            let word = if s.is_primary() || s == State::Unknown {
                format!("PRIMARY_STATE_{}", s.label().to_uppercase())
            } else {
                format!("TRANSITION_STATE_{}", s.label().to_uppercase())
            };
            assert!(
                text.contains(&format!("uint8 {word} = {}", s.id())),
                "{word} = {}",
                s.id()
            );
        }
        let text = egtqc_msgs::definition("lifecycle_msgs/msg/Transition").unwrap();
        for e in GRAPH {
            let ok = text.lines().any(|l| {
                l.starts_with("uint8 TRANSITION_")
                    && l.split('=').nth(1).map(str::trim) == Some(&e.id.to_string())
            });
            assert!(ok, "transition id {} of {e:?} is in Transition.msg", e.id);
        }
    }

    #[test]
    fn the_graph_is_rcl_lifecycles() {
        assert_eq!(GRAPH.len(), 25);
        // Every intermediate state has one edge per outcome.
        for s in State::ALL.into_iter().filter(|s| s.id() >= 10) {
            for o in [Outcome::Success, Outcome::Failure, Outcome::Error] {
                let n = GRAPH
                    .iter()
                    .filter(|e| e.start == s && e.label == o.label())
                    .count();
                assert_eq!(n, 1, "{s} {o:?}");
            }
        }
        let m = Machine::new();
        let available: Vec<(u8, &str)> = m.available().map(|e| (e.id, e.label)).collect();
        assert_eq!(available, [(1, "configure"), (5, "shutdown")]);
    }

    #[test]
    fn the_full_cycle_and_its_events() {
        let mut m = Machine::new();
        let mut cb = Script::default();
        let c = m.trigger(ids::CONFIGURE, &mut cb);
        assert!(c.success);
        assert_eq!(path(&c), [(1, "configuring"), (10, "inactive")]);
        let c = m.change(&by_label("activate"), &mut cb);
        assert_eq!(path(&c), [(3, "activating"), (30, "active")]);
        assert_eq!(
            m.available().map(|e| e.label).collect::<Vec<_>>(),
            ["deactivate", "shutdown"]
        );
        let c = m.trigger(ids::DEACTIVATE, &mut cb);
        assert_eq!(path(&c), [(4, "deactivating"), (40, "inactive")]);
        let c = m.trigger(ids::CLEANUP, &mut cb);
        assert_eq!(path(&c), [(2, "cleaningup"), (20, "unconfigured")]);
        let c = m.change(&by_label("shutdown"), &mut cb);
        assert!(c.success);
        assert_eq!(path(&c), [(5, "shuttingdown"), (50, "finalized")]);
        assert_eq!(m.state(), State::Finalized);
        assert_eq!(m.available().count(), 0);
        assert_eq!(
            cb.ran,
            [
                "configure",
                "activate",
                "deactivate",
                "cleanup",
                "shutdown from unconfigured"
            ]
        );
    }

    #[test]
    fn invalid_requests_change_nothing_and_labels_win() {
        let mut m = Machine::new();
        let mut cb = Script::default();
        let c = m.trigger(ids::ACTIVATE, &mut cb);
        assert!(!c.success && c.steps.is_empty());
        assert_eq!(
            c.refusal,
            Some(Refusal::Id {
                id: 3,
                state: State::Unconfigured
            })
        );
        // A private transition cannot be requested.
        assert!(m.trigger(10, &mut cb).refusal.is_some());
        let c = m.change(&by_label("bogus"), &mut cb);
        assert!(matches!(c.refusal, Some(Refusal::Label { .. })));
        assert_eq!(m.state(), State::Unconfigured);
        assert!(cb.ran.is_empty());
        // The label wins over the id, as in rclcpp: {id: 3, label: configure} configures.
        let c = m.change(
            &msg::Transition {
                id: ids::ACTIVATE,
                label: "configure".into(),
            },
            &mut cb,
        );
        assert!(c.success);
        assert_eq!(m.state(), State::Inactive);
        // `shutdown` by label picks the edge of the current state (6 from inactive).
        let c = m.change(&by_label("shutdown"), &mut cb);
        assert_eq!(c.steps[0].id, ids::INACTIVE_SHUTDOWN);
        assert!(m.trigger(ids::CONFIGURE, &mut cb).refusal.is_some());
    }

    #[test]
    fn an_error_goes_through_error_processing() {
        let mut m = Machine::new();
        let mut cb = Script {
            configure: vec![Outcome::Error],
            ..Script::default()
        };
        let c = m.trigger(ids::CONFIGURE, &mut cb);
        assert!(!c.success);
        assert_eq!(
            path(&c),
            [
                (1, "configuring"),
                (12, "errorprocessing"),
                (60, "unconfigured")
            ]
        );
        assert_eq!(cb.ran, ["configure", "error from unconfigured"]);
        // Configurable again.
        assert!(m.trigger(ids::CONFIGURE, &mut cb).success);

        // A failure goes straight back; an error whose handling fails finalizes.
        let mut m = Machine::new();
        let mut cb = Script {
            configure: vec![Outcome::Error, Outcome::Failure],
            error: vec![Outcome::Failure],
            ..Script::default()
        };
        let c = m.trigger(ids::CONFIGURE, &mut cb);
        assert_eq!(path(&c), [(1, "configuring"), (11, "unconfigured")]);
        let c = m.trigger(ids::CONFIGURE, &mut cb);
        assert_eq!(
            path(&c),
            [
                (1, "configuring"),
                (12, "errorprocessing"),
                (61, "finalized")
            ]
        );
    }
}
