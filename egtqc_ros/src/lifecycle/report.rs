//! What `/diagnostics` says about a managed node's state: while it is not active there is no
//! processing to report, but a person at the robot must still see that the node is up, in
//! which state, and why its last transition failed (a checkpoint that would not load, say).

use std::time::{Duration, Instant};

use egtqc_msgs::{DiagnosticLevel, DiagnosticStatus, KeyValue};

use super::machine::State;
use crate::diagnostics;

/// Period of the entry while the node is not active.
pub const PERIOD: Duration = Duration::from_secs(1);

/// The lifecycle entry of `/diagnostics`, without I/O.
#[derive(Debug)]
pub struct LifecycleReport {
    name: String,
    hardware_id: String,
    problem: Option<String>,
    next: Instant,
    /// Due at the next look, whatever the period says.
    urgent: bool,
}

impl LifecycleReport {
    /// The entry `"<node>: lifecycle"`, first due at `now`.
    pub fn new(node: &str, hardware_id: &str, now: Instant) -> Self {
        Self {
            name: format!("{node}: lifecycle"),
            hardware_id: hardware_id.to_string(),
            problem: None,
            next: now,
            urgent: true,
        }
    }

    /// A transition failed: the entry is an error naming `why` until one succeeds, and is
    /// published at once.
    pub fn failed(&mut self, why: impl Into<String>) {
        self.problem = Some(why.into());
        self.urgent = true;
    }

    /// A transition succeeded: the last problem is over; the entry is due at once.
    /// (Also call it after any state change, so the new state shows without delay.)
    pub fn succeeded(&mut self) {
        self.problem = None;
        self.urgent = true;
    }

    /// Why the last transition failed, while no other succeeded since.
    pub fn problem(&self) -> Option<&str> {
        self.problem.as_deref()
    }

    /// Whether the entry is due at `now` (then it is scheduled a period later).
    pub fn due(&mut self, now: Instant) -> bool {
        if now < self.next && !self.urgent {
            return false;
        }
        self.urgent = false;
        self.next = now + PERIOD;
        true
    }

    /// The entry for a node in `state`.
    pub fn status(&self, state: State) -> DiagnosticStatus {
        let what = match state {
            State::Unconfigured => "unconfigured: waiting for `configure`",
            State::Inactive => "inactive: configured, not processing (waiting for `activate`)",
            State::Active => "active",
            State::Finalized => "finalized: shut down, waiting to be stopped",
            _ => "in transition",
        };
        let (level, message) = match &self.problem {
            Some(p) => (DiagnosticLevel::Error, format!("{p} (now {state})")),
            None => (DiagnosticLevel::Ok, what.to_string()),
        };
        let values = vec![
            KeyValue::new("lifecycle_state", state.label()),
            KeyValue::new("last_error", self.problem.as_deref().unwrap_or("none")),
        ];
        diagnostics::status(level, &self.name, message, &self.hardware_id, values)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_failure_is_an_error_until_a_transition_succeeds() {
        let t0 = Instant::now();
        let mut r = LifecycleReport::new("egtqc_policy", "pendulum", t0);
        assert!(r.due(t0));
        assert!(!r.due(t0 + Duration::from_millis(500)));
        assert!(r.due(t0 + PERIOD));
        let s = r.status(State::Unconfigured);
        assert_eq!(s.level, DiagnosticLevel::Ok as u8);
        assert_eq!(s.name, "egtqc_policy: lifecycle");
        assert!(s.message.contains("unconfigured"), "{}", s.message);
        r.failed("configure failed: loading checkpoint /nowhere: not found");
        assert!(r.due(t0 + PERIOD), "a failure goes out at once");
        let s = r.status(State::Unconfigured);
        assert_eq!(s.level, DiagnosticLevel::Error as u8);
        assert!(s.message.contains("/nowhere") && s.message.contains("unconfigured"));
        assert!(s
            .values
            .iter()
            .any(|kv| kv.key == "last_error" && kv.value.contains("/nowhere")));
        r.succeeded();
        assert_eq!(r.problem(), None);
        assert_eq!(r.status(State::Inactive).level, DiagnosticLevel::Ok as u8);
    }
}
