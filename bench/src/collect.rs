//! Environment-step throughput behind `egtqc bench env` (one task, uniformly random actions
//! inside the bounds, resetting at episode end, timing only `reset` and `step`) and
//! `egtqc bench collect` (the trainer's collection with parallel copies, wall clock).

use std::time::{Duration, Instant};

use serde::Serialize;

use egtqc_core::collector::{uniform_action, CollectError, Collector};
use egtqc_core::env::EnvError;
use egtqc_core::her::HerConfig;
use egtqc_core::memory::Memory;
use egtqc_core::rng::Rng;

/// Result of `egtqc bench env`.
#[derive(Clone, Debug, Serialize)]
pub struct EnvBench {
    /// Implementation name.
    #[serde(rename = "impl")]
    pub implementation: &'static str,
    /// Registry name of the task.
    pub task: String,
    /// Timed steps.
    pub steps: usize,
    /// Environment steps per second (time spent in `reset` included).
    pub steps_per_s: f64,
    /// Episode resets, the initial one included.
    pub resets: usize,
}

/// Steps `task` `steps` times with seeded uniformly random actions inside the action bounds,
/// resetting (with seeds `seed`, `seed + 1`, …) whenever an episode terminates or is truncated.
/// Only the `reset` and `step` calls are timed; drawing actions is not.
///
/// # Errors
/// The task cannot be built, or a step fails.
pub fn bench_env(task: &str, steps: usize, seed: u64) -> Result<EnvBench, EnvError> {
    let mut env = egtqc_tasks::make(task)?;
    let spec = env.spec().clone();
    let mut rng = Rng::seed_from_u64(seed);
    let mut action = vec![0.0; spec.act_dim()];
    let mut timed = Duration::ZERO;

    let t = Instant::now();
    env.reset(seed);
    timed += t.elapsed();
    let mut resets = 1;
    for _ in 0..steps {
        for ((a, &lo), &hi) in action
            .iter_mut()
            .zip(&spec.action_low)
            .zip(&spec.action_high)
        {
            *a = rng.uniform_range(lo, hi);
        }
        let t = Instant::now();
        let r = env.step(&action)?;
        if r.terminated || r.truncated {
            env.reset(seed.wrapping_add(resets as u64));
            resets += 1;
        }
        timed += t.elapsed();
    }
    let secs = timed.as_secs_f64();
    Ok(EnvBench {
        implementation: "egtqc",
        task: task.to_string(),
        steps,
        steps_per_s: if secs > 0.0 {
            steps as f64 / secs
        } else {
            f64::INFINITY
        },
        resets,
    })
}

/// Result of `egtqc bench collect`: what the trainer's [`Collector`] gathers per second.
#[derive(Clone, Debug, Serialize)]
pub struct CollectBench {
    /// Registry name of the task.
    pub task: String,
    /// Copies stepped in parallel.
    pub envs: usize,
    /// Environment steps gathered (over all copies).
    pub steps: usize,
    /// Environment steps per second, wall clock: acting (random), stepping, storing.
    pub steps_per_s: f64,
}

/// Gathers `steps` environment steps of `task` with `envs` parallel copies and uniformly
/// random actions into a replay buffer, as the trainer's collection does (without learning).
///
/// # Errors
/// The task cannot be built, or a step fails.
pub fn bench_collect(
    task: &str,
    envs: usize,
    steps: usize,
    seed: u64,
) -> Result<CollectBench, CollectError> {
    let mut c = Collector::new(&egtqc_tasks::Registry, task, envs)?;
    let mut memory = Memory::new(
        steps.max(1),
        c.spec().obs_dim,
        c.spec().act_dim(),
        c.goal_dim(),
        HerConfig::default(),
    );
    let mut rng = Rng::seed_from_u64(seed);
    let t = Instant::now();
    let mut done = 0;
    while done < steps {
        let k = envs.min(steps - done);
        c.step(k, &mut rng, uniform_action, &mut memory)?;
        done += k;
    }
    let secs = t.elapsed().as_secs_f64();
    Ok(CollectBench {
        task: task.to_string(),
        envs,
        steps,
        steps_per_s: if secs > 0.0 {
            steps as f64 / secs
        } else {
            f64::INFINITY
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pendulum_resets_at_the_time_limit() {
        let r = bench_env("pendulum", 450, 3).unwrap();
        assert_eq!(r.implementation, "egtqc");
        assert_eq!((r.task.as_str(), r.steps), ("pendulum", 450));
        // Pendulum-v1 truncates at 200 steps: resets at 0, 200 and 400.
        assert_eq!(r.resets, 3);
        assert!(r.steps_per_s > 0.0);
        let j = serde_json::to_value(&r).unwrap();
        assert_eq!(j["impl"], "egtqc");
        assert!(j["steps_per_s"].is_number());
    }

    #[test]
    fn unknown_task_is_an_error() {
        assert!(matches!(
            bench_env("nope", 10, 0),
            Err(EnvError::UnknownTask { .. })
        ));
    }
}
