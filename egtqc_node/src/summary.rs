//! The run summary the node prints as one JSON line when it exits.

use std::path::PathBuf;

use crate::online::LearnerStats;
use crate::serving::Counters;

/// What a run did, printed as JSON when the node exits.
#[derive(Clone, Debug, Default)]
pub struct RunSummary {
    /// Observations received.
    pub observations: u64,
    /// Observations refused (undecodable or not fitting the task).
    pub rejected_observations: u64,
    /// Policy commands published.
    pub commands: u64,
    /// Zero commands published (watchdog, deactivate); the bag holds them with the commands.
    pub safe_commands: u64,
    /// `get_action` requests.
    pub requests: u64,
    /// `get_action` requests answered with an error.
    pub rejected_requests: u64,
    /// Times the observations went stale.
    pub watchdog_events: u64,
    /// Rollbacks to the best policy.
    pub rollbacks: u64,
    /// Times learning was paused.
    pub pauses: u64,
    /// Version of the weights served last.
    pub policy_version: u64,
    /// Messages in the node's bag.
    pub recorded_messages: u64,
    /// Where the online checkpoint was saved on exit.
    pub saved_checkpoint: Option<PathBuf>,
    /// The learner's numbers at the end.
    pub stats: LearnerStats,
}

impl RunSummary {
    /// The summary of a run with these counts, served weights and learner numbers.
    pub fn new(counters: Counters, policy_version: u64, stats: LearnerStats) -> Self {
        Self {
            observations: counters.observations,
            rejected_observations: counters.rejected_observations,
            commands: counters.commands,
            safe_commands: counters.safe_commands,
            requests: counters.requests,
            rejected_requests: counters.rejected_requests,
            watchdog_events: counters.watchdog_events,
            rollbacks: counters.rollbacks,
            pauses: counters.pauses,
            policy_version,
            recorded_messages: 0,
            saved_checkpoint: None,
            stats,
        }
    }

    /// One JSON object on one line.
    pub fn to_json(&self) -> String {
        let s = &self.stats;
        format!(
            "{{\"node\":\"egtqc_policy\",\"observations\":{},\"rejected_observations\":{},\
             \"commands\":{},\"safe_commands\":{},\"requests\":{},\"rejected_requests\":{},\"watchdog_events\":{},\
             \"policy_version\":{},\"updates\":{},\"buffer_size\":{},\"transitions\":{},\
             \"dropped_transitions\":{},\"skipped_updates\":{},\"extra_updates\":{},\
             \"rollbacks\":{},\"pauses\":{},\"recorded_messages\":{},\"saved_checkpoint\":{},\
             \"gamma_h\":{},\"alpha\":{}}}",
            self.observations,
            self.rejected_observations,
            self.commands,
            self.safe_commands,
            self.requests,
            self.rejected_requests,
            self.watchdog_events,
            self.policy_version,
            s.updates,
            s.buffer_size,
            s.transitions,
            s.dropped_transitions,
            s.skipped_updates,
            s.extra_updates,
            self.rollbacks,
            self.pauses,
            self.recorded_messages,
            match &self.saved_checkpoint {
                Some(p) => format!("{:?}", p.display().to_string()),
                None => "null".to_string(),
            },
            s.gamma_h,
            s.alpha
        )
    }
}
