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
