//! The TQC critic ensemble and its truncated distributional target.

use crate::nn::{Ensemble, EnsembleShape, Workspace};

/// Shape of N quantile critics `Z_n(s, a) ∈ R^M` on the concatenated (state, action) input.
pub fn critic_shape(
    obs_dim: usize,
    act_dim: usize,
    hidden: &[usize],
    critics: usize,
    atoms: usize,
) -> EnsembleShape {
    let mut sizes = vec![obs_dim + act_dim];
    sizes.extend_from_slice(hidden);
    sizes.push(atoms);
    EnsembleShape::new(critics, sizes)
}

/// Evaluates the ensemble on `(obs, actions)` rows: the output is `rows × (N·M)`.
pub fn evaluate(
    net: &Ensemble<f32>,
    ws: &mut Workspace<f32>,
    obs: &[f32],
    actions: &[f32],
    rows: usize,
    obs_dim: usize,
) {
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

/// The first half of the truncated TQC target: per row, pool the N·M target atoms, sort, keep
/// the smallest `kept`, and subtract the entropy bonus: `out = z_(i) − α·log π(a′|s′)`.
/// `sort_buf` holds one row of atoms.
pub fn sorted_truncated_atoms(
    next_atoms: &[f32],
    next_log_prob: &[f32],
    alpha: f32,
    kept: usize,
    sort_buf: &mut Vec<f32>,
    out: &mut [f32],
) {
    let rows = next_log_prob.len();
    let width = next_atoms.len() / rows;
    for r in 0..rows {
        sort_buf.clear();
        sort_buf.extend_from_slice(&next_atoms[r * width..(r + 1) * width]);
        sort_buf.sort_unstable_by(f32::total_cmp);
        let bonus = alpha * next_log_prob[r];
        for (y, &z) in out[r * kept..(r + 1) * kept]
            .iter_mut()
            .zip(sort_buf.iter())
        {
            *y = z - bonus;
        }
    }
}

/// The second half: `y = r + (1 − terminated)·γ·atoms`, in place. Split from the first so the
/// atoms can be computed before this step's γ_H is known.
pub fn apply_bellman(atoms: &mut [f32], reward: &[f32], terminated: &[f32], gamma: f64) {
    let kept = atoms.len() / reward.len();
    let gamma = gamma as f32;
    for ((row, &r), &done) in atoms.chunks_exact_mut(kept).zip(reward).zip(terminated) {
        let discount = (1.0 - done) * gamma;
        for y in row {
            *y = r + discount * *y;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn target_drops_the_largest_atoms_and_respects_termination() {
        let atoms = [
            5.0, 1.0, 3.0, 2.0, 9.0, 4.0, /* row 2 */ 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
        ];
        let mut buf = Vec::new();
        let mut target = [0.0; 8];
        sorted_truncated_atoms(&atoms, &[0.5, 0.5], 2.0, 4, &mut buf, &mut target);
        apply_bellman(&mut target, &[1.0, 7.0], &[0.0, 1.0], 0.5);
        // Row 1: kept sorted [1,2,3,4]; y = 1 + 0.5·(z − 1).
        assert_eq!(&target[..4], &[1.0, 1.5, 2.0, 2.5]);
        // Row 2 terminated: y = r.
        assert_eq!(&target[4..], &[7.0; 4]);
    }
}
