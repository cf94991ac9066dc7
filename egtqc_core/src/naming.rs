//! PyTorch-style names for the tensors inside flat parameter buffers.
//!
//! Checkpoints and reference tests address parameters as `actor.l0.weight`,
//! `actor.mu.bias`, `critic.1.l2.weight`, … — the names a PyTorch module tree would give them —
//! while training keeps them in one buffer per network. The actor's last layer is stored as
//! one `2A × h` block and named as the two heads `mu` and `log_std`, its row halves.

use std::ops::Range;

use crate::nn::EnsembleShape;

/// One named tensor inside a flat buffer.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct NamedRange {
    /// PyTorch-style name.
    pub name: String,
    /// Elements in the flat buffer.
    pub range: Range<usize>,
    /// Tensor shape (`[out, in]` for weights, `[out]` for biases).
    pub shape: Vec<usize>,
}

/// Names of an actor network (`prefix.l{i}` hidden layers, `prefix.mu`, `prefix.log_std`).
pub fn actor_tensors(shape: &EnsembleShape, prefix: &str) -> Vec<NamedRange> {
    let mut out = Vec::new();
    let last = shape.layers() - 1;
    for l in 0..last {
        push_layer(&mut out, shape, l, 0, &format!("{prefix}.l{l}"));
    }
    let (fan_in, width) = (shape.sizes()[last], shape.output());
    let act = width / 2;
    let w = shape.weight_range(last, 0);
    let b = shape.bias_range(last, 0);
    for (head, k) in [("mu", 0), ("log_std", 1)] {
        out.push(NamedRange {
            name: format!("{prefix}.{head}.weight"),
            range: w.start + k * act * fan_in..w.start + (k + 1) * act * fan_in,
            shape: vec![act, fan_in],
        });
        out.push(NamedRange {
            name: format!("{prefix}.{head}.bias"),
            range: b.start + k * act..b.start + (k + 1) * act,
            shape: vec![act],
        });
    }
    out
}

/// Names of a critic ensemble (`prefix.{n}.l{i}`).
pub fn critic_tensors(shape: &EnsembleShape, prefix: &str) -> Vec<NamedRange> {
    let mut out = Vec::new();
    for n in 0..shape.members() {
        for l in 0..shape.layers() {
            push_layer(&mut out, shape, l, n, &format!("{prefix}.{n}.l{l}"));
        }
    }
    out
}

fn push_layer(
    out: &mut Vec<NamedRange>,
    shape: &EnsembleShape,
    layer: usize,
    member: usize,
    name: &str,
) {
    let (fan_in, fan_out) = (shape.sizes()[layer], shape.sizes()[layer + 1]);
    out.push(NamedRange {
        name: format!("{name}.weight"),
        range: shape.weight_range(layer, member),
        shape: vec![fan_out, fan_in],
    });
    out.push(NamedRange {
        name: format!("{name}.bias"),
        range: shape.bias_range(layer, member),
        shape: vec![fan_out],
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_cover_each_buffer_exactly_once() {
        for (shape, names) in [
            (
                EnsembleShape::new(1, vec![5, 8, 8, 4]),
                actor_tensors as fn(&EnsembleShape, &str) -> Vec<NamedRange>,
            ),
            (EnsembleShape::new(3, vec![7, 8, 8, 5]), critic_tensors),
        ] {
            let mut seen = vec![0; shape.param_count()];
            for t in names(&shape, "x") {
                assert_eq!(
                    t.range.len(),
                    t.shape.iter().product::<usize>(),
                    "{}",
                    t.name
                );
                for i in t.range {
                    seen[i] += 1;
                }
            }
            assert!(seen.iter().all(|&s| s == 1));
        }
        let names: Vec<String> = actor_tensors(&EnsembleShape::new(1, vec![5, 8, 4]), "actor")
            .into_iter()
            .map(|t| t.name)
            .collect();
        assert_eq!(
            names,
            [
                "actor.l0.weight",
                "actor.l0.bias",
                "actor.mu.weight",
                "actor.mu.bias",
                "actor.log_std.weight",
                "actor.log_std.bias"
            ]
        );
    }
}
