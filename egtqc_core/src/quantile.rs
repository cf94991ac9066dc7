//! The quantile Huber loss of QR-DQN/TQC, with its gradient.

use num_traits::Float;

/// Weighted Huber loss of one pair and its slope w.r.t. δ, without branches:
/// Huber(δ) = c·(|δ| − c/2) with c = clip(δ, −1, 1), weight |τ − 1{δ<0}|.
#[inline(always)]
fn pair<T: Float>(delta: T, tau: T, half: T) -> (T, T) {
    let one = T::one();
    // Plain selects rather than `max`/`min` (whose NaN rules block vectorisation).
    let clipped = if delta > one {
        one
    } else if delta < -one {
        -one
    } else {
        delta
    };
    let negative = delta < T::zero();
    let weight = if negative { one - tau } else { tau };
    let c = clipped.abs();
    (weight * c * (delta.abs() - half * c), weight * clipped)
}

/// Mean quantile Huber loss (κ = 1) between predicted atoms and target atoms, and its gradient.
///
/// `current` is `rows × (members·atoms)` (the critics' atoms, member-major inside a row; atom
/// `m` of every member estimates the quantile τ_m = (2m+1)/(2·atoms)), `target` is
/// `rows × kept`. The loss is averaged over all `rows·members·atoms·kept` pairs, as sb3-contrib
/// does, so its scale does not depend on N or M. Writes d(loss)/d(current) into `grad`.
pub fn quantile_huber_loss<T: Float>(
    current: &[T],
    target: &[T],
    rows: usize,
    atoms: usize,
    grad: &mut [T],
) -> T {
    let width = current.len() / rows;
    let kept = target.len() / rows;
    assert_eq!(
        width * rows,
        current.len(),
        "current atoms do not tile the rows"
    );
    assert_eq!(
        kept * rows,
        target.len(),
        "target atoms do not tile the rows"
    );
    assert_eq!(
        width % atoms,
        0,
        "row width is not a multiple of the atom count"
    );
    assert_eq!(grad.len(), current.len(), "gradient buffer size mismatch");
    let scale = T::one() / T::from(rows * width * kept).expect("count fits");
    let half = T::from(0.5).expect("constant");
    let two_m = T::from(2 * atoms).expect("count fits");
    let taus: Vec<T> = (0..width)
        .map(|col| T::from(2 * (col % atoms) + 1).expect("count fits") / two_m)
        .collect();
    // Per-atom accumulators: the inner loop runs across the atoms of a row, which are
    // independent, so it vectorises without reordering any sum.
    let mut loss_acc = vec![T::zero(); width];
    let mut total = T::zero();
    for ((z_row, y_row), g_row) in current
        .chunks_exact(width)
        .zip(target.chunks_exact(kept))
        .zip(grad.chunks_exact_mut(width))
    {
        loss_acc.iter_mut().for_each(|l| *l = T::zero());
        g_row.iter_mut().for_each(|g| *g = T::zero());
        for &y in y_row {
            for (((&z, &tau), l), g) in z_row
                .iter()
                .zip(&taus)
                .zip(loss_acc.iter_mut())
                .zip(g_row.iter_mut())
            {
                let (loss, slope) = pair(y - z, tau, half);
                *l = *l + loss;
                *g = *g + slope;
            }
        }
        for (l, g) in loss_acc.iter().zip(g_row.iter_mut()) {
            total = total + *l;
            // d/dz of Huber(y − z) is −clip(δ, −1, 1).
            *g = -*g * scale;
        }
    }
    total * scale
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    #[test]
    fn single_pair_values_follow_the_definition() {
        // One atom of M = 2 (τ = 0.25) against one target: δ = 3 → weight τ, Huber 2.5.
        let mut g = [0.0f64; 2];
        let l = quantile_huber_loss(&[0.0, 10.0], &[3.0], 1, 2, &mut g);
        // Atom 1 (τ = 0.75): δ = −7 → weight 0.25, Huber 6.5. Mean over 2 pairs.
        assert!((l - (0.25 * 2.5 + 0.25 * 6.5) / 2.0).abs() < 1e-12);
        assert!((g[0] - (-0.25 / 2.0)).abs() < 1e-12);
        assert!((g[1] - (0.25 / 2.0)).abs() < 1e-12);
    }

    #[test]
    fn gradient_matches_central_differences() {
        let mut rng = Rng::seed_from_u64(9);
        let (rows, members, atoms, kept) = (4, 3, 5, 11);
        let current: Vec<f64> = (0..rows * members * atoms)
            .map(|_| 2.0 * rng.normal())
            .collect();
        let target: Vec<f64> = (0..rows * kept).map(|_| 2.0 * rng.normal()).collect();
        let mut g = vec![0.0; current.len()];
        quantile_huber_loss(&current, &target, rows, atoms, &mut g);
        let mut scratch = vec![0.0; current.len()];
        let h = 1e-6;
        for i in 0..current.len() {
            let mut c = current.clone();
            c[i] += h;
            let up = quantile_huber_loss(&c, &target, rows, atoms, &mut scratch);
            c[i] -= 2.0 * h;
            let down = quantile_huber_loss(&c, &target, rows, atoms, &mut scratch);
            let fd = (up - down) / (2.0 * h);
            assert!((fd - g[i]).abs() < 1e-7, "atom {i}: fd {fd} vs {}", g[i]);
        }
    }

    #[test]
    fn minimiser_of_one_atom_is_its_quantile() {
        // With a single atom (τ = 0.5) the loss is minimised at the targets' median.
        let targets: Vec<f64> = vec![-3.0, -1.0, 0.5, 2.0, 9.0];
        let mut g = [0.0];
        let loss_at = |z: f64, g: &mut [f64; 1]| quantile_huber_loss(&[z], &targets, 1, 1, g);
        let median = loss_at(0.5, &mut g);
        assert!(g[0].abs() < 1e-12);
        assert!(loss_at(0.0, &mut g) > median && loss_at(1.0, &mut g) > median);
    }
}
