//! The policy node's (egtqc_node) run summary and the counters it is made of.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::fields::{lossy_path, nan_if_null};
use crate::fleet::EdgeTotals;

/// The `node` value of a policy summary: only `"egtqc_policy"` reads as one, so a bridge
/// summary handed to a policy reader is refused rather than read as zeros.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum PolicyNode {
    /// egtqc_node's node name.
    #[default]
    #[serde(rename = "egtqc_policy")]
    EgtqcPolicy,
}

/// Counts of what the policy node saw and did: kept by its serving core (the node's
/// `serving::Counters`), shown in `/diagnostics` and printed as they are in the run summary.
/// Defined here so the summary embeds them instead of copying them field by field.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Counters {
    /// Observations received (decodable ones).
    pub observations: u64,
    /// Observations refused: undecodable or not fitting the task.
    pub rejected_observations: u64,
    /// Policy commands published.
    pub commands: u64,
    /// Zero commands published (watchdog, deactivate): recorded beside the policy's commands.
    pub safe_commands: u64,
    /// `get_action` requests.
    pub requests: u64,
    /// `get_action` requests answered with an error.
    pub rejected_requests: u64,
    /// Times the observations went stale.
    pub watchdog_events: u64,
    /// Rollbacks to the best policy.
    pub rollbacks: u64,
    /// Times `learning` was switched off.
    pub pauses: u64,
    /// Commands the action-rate limit changed (named as in `/diagnostics`).
    #[serde(rename = "rate_limited_commands")]
    pub rate_limited: u64,
    /// Control steps commanded with a human's action from `~/intervention` instead of the
    /// policy's (take-overs; the transitions are stored as usual).
    pub interventions: u64,
    /// `~/intervention` messages refused: the wrong length, or a value not finite.
    pub rejected_interventions: u64,
}

/// The online learner's numbers at the end of a run: the part of the node's `LearnerStats`
/// the summary prints (its losses and rates are the status topic's, not a run's totals).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LearnerTotals {
    /// Gradient steps taken (including the checkpoint's).
    pub updates: u64,
    /// Transitions in the replay buffer.
    pub buffer_size: u64,
    /// Transitions stored since the start.
    pub transitions: u64,
    /// Transitions dropped because the channel was full.
    pub dropped_transitions: u64,
    /// Updates owed beyond the backlog cap, never run.
    pub skipped_updates: u64,
    /// Updates `adaptive_updates` ran beyond `updates_per_step`.
    pub extra_updates: u64,
    /// The learned discount γ_H (`null` in the JSON, NaN here, if it diverged).
    #[serde(deserialize_with = "nan_if_null")]
    pub gamma_h: f64,
    /// The entropy temperature α (`null`/NaN likewise).
    #[serde(deserialize_with = "nan_if_null")]
    pub alpha: f64,
    /// What the autosaves did (top-level keys, like the rest).
    #[serde(flatten)]
    pub autosave: AutosaveTotals,
}

/// What the online learner's autosaves did in a run: counted on the learner thread (which
/// writes them), shown in `/diagnostics` under the same names, printed in the run summary.
/// A failed autosave is counted here and learning goes on, so a full disk shows up as
/// `autosave_failures` rather than as a node that stopped.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct AutosaveTotals {
    /// Autosaves written.
    pub autosaves: u64,
    /// Autosaves that failed (full disk, permissions, a folder that is no checkpoint).
    pub autosave_failures: u64,
    /// Seconds the last autosave written took (0 before the first): time the learner thread
    /// did not learn, not time serving waited.
    pub last_autosave_seconds: f64,
    /// Seconds the longest autosave of the run took.
    pub longest_autosave_seconds: f64,
    /// Transitions the online session had stored when the last autosave was written (what
    /// its sidecar records as `online.transitions`).
    pub last_autosave_transitions: u64,
    /// Events (transitions and gaps) replayed at the start from the write-ahead log: what
    /// the processes before this one handed their learner after the checkpoint it resumed.
    #[serde(default)]
    pub replayed_events: u64,
    /// Numbers missing from the write-ahead log at the start (events handed over but not
    /// logged before a kill); each hole was replayed as a gap.
    #[serde(default)]
    pub wal_missing_events: u64,
    /// Events handed over that could not be appended to the write-ahead log (full disk).
    #[serde(default)]
    pub wal_failures: u64,
}

/// What a run of the policy node did: printed as one flat JSON object when it exits.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PolicySummary {
    /// Always `egtqc_policy`.
    pub node: PolicyNode,
    /// The serving core's counts at the end.
    #[serde(flatten)]
    pub counters: Counters,
    /// Version of the weights served last.
    pub policy_version: u64,
    /// The learner's numbers at the end.
    #[serde(flatten)]
    pub learner: LearnerTotals,
    /// Messages in the node's bag (0 without `--record`).
    pub recorded_messages: u64,
    /// Where the online checkpoint was saved on exit, if it was.
    #[serde(serialize_with = "lossy_path")]
    pub saved_checkpoint: Option<PathBuf>,
    /// In the fleet's edge role: what it streamed and was served (absent otherwise).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fleet: Option<EdgeTotals>,
}

impl PolicySummary {
    /// The summary of a run with these counts, served weights and learner numbers; the bag and
    /// the saved checkpoint are filled in when they are known.
    pub fn new(counters: Counters, policy_version: u64, learner: LearnerTotals) -> Self {
        Self {
            node: PolicyNode::EgtqcPolicy,
            counters,
            policy_version,
            learner,
            recorded_messages: 0,
            saved_checkpoint: None,
            fleet: None,
        }
    }
}
