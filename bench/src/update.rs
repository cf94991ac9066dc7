//! Throughput measurements behind `egtqc bench`: TQC updates per second on Hopper-sized
//! batches, and the machine's own SGEMM rate for calibration.

use std::time::Instant;

use serde::Serialize;

use rayon::prelude::*;

use egtqc_core::nn::matmul::{matmul, View, ViewMut};
use egtqc_core::rng::Rng;
use egtqc_core::tqc::{Batch, Learner};
use egtqc_core::LearnerConfig;

/// Observation size of the benchmark (Gymnasium Hopper).
pub const HOPPER_OBS: usize = 11;
/// Action size of the benchmark (Gymnasium Hopper).
pub const HOPPER_ACT: usize = 3;

/// Result of `egtqc bench update`.
#[derive(Clone, Debug, Serialize)]
pub struct UpdateBench {
    /// Implementation name.
    #[serde(rename = "impl")]
    pub implementation: &'static str,
    /// Number of critics N.
    pub critics: usize,
    /// Threads used.
    pub threads: usize,
    /// Batch size.
    pub batch: usize,
    /// Observation size.
    pub obs_dim: usize,
    /// Action size.
    pub act_dim: usize,
    /// Timed updates.
    pub updates: usize,
    /// Gradient steps per second.
    pub updates_per_s: f64,
    /// Mean milliseconds per update.
    pub ms_per_update: f64,
    /// Floating-point operations of one update (2 per multiply-add, GEMMs only).
    pub flops_per_update: f64,
    /// Achieved GFLOP/s of the update.
    pub update_gflops: f64,
    /// Best SGEMM GFLOP/s measured on this machine with the same threads.
    pub sgemm_peak_gflops: f64,
    /// `update_gflops / sgemm_peak_gflops`.
    pub fraction_of_peak: f64,
    /// Peak resident memory of the process, MB.
    pub peak_rss_mb: f64,
}

/// GEMM multiply-adds of one update, from the layer shapes: policy at s and s′, target
/// critics, critic forward + weight-gradient + hidden input-gradient passes, the critic pass at
/// a_π with input gradients only, and the actor backward.
pub fn update_macs(learner: &Learner) -> f64 {
    let b = learner.config().batch_size;
    let actor = learner.actor().net().shape();
    let critic = learner.critic().shape();
    let fwd = |s: &egtqc_core::nn::EnsembleShape| s.forward_macs(b) as f64;
    // Backward with weight gradients: dW for all layers + dX for all but the first.
    let first =
        |s: &egtqc_core::nn::EnsembleShape| (b * s.members() * s.sizes()[0] * s.sizes()[1]) as f64;
    let bwd_weights = |s: &egtqc_core::nn::EnsembleShape| fwd(s) + (fwd(s) - first(s));
    let actor_macs = 2.0 * fwd(actor) + bwd_weights(actor);
    let critic_macs = fwd(critic) /* target */ + fwd(critic) + bwd_weights(critic) /* critic step */
        + fwd(critic) + fwd(critic) /* actor loss: forward + input gradients */;
    actor_macs + critic_macs
}

/// A memory field of `/proc/self/status` (`VmHWM`, `VmRSS`, …) in MB; 0 where unknown.
fn proc_status_mb(field: &str) -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| {
                    l.strip_prefix(field)
                        .is_some_and(|rest| rest.starts_with(':'))
                })
                .and_then(|l| {
                    l.split_whitespace()
                        .nth(1)
                        .and_then(|kb| kb.parse::<f64>().ok())
                })
        })
        .map_or(0.0, |kb| kb / 1024.0)
}

/// Peak resident set size of this process in MB (Linux `VmHWM`; 0 where unknown).
pub fn peak_rss_mb() -> f64 {
    proc_status_mb("VmHWM")
}

/// Best observed SGEMM rate, in GFLOP/s, of `threads` independent single-threaded products
/// running at once (the way the learner uses the cores), over update-sized and larger squares.
pub fn sgemm_peak_gflops(threads: usize) -> f64 {
    let mut best: f64 = 0.0;
    for &(m, reps) in &[(256, 200), (512, 40), (1024, 6)] {
        let a = vec![0.5f32; m * m];
        let b = vec![0.25f32; m * m];
        let mut outs = vec![vec![0.0f32; m * m]; threads];
        let run = |c: &mut Vec<f32>| {
            for _ in 0..reps {
                matmul(
                    ViewMut::row_major(c, m, m),
                    View::row_major(&a, m, m),
                    View::row_major(&b, m, m),
                    false,
                );
            }
        };
        outs.par_iter_mut().for_each(run);
        for _ in 0..3 {
            let t = Instant::now();
            outs.par_iter_mut().for_each(run);
            let secs = t.elapsed().as_secs_f64();
            best = best.max(2.0 * (m * m * m * reps * threads) as f64 / secs / 1e9);
        }
    }
    best
}

/// Times `updates` TQC updates (after `warmup`) with `critics` critics on Hopper shapes and
/// the paper's network sizes, on `threads` threads.
pub fn bench_update(critics: usize, threads: usize, updates: usize, warmup: usize) -> UpdateBench {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("thread pool");
    // Running inside the pool makes this thread one of its workers, so the shards of an
    // update are handed to the other worker instead of waking two.
    pool.install(|| bench_update_in_pool(critics, threads, updates, warmup))
}

fn bench_update_in_pool(
    critics: usize,
    threads: usize,
    updates: usize,
    warmup: usize,
) -> UpdateBench {
    let config = LearnerConfig {
        critics,
        ..LearnerConfig::default()
    };
    let mut rng = Rng::seed_from_u64(0);
    let mut learner = Learner::new(config, HOPPER_OBS, HOPPER_ACT, &mut rng)
        .expect("valid benchmark config")
        .with_threads(threads);
    let b = learner.config().batch_size;
    let mut batch = Batch::zeros(b, HOPPER_OBS, HOPPER_ACT);
    for v in batch
        .obs
        .iter_mut()
        .chain(batch.next_obs.iter_mut())
        .chain(batch.reward.iter_mut())
    {
        *v = rng.normal() as f32;
    }
    for v in &mut batch.action {
        *v = rng.uniform_range(-1.0, 1.0) as f32;
    }
    for _ in 0..warmup {
        learner.update(&batch, &mut rng);
    }
    let t = Instant::now();
    for _ in 0..updates {
        learner.update(&batch, &mut rng);
    }
    let secs = t.elapsed().as_secs_f64();
    let flops = 2.0 * update_macs(&learner);
    let updates_per_s = updates as f64 / secs;
    let update_gflops = flops * updates_per_s / 1e9;
    let peak = sgemm_peak_gflops(threads);
    UpdateBench {
        implementation: "egtqc",
        critics,
        threads,
        batch: b,
        obs_dim: HOPPER_OBS,
        act_dim: HOPPER_ACT,
        updates,
        updates_per_s,
        ms_per_update: 1e3 * secs / updates as f64,
        flops_per_update: flops,
        update_gflops,
        sgemm_peak_gflops: peak,
        fraction_of_peak: update_gflops / peak,
        peak_rss_mb: peak_rss_mb(),
    }
}

/// Result of `egtqc bench replay`.
#[derive(Clone, Debug, Serialize)]
pub struct ReplayBench {
    /// Transitions stored.
    pub capacity: usize,
    /// Observation size.
    pub obs_dim: usize,
    /// Action size.
    pub act_dim: usize,
    /// Raw bytes of the transitions as f32 (obs, action, reward, next_obs, terminated), MB.
    pub raw_mb: f64,
    /// Growth of the resident set while the buffer was built and filled, MB.
    pub rss_growth_mb: f64,
    /// `rss_growth_mb / raw_mb` (the bound is 1.1).
    pub ratio: f64,
    /// Transitions pushed per second.
    pub pushes_per_s: f64,
    /// Batches of 256 sampled per second.
    pub batches_per_s: f64,
}

/// Fills a replay buffer of `capacity` Hopper-sized transitions and measures its memory and
/// throughput.
pub fn bench_replay(capacity: usize) -> ReplayBench {
    use egtqc_core::replay::{ReplayBuffer, Transition};
    let (o, a) = (HOPPER_OBS, HOPPER_ACT);
    let obs: Vec<f32> = (0..o).map(|i| i as f32 * 0.1).collect();
    let action = vec![0.5f32; a];
    let before = proc_status_mb("VmRSS");
    let mut buf = ReplayBuffer::new(capacity, o, a);
    let t = Instant::now();
    for k in 0..capacity {
        buf.push(Transition {
            obs: &obs,
            action: &action,
            reward: k as f32,
            next_obs: &obs,
            terminated: false,
        })
        .expect("valid transition");
    }
    let pushes_per_s = capacity as f64 / t.elapsed().as_secs_f64();
    let growth = proc_status_mb("VmRSS") - before;
    let mut rng = Rng::seed_from_u64(0);
    let mut batch = Batch::zeros(256, o, a);
    let t = Instant::now();
    let batches = 2000;
    for _ in 0..batches {
        buf.sample_into(&mut batch, &mut rng)
            .expect("buffer is full");
    }
    let raw_mb = buf.storage_bytes() as f64 / (1024.0 * 1024.0);
    ReplayBench {
        capacity,
        obs_dim: o,
        act_dim: a,
        raw_mb,
        rss_growth_mb: growth,
        ratio: growth / raw_mb,
        pushes_per_s,
        batches_per_s: batches as f64 / t.elapsed().as_secs_f64(),
    }
}
