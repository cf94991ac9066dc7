//! The fleet's summaries: what each edge streamed and served ([`EdgeTotals`], in the policy
//! node's summary), and the fleet learner's run summary ([`FleetLearnerSummary`]) with its
//! counts per robot ([`RobotCounts`]).

use std::collections::BTreeMap;
use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::fields::lossy_path;
use crate::policy::LearnerTotals;

/// What a policy node in the edge role streamed to the fleet learner and got back.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct EdgeTotals {
    /// The robot's fleet id.
    pub robot: String,
    /// Events (transitions and gaps) published to the learner.
    pub sent_events: u64,
    /// Events the publisher refused (the learner's side could not keep up, or is gone).
    pub unsent_events: u64,
    /// Policy versions taken from the learner and served.
    pub versions_received: u64,
    /// Chunks or versions of weights refused (another task, torn, other shapes).
    pub weights_refused: u64,
}

/// What the fleet learner got from one robot.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct RobotCounts {
    /// Messages received (every one, refused or not).
    pub received: u64,
    /// Transitions handed to the learner and taken by it.
    pub stored: u64,
    /// Transitions the learner's queue had no room for.
    pub dropped: u64,
    /// Gaps the robot's edge reported (its own stream breaks).
    pub gaps: u64,
    /// Numbers missing from the robot's stream (lost on the way).
    pub missing: u64,
    /// Messages received twice.
    pub duplicates: u64,
    /// Messages that did not fit the learner (sizes, non-finite numbers).
    pub refused: u64,
    /// Times the robot's stream started again at 1 (its edge restarted).
    pub restarts: u64,
    /// Transitions held for an episode still in progress (goal tasks) at the end.
    pub held: u64,
}

/// The `node` value of a fleet learner summary.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum LearnerNode {
    /// The fleet learner's node name.
    #[default]
    #[serde(rename = "egtqc_learner")]
    EgtqcLearner,
}

/// What a run of the fleet learner did: printed as one JSON object when it exits.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FleetLearnerSummary {
    /// Always `egtqc_learner`.
    pub node: LearnerNode,
    /// The learner's numbers at the end.
    #[serde(flatten)]
    pub learner: LearnerTotals,
    /// The last policy version published.
    pub policy_version: u64,
    /// Versions published in this run.
    pub versions_published: u64,
    /// Counts per robot id.
    pub robots: BTreeMap<String, RobotCounts>,
    /// Where the checkpoint was saved on exit, if it was.
    #[serde(serialize_with = "lossy_path")]
    pub saved_checkpoint: Option<PathBuf>,
}
