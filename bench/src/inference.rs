//! Single-observation latency behind `egtqc bench inference`: what one request to a deployed
//! policy costs, with the task's own sizes and the default networks (2×256, N = 2, M = 25).
//!
//! Two measurements, each the per-call wall time of `calls` calls after a warm-up:
//! * `action`: the deterministic action `tanh(μ(s))`, actor only — a control loop's cost;
//! * `decide`: the action plus the critics' truncated return distribution, what the node's
//!   `get_action` service computes ([`Inference`], the same code `egtqc_node` runs).

use std::time::Instant;

use serde::Serialize;

use egtqc_core::env::{EnvError, TaskInterface};
use egtqc_core::inference::Inference;
use egtqc_core::rng::Rng;
use egtqc_core::{Learner, LearnerConfig};

/// Result of `egtqc bench inference`.
#[derive(Clone, Debug, Serialize)]
pub struct InferenceBench {
    /// Implementation name.
    #[serde(rename = "impl")]
    pub implementation: &'static str,
    /// Registry name of the task.
    pub task: String,
    /// Policy input size (observation + goal).
    pub input_dim: usize,
    /// Action size.
    pub act_dim: usize,
    /// Timed calls per measurement.
    pub calls: usize,
    /// Median µs of a deterministic action (actor only).
    pub action_p50_us: f64,
    /// 99th percentile µs of a deterministic action.
    pub action_p99_us: f64,
    /// Median µs of an action with its return distribution.
    pub decide_p50_us: f64,
    /// 99th percentile µs of an action with its return distribution.
    pub decide_p99_us: f64,
}

/// The `q`-quantile of `samples` (sorted in place), in µs.
fn quantile_us(samples: &mut [f64], q: f64) -> f64 {
    samples.sort_by(f64::total_cmp);
    let i = ((samples.len() - 1) as f64 * q).round() as usize;
    samples[i] * 1e6
}

/// Times `calls` calls of `f` (after `calls / 10` untimed ones), one sample per call.
fn per_call(calls: usize, mut f: impl FnMut(usize)) -> Vec<f64> {
    for i in 0..calls / 10 {
        f(i);
    }
    (0..calls)
        .map(|i| {
            let t = Instant::now();
            f(i);
            t.elapsed().as_secs_f64()
        })
        .collect()
}

/// Measures both request kinds for `task` with freshly initialised default networks, on the
/// calling thread. Observations are drawn once up front and cycled, so their generation is not
/// timed.
///
/// # Errors
/// The task is unknown or cannot be built.
pub fn bench_inference(task: &str, calls: usize) -> Result<InferenceBench, EnvError> {
    let env = egtqc_tasks::make(task)?;
    let interface = TaskInterface::of(env.as_ref());
    let (input_dim, act_dim) = (interface.policy_input_dim(), interface.act_dim());
    let config = LearnerConfig::default();
    let kept = config.kept_atoms();
    let mut rng = Rng::seed_from_u64(0);
    let learner = Learner::new(config, input_dim, act_dim, &mut rng)
        .expect("the default learner configuration is valid");
    let inputs: Vec<Vec<f32>> = (0..64)
        .map(|_| (0..input_dim).map(|_| rng.normal() as f32).collect())
        .collect();
    let mut buffers = Inference::new(learner.actor(), learner.critic());
    let mut unit = vec![0.0f32; act_dim];
    let mut sink = 0.0f32;

    let mut action = per_call(calls, |i| {
        buffers.act(learner.actor(), &inputs[i % 64], true, &mut rng, &mut unit);
        sink += unit[0];
    });
    let mut decide = per_call(calls, |i| {
        let input = &inputs[i % 64];
        buffers.act(learner.actor(), input, true, &mut rng, &mut unit);
        sink += buffers.return_atoms(learner.critic(), input, &unit, kept)[0];
    });
    std::hint::black_box(sink);
    Ok(InferenceBench {
        implementation: "egtqc",
        task: task.to_string(),
        input_dim,
        act_dim,
        calls,
        action_p50_us: quantile_us(&mut action, 0.5),
        action_p99_us: quantile_us(&mut action, 0.99),
        decide_p50_us: quantile_us(&mut decide, 0.5),
        decide_p99_us: quantile_us(&mut decide, 0.99),
    })
}
