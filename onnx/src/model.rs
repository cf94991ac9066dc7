//! The policy's computation as ONNX nodes: normalization, actor, scaling, critics.
//!
//! Each part repeats, operator for operator, what egtqc computes (the module docs of
//! `egtqc_core::actor`, `nn::ensemble`, `normalize` and `inference`), in float32 so that
//! runtimes without float64 kernels (TensorRT) run the graph as it is.

use egtqc_core::actor::Actor;
use egtqc_core::naming::{actor_tensors, critic_tensors, NamedRange};
use egtqc_core::nn::Ensemble;
use egtqc_core::normalize::{ObsNormalizer, RunningMeanStd};

use crate::graph::{int_attr, Graph};

/// Finds the tensor `name` of a naming list (the lists name every tensor of their network).
fn tensor<'a>(names: &'a [NamedRange], name: &str) -> &'a NamedRange {
    names
        .iter()
        .find(|t| t.name == name)
        .unwrap_or_else(|| panic!("egtqc_core::naming names {name}"))
}

/// `y = x Wᵀ + b` as one `Gemm(transB = 1)`, PyTorch's `nn.Linear` in ONNX: the weight
/// stays in its `(out, in)` layout.
fn linear(
    g: &mut Graph,
    x: &str,
    params: &[f32],
    weight: &NamedRange,
    bias: &NamedRange,
) -> String {
    let w = g.constant_f32(&weight.name, &weight.shape, &params[weight.range.clone()]);
    let b = g.constant_f32(&bias.name, &bias.shape, &params[bias.range.clone()]);
    let out = bias.name.trim_end_matches(".bias");
    g.node("Gemm", &[x, &w, &b], out, vec![int_attr("transB", 1)])
}

/// One member's MLP: ReLU after every layer but the last. `layer(l)` names layer `l`'s
/// weight and bias; returns the last layer's (pre-activation) output.
fn mlp(
    g: &mut Graph,
    x: &str,
    params: &[f32],
    layers: usize,
    layer: impl Fn(usize) -> (NamedRange, NamedRange),
) -> String {
    let mut h = x.to_string();
    for l in 0..layers {
        let (w, b) = layer(l);
        let z = linear(g, &h, params, &w, &b);
        h = if l + 1 < layers {
            g.node("Relu", &[&z], &format!("{z}.relu"), vec![])
        } else {
            z
        };
    }
    h
}

/// `clip((x − μ) / √(σ² + ε), ±clip)` of the policy input, per part (observation, goal), as
/// `ObsNormalizer::normalize` computes it in float64 and rounds once.
///
/// In float32 the mean is subtracted in two parts, `(x − μ_hi) − μ_lo` with `μ_hi = f32(μ)`
/// and `μ_lo = f32(μ − μ_hi)`: a single `x − f32(μ)` would lose `ulp(μ)/2` before the
/// division by σ, and for statistics such as μ = 100, σ = 0.01 that is 4·10⁻⁴ of a normalized
/// unit, which the network amplifies into the action. With the split, `x − μ_hi` is exact
/// when `x` is near μ (Sterbenz) and the difference keeps float32's relative precision
/// everywhere. (The `μ_lo` step is left out when every μ is a float32 already.)
pub fn normalize(g: &mut Graph, x: &str, n: &ObsNormalizer) -> String {
    let parts: Vec<&RunningMeanStd> = std::iter::once(n.obs()).chain(n.goal()).collect();
    let mean: Vec<f64> = parts.iter().flat_map(|s| s.mean.iter().copied()).collect();
    let var: Vec<f64> = parts.iter().flat_map(|s| s.var.iter().copied()).collect();
    let eps = n.config().epsilon;
    let hi: Vec<f32> = mean.iter().map(|&m| m as f32).collect();
    let lo: Vec<f32> = mean
        .iter()
        .zip(&hi)
        .map(|(&m, &h)| (m - f64::from(h)) as f32)
        .collect();
    let std: Vec<f32> = var.iter().map(|&v| scale_of(v + eps)).collect();
    let d = [mean.len()];
    let hi = g.constant_f32("normalize.mean_hi", &d, &hi);
    let mut centred = g.node("Sub", &[x, &hi], "normalize.centred_hi", vec![]);
    if lo.iter().any(|&l| l != 0.0) {
        let lo = g.constant_f32("normalize.mean_lo", &d, &lo);
        centred = g.node("Sub", &[&centred, &lo], "normalize.centred", vec![]);
    }
    let std = g.constant_f32("normalize.std", &d, &std);
    let z = g.node("Div", &[&centred, &std], "normalize.scaled", vec![]);
    let clip = n.config().clip as f32;
    let min = g.constant_f32("normalize.clip_min", &[], &[-clip]);
    let max = g.constant_f32("normalize.clip_max", &[], &[clip]);
    g.node("Clip", &[&z, &min, &max], "normalized", vec![])
}

/// `f32(√s)`, kept positive when √s is positive but below float32's range: egtqc divides by
/// the float64 value, so a tiny σ sends every `x ≠ μ` to ±clip and `x = μ` to 0, and the
/// smallest float32 does the same where 0 would turn `x = μ` into NaN.
fn scale_of(s: f64) -> f32 {
    let root = s.sqrt();
    if root > 0.0 {
        (root as f32).max(f32::from_bits(1))
    } else {
        root as f32
    }
}

/// The deterministic action in [−1, 1], `tanh(μ(s))`, as `Actor::act_deterministic`: the
/// hidden layers, then only the `mu` half of the last layer (the `log_std` half does not
/// enter the deterministic action, so it is not exported).
pub fn actor(g: &mut Graph, x: &str, actor: &Actor) -> String {
    let net = actor.net();
    let names = actor_tensors(net.shape(), "actor");
    let hidden = net.shape().layers() - 1;
    let layer = |l: usize| {
        let prefix = if l < hidden {
            format!("actor.l{l}")
        } else {
            "actor.mu".into()
        };
        (
            tensor(&names, &format!("{prefix}.weight")).clone(),
            tensor(&names, &format!("{prefix}.bias")).clone(),
        )
    };
    let mu = mlp(g, x, net.params(), hidden + 1, layer);
    g.node("Tanh", &[&mu], "unit_action", vec![])
}

/// `low + (a + 1)/2 · (high − low)` (`EnvSpec::scale_action`) as `a · half + mid` with
/// `half = (high − low)/2`, `mid = (low + high)/2`: the same value, one rounding fewer, and
/// exactly `a` for bounds of [−1, 1].
pub fn scale(g: &mut Graph, unit: &str, low: &[f64], high: &[f64], output: &str) -> String {
    let half: Vec<f32> = low
        .iter()
        .zip(high)
        .map(|(l, h)| (0.5 * (h - l)) as f32)
        .collect();
    let mid: Vec<f32> = low
        .iter()
        .zip(high)
        .map(|(l, h)| (0.5 * (l + h)) as f32)
        .collect();
    let d = [low.len()];
    let half = g.constant_f32("action.half_range", &d, &half);
    let mid = g.constant_f32("action.mid", &d, &mid);
    let spread = g.node("Mul", &[unit, &half], "action.spread", vec![]);
    g.node("Add", &[&spread, &mid], output, vec![])
}

/// The truncated return distribution of `(input, unit action)`, as
/// `Inference::return_atoms`: every critic on `concat(input, action)`, their atoms pooled,
/// the smallest `kept` in ascending order. `TopK(largest = 0, sorted = 1)` is exactly that
/// (opset 17 has no Sort; TopK with K = kept is its truncated form).
pub fn return_atoms(
    g: &mut Graph,
    input: &str,
    unit: &str,
    critic: &Ensemble<f32>,
    kept: usize,
    output: &str,
) -> String {
    let shape = critic.shape();
    let names = critic_tensors(shape, "critic");
    let sa = g.node(
        "Concat",
        &[input, unit],
        "critic.input",
        vec![int_attr("axis", 1)],
    );
    let mut members = Vec::new();
    for n in 0..shape.members() {
        let layer = |l: usize| {
            let prefix = format!("critic.{n}.l{l}");
            (
                tensor(&names, &format!("{prefix}.weight")).clone(),
                tensor(&names, &format!("{prefix}.bias")).clone(),
            )
        };
        members.push(mlp(g, &sa, critic.params(), shape.layers(), layer));
    }
    let refs: Vec<&str> = members.iter().map(String::as_str).collect();
    let pooled = g.node("Concat", &refs, "critic.atoms", vec![int_attr("axis", 1)]);
    let k = g.constant_i64("critic.kept", &[1], &[kept as i64]);
    g.node_n(
        "TopK",
        &[&pooled, &k],
        &[output, &format!("{output}.index")],
        vec![
            int_attr("axis", -1),
            int_attr("largest", 0),
            int_attr("sorted", 1),
        ],
    );
    output.into()
}
