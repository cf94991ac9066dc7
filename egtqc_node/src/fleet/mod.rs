//! A fleet: many robots feed one learner over DDS and get its policy back.
//!
//! Two roles split today's node. An **edge** is the policy node serving its robot (commands,
//! `get_action`, safety, recording) started with `--fleet-robot ID`: instead of a learner
//! thread of its own it publishes every learner event on [`EXPERIENCE`], numbered as robot
//! `ID`'s stream ([`edge::Outbox`]), and serves the versions the learner publishes on
//! [`POLICY`]. The **learner** (`egtqc_learner`, [`learner`]) takes any number of robots'
//! streams ([`intake`]: per-robot order, holes, duplicates, restarts, hindsight episodes kept
//! whole), trains, checkpoints, and publishes each new snapshot as a chunked, checksummed
//! version ([`weights`]) on a reliable, transient-local topic, so an edge that joins late gets
//! the current policy at once. One robot with both roles in one process (no `--fleet-robot`)
//! stays the default, with nothing changed.
//!
//! What stays per node: the edge's serving rules (watchdog, rate limit, filter, interventions,
//! its episodes' returns in `~/status`). What is the fleet's: replay, normalization statistics,
//! updates, versions. A rollback is not a fleet decision yet: the learner runs without the
//! guard, and an edge serves every new version it publishes (leave `rollback` off on edges:
//! one would serve its own older version only until the learner's next). `recent_fraction`
//! and `freeze_normalization` are the learner's too; an edge's own settings of them act on
//! nothing.

pub mod edge;
pub mod intake;
pub mod learner;
pub mod weights;

use egtqc_ros::qos::default_profile;
use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::QosProfile;

/// `egtqc_msgs/Experience` from every edge to the learner (absolute: one topic whatever the
/// edges' namespaces).
pub const EXPERIENCE: &str = "/fleet/experience";
/// `egtqc_msgs/PolicyWeights` from the learner to every edge.
pub const POLICY: &str = "/fleet/policy";

/// Experience: reliable, with a deep history (a learner that takes them in bursts loses
/// none), and a publisher that never waits (an edge's serving loop does not stall on the
/// network; what it could not send it counts).
pub fn experience_profile() -> QosProfile {
    default_profile()
        .reliability_reliable(WhenFull::Fail)
        .history(History::KeepLast { depth: 4096 })
}

/// Weights: reliable and transient local, keeping the `chunks` of a whole version
/// ([`weights::chunks_per_version`]).
pub fn policy_profile(chunks: usize) -> QosProfile {
    default_profile()
        .durability(Durability::TransientLocal)
        .history(History::KeepLast {
            depth: chunks.clamp(1, weights::MAX_CHUNKS),
        })
}
