//! The TQC critic ensemble and its truncated distributional target.

use crate::nn::{Ensemble, EnsembleShape, Workspace};

/// Shape of N quantile critics `Z_n(s, a) ∈ R^M` on the concatenated (state, action) input.
pub fn critic_shape(obs_dim: usize, act_dim: usize, hidden: &[usize], critics: usize, atoms: usize) -> EnsembleShape {
    let mut sizes = vec![obs_dim + act_dim];
    sizes.extend_from_slice(hidden);
    sizes.push(atoms);
    EnsembleShape::new(critics, sizes)
}

/// Evaluates the ensemble on `(obs, actions)` rows: the output is `rows × (N·M)`.
pub fn evaluate(net: &Ensemble<f32>, ws: &mut Workspace<f32>, obs: &[f32], actions: &[f32], rows: usize, obs_dim: usize) {
    let input_dim = net.shape().input();
    let act_dim = input_dim - obs_dim;
    let input = ws.input_mut();
    for r in 0..rows {
        let row = &mut input[r * input_dim..(r + 1) * input_dim];
        row[..obs_dim].copy_from_slice(&obs[r * obs_dim..(r + 1) * obs_dim]);
        row[obs_dim..].copy_from_slice(&actions[r * act_dim..(r + 1) * act_dim]);
    }
    net.forward(ws, rows);
}

/// The truncated TQC target for one batch.
///
/// For each row the N·M target atoms are pooled and sorted, the smallest `kept` are kept, and
/// `y = r + (1 − terminated)·γ·(z − α·log π(a′|s′))`. Writes `rows × kept` into `target`;
/// `sort_buf` holds one row of atoms.
#[allow(clippy::too_many_arguments)]
pub fn truncated_target(
    next_atoms: &[f32],
    next_log_prob: &[f32],
    reward: &[f32],
    terminated: &[f32],
    gamma: f64,
    alpha: f32,
    kept: usize,
    sort_buf: &mut Vec<f32>,
    target: &mut [f32],
) {
    let rows = reward.len();
    let width = next_atoms.len() / rows;
    let gamma = gamma as f32;
    for r in 0..rows {
        sort_buf.clear();
        sort_buf.extend_from_slice(&next_atoms[r * width..(r + 1) * width]);
        sort_buf.sort_unstable_by(f32::total_cmp);
        let discount = (1.0 - terminated[r]) * gamma;
        let entropy_bonus = alpha * next_log_prob[r];
        for (y, &z) in target[r * kept..(r + 1) * kept].iter_mut().zip(sort_buf.iter()) {
            *y = reward[r] + discount * (z - entropy_bonus);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn target_drops_the_largest_atoms_and_respects_termination() {
        let atoms = [5.0, 1.0, 3.0, 2.0, 9.0, 4.0, /* row 2 */ 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        let mut buf = Vec::new();
        let mut target = [0.0; 8];
        truncated_target(&atoms, &[0.5, 0.5], &[1.0, 7.0], &[0.0, 1.0], 0.5, 2.0, 4, &mut buf, &mut target);
        // Row 1: kept sorted [1,2,3,4]; y = 1 + 0.5·(z − 1).
        assert_eq!(&target[..4], &[1.0, 1.5, 2.0, 2.5]);
        // Row 2 terminated: y = r.
        assert_eq!(&target[4..], &[7.0; 4]);
    }
}
