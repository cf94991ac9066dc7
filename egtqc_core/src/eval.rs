//! Deterministic evaluation of a policy on a task.

use crate::env::{Env, EnvError};
use crate::tqc::Learner;

/// Returns of a set of evaluation episodes.
#[derive(Clone, Debug, PartialEq)]
pub struct EvalResult {
    /// Undiscounted return of each episode.
    pub returns: Vec<f64>,
    /// Whether each episode's last step reached its goal (goal tasks only).
    pub successes: Option<Vec<bool>>,
}

impl EvalResult {
    /// Mean return.
    pub fn mean(&self) -> f64 {
        self.returns.iter().sum::<f64>() / self.returns.len().max(1) as f64
    }

    /// Fraction of successful episodes (goal tasks only).
    pub fn success_rate(&self) -> Option<f64> {
        self.successes
            .as_ref()
            .map(|s| s.iter().filter(|&&x| x).count() as f64 / s.len().max(1) as f64)
    }

    /// Population standard deviation of the returns.
    pub fn std(&self) -> f64 {
        let m = self.mean();
        (self.returns.iter().map(|r| (r - m).powi(2)).sum::<f64>()
            / self.returns.len().max(1) as f64)
            .sqrt()
    }
}

/// Seed of evaluation episode `i` of a run seeded `seed`: fixed across evaluations so curves
/// compare like with like, and far from the training episodes' seeds.
pub fn eval_seed(seed: u64, i: usize) -> u64 {
    seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ (0xE7A1_0000_0000_0000 + i as u64)
}

/// Runs `episodes` episodes with the deterministic policy tanh(μ(s)); goal tasks feed the
/// observation followed by the desired goal and report success at the last step (as
/// Gymnasium-Robotics' `is_success`).
///
/// # Errors
/// An environment error (which would mean a bug: the policy's actions are finite and sized).
pub fn evaluate(
    learner: &mut Learner,
    env: &mut dyn Env,
    episodes: usize,
    seed: u64,
) -> Result<EvalResult, EnvError> {
    let spec = env.spec().clone();
    let goal_dim = env.as_goal_env().map_or(0, |g| g.goal_dim());
    let mut unit = vec![0.0f32; spec.act_dim()];
    let mut action = vec![0.0f64; spec.act_dim()];
    let mut input = vec![0.0f32; spec.obs_dim + goal_dim];
    let mut rng = crate::rng::Rng::seed_from_u64(0); // unused by deterministic actions
    let mut returns = Vec::with_capacity(episodes);
    let mut successes = (goal_dim > 0).then(|| Vec::with_capacity(episodes));
    for i in 0..episodes {
        let mut obs = env.reset(eval_seed(seed, i));
        let mut total = 0.0;
        loop {
            for (d, s) in input.iter_mut().zip(&obs) {
                *d = *s as f32;
            }
            if let Some(g) = env.as_goal_env() {
                for (d, s) in input[spec.obs_dim..].iter_mut().zip(g.desired_goal()) {
                    *d = *s as f32;
                }
            }
            learner.act(&input, true, &mut rng, &mut unit);
            spec.scale_action(&unit, &mut action);
            let step = env.step(&action)?;
            total += step.reward;
            if step.terminated || step.truncated {
                if let (Some(s), Some(g)) = (successes.as_mut(), env.as_goal_env()) {
                    s.push(g.is_success(g.achieved_goal(), g.desired_goal()));
                }
                break;
            }
            obs = step.obs;
        }
        returns.push(total);
    }
    Ok(EvalResult { returns, successes })
}
