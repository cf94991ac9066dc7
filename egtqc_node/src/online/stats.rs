//! The learner's numbers as the node reads them for `/egtqc_policy/status`, diagnostics and
//! the exit summary: written by the learner thread, read through the board and by `settle`.

use egtqc_summary::AutosaveTotals;

/// Numbers for `/egtqc_policy/status`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LearnerStats {
    /// The learned discount γ_H.
    pub gamma_h: f64,
    /// Its velocity (the discount's optimiser state).
    pub gamma_velocity: f64,
    /// The temperature loss J(α) of the last update.
    pub j_alpha: f64,
    /// The entropy temperature α.
    pub alpha: f64,
    /// The policy's entropy estimate of the last update.
    pub entropy: f64,
    /// Critic loss of the last update.
    pub critic_loss: f64,
    /// Actor loss of the last update.
    pub actor_loss: f64,
    /// Gradient steps taken (including the checkpoint's).
    pub updates: u64,
    /// Transitions in the replay buffer.
    pub buffer_size: u64,
    /// Version of the newest published weights.
    pub policy_version: u64,
    /// Transitions stored since the start.
    pub transitions: u64,
    /// Transitions dropped because the channel was full.
    pub dropped_transitions: u64,
    /// Updates owed beyond the backlog cap, never run.
    pub skipped_updates: u64,
    /// Breaks in the observation stream (lost messages).
    pub gaps: u64,
    /// Updates owed right now.
    pub update_backlog: u64,
    /// Updates run per stored transition over the last [`RATE_WINDOW`](super::RATE_WINDOW)
    /// with transitions.
    pub updates_per_step_effective: f64,
    /// Updates `adaptive_updates` ran beyond `updates_per_step`.
    pub extra_updates: u64,
    /// Rollbacks the learner applied.
    pub rollbacks: u64,
    /// What the autosaves did.
    pub autosave: AutosaveTotals,
}
