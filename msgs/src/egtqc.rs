//! The egtqc_msgs interfaces (`../msg`, `../srv`).

use crate::Header;
use serde::{Deserialize, Serialize};

/// `egtqc_msgs/msg/Observation`: one control step as the simulator or robot saw it.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Observation {
    /// `stamp`: the (simulated or wall) time of the step; `frame_id`: the publisher's frame.
    pub header: Header,
    /// Flat task observation, in the order of the task's Rust port.
    pub observation: Vec<f64>,
    /// Goal the task has reached so far; goal-conditioned tasks only, empty otherwise.
    pub achieved_goal: Vec<f64>,
    /// Goal the episode asks for; goal-conditioned tasks only, empty otherwise.
    pub desired_goal: Vec<f64>,
    /// Action applied on the step that produced this observation; empty after a reset.
    pub applied_action: Vec<f64>,
    /// Reward of the step that produced this observation; 0 on the first of an episode.
    pub reward: f64,
    /// The task reached a terminal state: a learner stops bootstrapping here.
    pub terminated: bool,
    /// The episode was cut by its time limit: a learner still bootstraps from this state.
    pub truncated: bool,
    /// Episode counter since the simulator started.
    pub episode: u32,
    /// Step index within the episode; 0 is the observation right after a reset.
    pub step: u32,
}

/// `egtqc_msgs/msg/Experience`: one event the policy node handed its online learner, the
/// record of its write-ahead log (see the definition text).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Experience {
    /// Position in the online session's stream of learner events, from 1.
    pub sequence: u64,
    /// The robot's fleet id; empty for a node that learns alone.
    pub robot: String,
    /// The robot's episode the event closes a step of, from 0.
    pub episode: u32,
    /// The step in it, from 0 (the first transition of an episode).
    pub step: u32,
    /// The stream broke the episode in progress here; the transition fields are empty.
    pub gap: bool,
    /// The transition was added to the input statistics.
    pub observed: bool,
    /// Observation before the step.
    pub observation: Vec<f32>,
    /// The applied action, in [−1, 1].
    pub action: Vec<f32>,
    /// The step's reward.
    pub reward: f32,
    /// Observation after the step.
    pub next_observation: Vec<f32>,
    /// The episode ended in a terminal state.
    pub terminated: bool,
    /// The episode was cut off (time limit).
    pub truncated: bool,
    /// Goal tasks: the goal achieved before the step (empty otherwise).
    pub achieved_goal: Vec<f32>,
    /// Goal tasks: the desired goal.
    pub desired_goal: Vec<f32>,
    /// Goal tasks: the goal achieved after the step.
    pub next_achieved_goal: Vec<f32>,
}

/// `egtqc_msgs/msg/PolicyWeights`: one chunk of a policy version a fleet learner publishes
/// (see the definition text).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PolicyWeights {
    /// The task the policy was trained on.
    pub task: String,
    /// The learner process that made it (a new id each start).
    pub learner: String,
    /// The learner's publication count.
    pub version: u64,
    /// Rollbacks the learner had applied when it made this version.
    pub epoch: u64,
    /// FNV-1a 64 of the whole payload.
    pub checksum: u64,
    /// This chunk's place, from 0.
    pub chunk: u32,
    /// The version's chunk count.
    pub chunks: u32,
    /// The chunk's bytes.
    pub data: Vec<u8>,
}

/// `egtqc_msgs/msg/LearnerStatus`.
///
/// The state of the online learner, published periodically.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct LearnerStatus {
    /// `stamp`: wall-clock time the status was taken.
    pub header: Header,
    /// Entropy-guided discount γ_H the critic target currently uses, in (0, 1].
    pub gamma_h: f64,
    /// Momentum v of the γ_H controller.
    pub gamma_velocity: f64,
    /// Temperature loss J(α) that drives the γ_H controller.
    pub j_alpha: f64,
    /// Entropy temperature α.
    pub alpha: f64,
    /// The policy's current entropy estimate, −mean log π (nats).
    pub entropy: f64,
    /// Critic loss of the last gradient update.
    pub critic_loss: f64,
    /// Actor loss of the last gradient update.
    pub actor_loss: f64,
    /// Gradient updates done so far.
    pub updates: u64,
    /// Transitions held in the replay buffer.
    pub buffer_size: u64,
    /// Version of the actor that serves actions; it changes when new weights are published.
    pub policy_version: u64,
    /// Whether online learning is switched on (otherwise the policy is only served).
    pub learning: bool,
    // The fields below were added after the first release of the message. Each reads as 0
    // when a payload ends before it (see [`added_later`]), so bags recorded before they
    // existed still decode into this type.
    /// Times the node rolled back to the best policy it had served.
    #[serde(default, deserialize_with = "added_later")]
    pub rollbacks: u64,
    /// Version of the best policy served so far (0: no full window of episodes yet).
    #[serde(default, deserialize_with = "added_later")]
    pub best_policy_version: u64,
    /// The best policy's mean episode score: success rate on goal tasks, return otherwise.
    #[serde(default, deserialize_with = "added_later")]
    pub best_mean: f64,
    /// Mean score of the last `rollback_window` episodes (0 until that many were scored).
    #[serde(default, deserialize_with = "added_later")]
    pub current_mean: f64,
    /// Episodes scored in the current window (at most `rollback_window`).
    #[serde(default, deserialize_with = "added_later")]
    pub window_episodes: u64,
    /// Episodes scored since the start.
    #[serde(default, deserialize_with = "added_later")]
    pub episodes: u64,
    /// Times learning was paused (`learning` set to false).
    #[serde(default, deserialize_with = "added_later")]
    pub pauses: u64,
    /// Updates the learner owes right now.
    #[serde(default, deserialize_with = "added_later")]
    pub update_backlog: u64,
    /// Updates owed beyond the learner's backlog cap, never run.
    #[serde(default, deserialize_with = "added_later")]
    pub skipped_updates: u64,
    /// Transitions dropped because the learner's queue was full.
    #[serde(default, deserialize_with = "added_later")]
    pub dropped_transitions: u64,
    /// Updates run per stored transition over the last second.
    #[serde(default, deserialize_with = "added_later")]
    pub updates_per_step_effective: f64,
    /// Control steps commanded with a human's action (`~/intervention`) so far.
    #[serde(default, deserialize_with = "added_later")]
    pub interventions: u64,
    /// A human is taking over now.
    #[serde(default, deserialize_with = "added_later")]
    pub intervening: bool,
}

/// A field appended to a message after its first release: a CDR payload written before it
/// existed ends where the field would start, and CDR (no field names, no lengths) can only
/// say so by running out of bytes. That is read as the field's default, so old bags decode.
/// In CDR the end of input is the only error reading a number can give; in a self-describing
/// format (JSON) a value of the wrong type would read as 0 too, which only tools see.
fn added_later<'de, D, T>(deserializer: D) -> Result<T, D::Error>
where
    D: serde::Deserializer<'de>,
    T: Deserialize<'de> + Default,
{
    Ok(T::deserialize(deserializer).unwrap_or_default())
}

/// `egtqc_msgs/srv/GetAction` request.
///
/// Asks the policy for an action in a given state.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct GetActionRequest {
    /// Flat task observation; its length must be the task's observation size.
    pub observation: Vec<f64>,
    /// Desired goal for goal-conditioned tasks; empty otherwise.
    pub desired_goal: Vec<f64>,
    /// `true`: the mean action (tanh of the Gaussian mean); `false`: a sample from the policy.
    pub deterministic: bool,
}

/// `egtqc_msgs/srv/GetAction` response.
///
/// The action, and the critic's return distribution for it.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct GetActionResponse {
    /// `false` when the request was rejected (wrong length, NaN); the other fields are then
    /// empty or zero, except `message` and `policy_version`.
    pub success: bool,
    /// Why the request was rejected; may be empty on success.
    pub message: String,
    /// The action, one entry per action dimension, scaled to the task's action bounds.
    pub action: Vec<f64>,
    /// Mean of the kept atoms of the truncated TQC return distribution Z(s, a).
    pub return_mean: f64,
    /// Standard deviation of the kept atoms of Z(s, a).
    pub return_std: f64,
    /// The kept atoms of Z(s, a) themselves, sorted ascending.
    pub return_atoms: Vec<f64>,
    /// Version of the actor that produced the action (or that rejected the request).
    pub policy_version: u64,
}

impl GetActionResponse {
    /// A rejection: `success = false` and why.
    pub fn rejected(message: impl Into<String>, policy_version: u64) -> Self {
        Self {
            success: false,
            message: message.into(),
            policy_version,
            ..Self::default()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Time;
    use byteorder::LittleEndian;

    /// `LearnerStatus` as first released: what bags recorded before the safety and backlog
    /// fields hold.
    #[derive(Serialize)]
    struct LearnerStatusV1 {
        header: Header,
        gamma_h: f64,
        gamma_velocity: f64,
        j_alpha: f64,
        alpha: f64,
        entropy: f64,
        critic_loss: f64,
        actor_loss: f64,
        updates: u64,
        buffer_size: u64,
        policy_version: u64,
        learning: bool,
    }

    fn decode(bytes: &[u8]) -> LearnerStatus {
        cdr_encoding::from_bytes::<LearnerStatus, LittleEndian>(bytes)
            .unwrap()
            .0
    }

    #[test]
    fn first_release_payloads_decode_with_the_added_fields_zero() {
        let v1 = LearnerStatusV1 {
            header: Header::new(Time { sec: 3, nanosec: 4 }, "f"),
            gamma_h: 0.98,
            gamma_velocity: -1e-4,
            j_alpha: 0.5,
            alpha: 0.1,
            entropy: -2.0,
            critic_loss: 3.0,
            actor_loss: -4.0,
            updates: 42,
            buffer_size: 1000,
            policy_version: 7,
            learning: true,
        };
        let bytes = cdr_encoding::to_vec::<_, LittleEndian>(&v1).unwrap();
        let status = decode(&bytes);
        assert_eq!(
            status,
            LearnerStatus {
                header: v1.header.clone(),
                gamma_h: 0.98,
                gamma_velocity: -1e-4,
                j_alpha: 0.5,
                alpha: 0.1,
                entropy: -2.0,
                critic_loss: 3.0,
                actor_loss: -4.0,
                updates: 42,
                buffer_size: 1000,
                policy_version: 7,
                learning: true,
                ..LearnerStatus::default()
            }
        );
    }

    #[test]
    fn current_payloads_round_trip_every_field() {
        let status = LearnerStatus {
            learning: true,
            rollbacks: 2,
            best_policy_version: 5,
            best_mean: 0.9,
            current_mean: 0.4,
            window_episodes: 10,
            episodes: 31,
            pauses: 1,
            update_backlog: 3,
            skipped_updates: 8,
            dropped_transitions: 9,
            updates_per_step_effective: 1.5,
            interventions: 12,
            intervening: true,
            ..LearnerStatus::default()
        };
        let bytes = cdr_encoding::to_vec::<_, LittleEndian>(&status).unwrap();
        assert_eq!(decode(&bytes), status);
    }
}
