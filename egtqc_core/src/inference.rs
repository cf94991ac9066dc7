//! One observation at a time: what a deployed policy computes for each request.
//!
//! Serving is a different workload from training: one row instead of 256, answered within a
//! control period. [`Inference`] holds the buffers of such a request so that acting and
//! reading the return distribution allocate nothing; `egtqc_node`'s policy and
//! `egtqc bench inference` both run it.

use crate::actor::{Actor, ActorPass};
use crate::critic;
use crate::nn::{Ensemble, Workspace};
use crate::rng::Rng;

/// Buffers for single-observation requests to one actor/critic shape.
#[derive(Clone, Debug)]
pub struct Inference {
    pass: ActorPass,
    critic_ws: Workspace<f32>,
    sorted: Vec<f32>,
}

impl Inference {
    /// Buffers sized for `actor` and `critic` (any networks of the same shapes may be used).
    pub fn new(actor: &Actor, critic: &Ensemble<f32>) -> Self {
        let shape = critic.shape();
        Self {
            pass: actor.pass(1),
            critic_ws: Workspace::new(shape, 1),
            sorted: vec![0.0; shape.members() * shape.output()],
        }
    }

    /// The action for `input` (observation, then goal for goal tasks) in [−1, 1], into `unit`:
    /// `tanh(μ(s))` when `deterministic`, else a sample with noise from `rng`.
    pub fn act(
        &mut self,
        actor: &Actor,
        input: &[f32],
        deterministic: bool,
        rng: &mut Rng,
        unit: &mut [f32],
    ) {
        if deterministic {
            actor.act_deterministic(&mut self.pass, input, unit);
        } else {
            rng.fill_normal(&mut self.pass.noise);
            actor.sample(&mut self.pass, input, 1);
            unit.copy_from_slice(&self.pass.actions[..unit.len()]);
        }
    }

    /// The critics' pooled atoms of Z(input, unit), sorted ascending, truncated to the smallest
    /// `kept` (TQC's truncation; `kept` larger than the pool keeps all).
    pub fn return_atoms(
        &mut self,
        critic: &Ensemble<f32>,
        input: &[f32],
        unit: &[f32],
        kept: usize,
    ) -> &[f32] {
        critic::evaluate(critic, &mut self.critic_ws, input, unit, 1, input.len());
        self.sorted.copy_from_slice(self.critic_ws.output());
        self.sorted.sort_unstable_by(f32::total_cmp);
        &self.sorted[..kept.min(self.sorted.len())]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Learner, LearnerConfig};

    #[test]
    fn requests_match_the_learner_and_keep_the_smallest_atoms() {
        let config = LearnerConfig {
            actor_hidden: vec![16, 16],
            critic_hidden: vec![16, 16],
            critics: 2,
            atoms: 5,
            drop_per_net: 1,
            ..LearnerConfig::default()
        };
        let mut rng = Rng::seed_from_u64(9);
        let mut learner = Learner::new(config.clone(), 4, 2, &mut rng).unwrap();
        let mut inf = Inference::new(learner.actor(), learner.critic());
        let obs = [0.3f32, -0.1, 0.7, 0.2];
        let (mut mine, mut theirs) = ([0.0f32; 2], [0.0f32; 2]);
        inf.act(learner.actor(), &obs, true, &mut rng, &mut mine);
        learner.act(&obs, true, &mut rng, &mut theirs);
        assert_eq!(mine, theirs);

        let atoms = inf
            .return_atoms(learner.critic(), &obs, &mine, config.kept_atoms())
            .to_vec();
        assert_eq!(atoms.len(), config.kept_atoms());
        // The same atoms by hand: every critic output, sorted, the smallest kept.
        let mut ws = Workspace::new(learner.critic().shape(), 1);
        critic::evaluate(learner.critic(), &mut ws, &obs, &mine, 1, 4);
        let mut all = ws.output().to_vec();
        all.sort_by(f32::total_cmp);
        assert_eq!(atoms, all[..config.kept_atoms()]);
    }
}
