//! The egtqc_msgs interfaces (`../msg`, `../srv`).

use crate::Header;
use serde::{Deserialize, Serialize};

/// `egtqc_msgs/msg/Observation`: one control step as the simulator or robot saw it.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Observation {
    pub header: Header,
    pub observation: Vec<f64>,
    pub achieved_goal: Vec<f64>,
    pub desired_goal: Vec<f64>,
    pub applied_action: Vec<f64>,
    pub reward: f64,
    pub terminated: bool,
    pub truncated: bool,
    pub episode: u32,
    pub step: u32,
}

/// `egtqc_msgs/msg/LearnerStatus`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct LearnerStatus {
    pub header: Header,
    pub gamma_h: f64,
    pub gamma_velocity: f64,
    pub j_alpha: f64,
    pub alpha: f64,
    pub entropy: f64,
    pub critic_loss: f64,
    pub actor_loss: f64,
    pub updates: u64,
    pub buffer_size: u64,
    pub policy_version: u64,
    pub learning: bool,
}

/// `egtqc_msgs/srv/GetAction` request.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct GetActionRequest {
    pub observation: Vec<f64>,
    pub desired_goal: Vec<f64>,
    pub deterministic: bool,
}

/// `egtqc_msgs/srv/GetAction` response.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct GetActionResponse {
    pub success: bool,
    pub message: String,
    pub action: Vec<f64>,
    pub return_mean: f64,
    pub return_std: f64,
    pub return_atoms: Vec<f64>,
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
