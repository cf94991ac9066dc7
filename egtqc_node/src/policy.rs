//! The serving side of the policy: a copy of actor and critic that answers requests while the
//! learner trains its own, swapped in whole when the learner publishes a new version.
//!
//! Snapshots are shared (`Arc`): the serving core keeps the one that began each episode and
//! the best one served so far without copying weights, and a rollback hands the best one back
//! to the learner thread.
//!
//! A policy trained with observation normalization (`[train.normalize]`) only makes sense on
//! normalized inputs: its snapshot carries the statistics of the moment it was made, and
//! [`Policy::decide`] rescales a copy of each request's input with them before actor and
//! critic see it, exactly as [`Learner::act`] does, so the node serves what `egtqc eval`
//! computes. Without statistics the raw input goes in, as before normalization existed.

use std::sync::Arc;

use egtqc_core::actor::Actor;
use egtqc_core::env::EnvSpec;
use egtqc_core::inference::Inference;
use egtqc_core::nn::Ensemble;
use egtqc_core::normalize::ObsNormalizer;
use egtqc_core::rng::Rng;
use egtqc_core::Learner;
use thiserror::Error;

/// A request the policy cannot answer.
#[derive(Debug, Error, PartialEq)]
pub enum PolicyError {
    /// The observation has the wrong length.
    #[error("observation has {got} values, the policy expects {expected}")]
    ObservationLength {
        /// Given.
        got: usize,
        /// The task's observation size.
        expected: usize,
    },
    /// The desired goal has the wrong length.
    #[error("desired_goal has {got} values, the task's goals have {expected}")]
    GoalLength {
        /// Given.
        got: usize,
        /// The task's goal size (0 for plain tasks).
        expected: usize,
    },
    /// NaN or infinite input.
    #[error("{field}[{index}] is not finite ({value})")]
    NonFinite {
        /// `observation` or `desired_goal`.
        field: &'static str,
        /// Position of the value.
        index: usize,
        /// The value.
        value: f64,
    },
}

/// The weights of one policy version: what serving needs (actor, critic) and what the learner
/// needs to continue from them after a rollback (target critic, α, γ_H and its velocity).
#[derive(Clone, Debug)]
pub struct Snapshot {
    /// The actor.
    pub actor: Actor,
    /// The critic ensemble (for the return distribution).
    pub critic: Ensemble<f32>,
    /// The target critics of the learner when it published this version.
    pub critic_target: Ensemble<f32>,
    /// log α of the learner when it published this version.
    pub log_alpha: f32,
    /// γ_H of the learner when it published this version.
    pub gamma: f64,
    /// The discount's velocity v then.
    pub velocity: f64,
    /// Version number (1: the checkpoint's weights; each publication adds 1).
    pub version: u64,
    /// Rollbacks the learner had applied when it made this snapshot: the serving core drops
    /// snapshots of an older epoch, made from weights it has just rolled back from.
    pub epoch: u64,
    /// The learner's input statistics when it made this snapshot (`None`: it acts on raw
    /// inputs). Serving normalizes with them; a rollback hands them back to the learner, so
    /// weights and the inputs they were trained on stay together.
    pub normalizer: Option<ObsNormalizer>,
}

impl Snapshot {
    /// Copies the learner's current networks, controllers and input statistics (epoch 0).
    pub fn of(learner: &Learner, version: u64) -> Self {
        Self {
            actor: learner.actor().clone(),
            critic: learner.critic().clone(),
            critic_target: learner.critic_target().clone(),
            log_alpha: learner.temperature().log_alpha,
            gamma: learner.discount().gamma(),
            velocity: learner.discount().velocity(),
            version,
            epoch: 0,
            normalizer: learner.normalizer().cloned(),
        }
    }

    /// The same snapshot in rollback epoch `epoch`.
    pub fn with_epoch(mut self, epoch: u64) -> Self {
        self.epoch = epoch;
        self
    }
}

/// The answer to one observation.
#[derive(Clone, Debug, PartialEq)]
pub struct Decision {
    /// In the task's units (what goes on the command topic).
    pub action: Vec<f64>,
    /// In [−1, 1] (what the learner stores).
    pub unit_action: Vec<f32>,
    /// Kept (truncated) atoms of Z(s, a), sorted ascending.
    pub atoms: Vec<f64>,
    /// Mean of the kept atoms.
    pub return_mean: f64,
    /// Standard deviation of the kept atoms.
    pub return_std: f64,
    /// Version of the weights that decided.
    pub version: u64,
}

/// The policy as served.
pub struct Policy {
    snapshot: Arc<Snapshot>,
    spec: EnvSpec,
    goal_dim: usize,
    kept_atoms_per_row: usize,
    buffers: Inference,
    /// The request's raw input: observation, then desired goal.
    input: Vec<f32>,
    /// The same input normalized with the snapshot's statistics (unused without them); kept
    /// here so that a request allocates nothing for it.
    normalized: Vec<f32>,
    unit: Vec<f32>,
}

impl Policy {
    /// `goal_dim` is 0 for plain tasks; `kept_atoms` is N·(M − d) of the learner config.
    pub fn new(snapshot: Snapshot, spec: EnvSpec, goal_dim: usize, kept_atoms: usize) -> Self {
        let buffers = Inference::new(&snapshot.actor, &snapshot.critic);
        let input = vec![0.0; spec.obs_dim + goal_dim];
        let unit = vec![0.0; spec.act_dim()];
        Self {
            snapshot: Arc::new(snapshot),
            spec,
            goal_dim,
            kept_atoms_per_row: kept_atoms,
            buffers,
            normalized: input.clone(),
            input,
            unit,
        }
    }

    /// The task facts the policy was built for.
    pub fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    /// Goal size (0: not a goal task).
    pub fn goal_dim(&self) -> usize {
        self.goal_dim
    }

    /// Version of the weights in use.
    pub fn version(&self) -> u64 {
        self.snapshot.version
    }

    /// Replaces the weights (same shapes: the learner only ever sends its own).
    pub fn swap(&mut self, snapshot: Snapshot) {
        self.snapshot = Arc::new(snapshot);
    }

    /// Serves shared weights again (a rollback to a snapshot kept earlier).
    pub fn swap_shared(&mut self, snapshot: Arc<Snapshot>) {
        self.snapshot = snapshot;
    }

    /// The weights in use, shared.
    pub fn snapshot(&self) -> &Arc<Snapshot> {
        &self.snapshot
    }

    /// Checks lengths and finiteness.
    ///
    /// # Errors
    /// The first problem found.
    pub fn check(&self, observation: &[f64], desired_goal: &[f64]) -> Result<(), PolicyError> {
        if observation.len() != self.spec.obs_dim {
            return Err(PolicyError::ObservationLength {
                got: observation.len(),
                expected: self.spec.obs_dim,
            });
        }
        if desired_goal.len() != self.goal_dim {
            return Err(PolicyError::GoalLength {
                got: desired_goal.len(),
                expected: self.goal_dim,
            });
        }
        for (field, values) in [("observation", observation), ("desired_goal", desired_goal)] {
            if let Some((index, &value)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
                return Err(PolicyError::NonFinite {
                    field,
                    index,
                    value,
                });
            }
        }
        Ok(())
    }

    /// The action for one observation (the mean action when `deterministic`, else a
    /// sample), clipped to `[low, high]` when limits are given, with the critic's truncated
    /// return distribution for it. Actor and critic see the input normalized with the
    /// snapshot's statistics when it has them (see the module docs).
    ///
    /// # Errors
    /// [`PolicyError`] for a malformed observation or goal.
    pub fn decide(
        &mut self,
        observation: &[f64],
        desired_goal: &[f64],
        deterministic: bool,
        rng: &mut Rng,
    ) -> Result<Decision, PolicyError> {
        self.check(observation, desired_goal)?;
        for (d, s) in self
            .input
            .iter_mut()
            .zip(observation.iter().chain(desired_goal))
        {
            *d = *s as f32;
        }
        let input = match &self.snapshot.normalizer {
            Some(n) => {
                self.normalized.copy_from_slice(&self.input);
                n.normalize(&mut self.normalized);
                &self.normalized
            }
            None => &self.input,
        };
        self.buffers.act(
            &self.snapshot.actor,
            input,
            deterministic,
            rng,
            &mut self.unit,
        );
        let mut action = vec![0.0; self.spec.act_dim()];
        self.spec.scale_action(&self.unit, &mut action);
        let atoms: Vec<f64> = self
            .buffers
            .return_atoms(
                &self.snapshot.critic,
                input,
                &self.unit,
                self.kept_atoms_per_row,
            )
            .iter()
            .map(|&z| z as f64)
            .collect();
        let kept = atoms.len();
        let mean = atoms.iter().sum::<f64>() / kept.max(1) as f64;
        let var = atoms.iter().map(|z| (z - mean).powi(2)).sum::<f64>() / kept.max(1) as f64;
        Ok(Decision {
            action,
            unit_action: self.unit.clone(),
            atoms,
            return_mean: mean,
            return_std: var.sqrt(),
            version: self.snapshot.version,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use egtqc_core::LearnerConfig;

    fn policy(goal_dim: usize) -> (Policy, Learner) {
        let spec = EnvSpec {
            name: "t".into(),
            obs_dim: 3,
            action_low: vec![-2.0],
            action_high: vec![2.0],
            max_episode_steps: 10,
        };
        let config = LearnerConfig {
            actor_hidden: vec![16, 16],
            critic_hidden: vec![16, 16],
            critics: 2,
            atoms: 5,
            drop_per_net: 1,
            ..LearnerConfig::default()
        };
        let mut rng = Rng::seed_from_u64(3);
        let learner = Learner::new(config.clone(), 3 + goal_dim, 1, &mut rng).unwrap();
        (
            Policy::new(
                Snapshot::of(&learner, 1),
                spec,
                goal_dim,
                config.kept_atoms(),
            ),
            learner,
        )
    }

    #[test]
    fn deterministic_decisions_match_the_learner_and_report_kept_atoms() {
        let (mut p, mut learner) = policy(0);
        let mut rng = Rng::seed_from_u64(0);
        let d = p.decide(&[0.1, -0.2, 0.3], &[], true, &mut rng).unwrap();
        let mut unit = [0.0f32];
        learner.act(&[0.1, -0.2, 0.3], true, &mut rng, &mut unit);
        assert_eq!(d.unit_action, unit);
        assert!((d.action[0] - 2.0 * unit[0] as f64).abs() < 1e-6);
        assert_eq!(d.atoms.len(), 2 * (5 - 1));
        assert!(d.atoms.windows(2).all(|w| w[0] <= w[1]));
        let mean = d.atoms.iter().sum::<f64>() / d.atoms.len() as f64;
        assert!((d.return_mean - mean).abs() < 1e-12);
        assert!(d.return_std >= 0.0);
    }

    /// Statistics of a 3-value observation and 2-value goals far from the identity (means ≈ 3
    /// and ≈ −1, small variances), so that normalized and raw inputs act clearly differently.
    fn statistics() -> ObsNormalizer {
        use egtqc_core::normalize::NormalizeConfig;
        let mut n = ObsNormalizer::new(NormalizeConfig::default(), 3, Some(2));
        for k in 0..20 {
            let x = (k % 5) as f32 * 0.1;
            n.observe(
                &[3.0 + x, 3.0 - x, 3.0, -1.0 + x, -1.0 - x],
                Some(&[-1.0 + x, -1.0]),
            );
        }
        n
    }

    /// A snapshot with statistics normalizes what actor and critic see, as `Learner::act`
    /// does (to the bit), and the critic's atoms are those of the normalized input.
    #[test]
    fn a_snapshot_with_statistics_normalizes_actor_and_critic_inputs() {
        let (_, mut learner) = policy(2);
        learner.set_normalizer(Some(statistics())).unwrap();
        let config = learner.config().clone();
        let spec = EnvSpec {
            name: "t".into(),
            obs_dim: 3,
            action_low: vec![-2.0],
            action_high: vec![2.0],
            max_episode_steps: 10,
        };
        let mut p = Policy::new(
            Snapshot::of(&learner, 1),
            spec.clone(),
            2,
            config.kept_atoms(),
        );
        assert_eq!(p.snapshot().normalizer.as_ref(), learner.normalizer());
        let mut raw = Snapshot::of(&learner, 1);
        raw.normalizer = None;
        let mut unnormalized = Policy::new(raw, spec, 2, config.kept_atoms());
        let mut rng = Rng::seed_from_u64(0);
        let (obs, goal) = ([3.2, 2.9, 3.0], [-1.1, -0.9]);
        let input = [3.2f32, 2.9, 3.0, -1.1, -0.9];
        let d = p.decide(&obs, &goal, true, &mut rng).unwrap();
        let mut unit = [0.0f32];
        learner.act(&input, true, &mut rng, &mut unit);
        assert_eq!(d.unit_action[0].to_bits(), unit[0].to_bits());
        let mut normalized = input;
        learner.normalizer().unwrap().normalize(&mut normalized);
        let mut buffers = Inference::new(learner.actor(), learner.critic());
        let atoms: Vec<f64> = buffers
            .return_atoms(learner.critic(), &normalized, &unit, config.kept_atoms())
            .iter()
            .map(|&z| f64::from(z))
            .collect();
        assert_eq!(d.atoms, atoms);
        let r = unnormalized.decide(&obs, &goal, true, &mut rng).unwrap();
        assert_ne!(r.unit_action, d.unit_action, "the statistics are applied");
        assert_ne!(r.atoms, d.atoms);
    }

    #[test]
    fn malformed_requests_are_errors() {
        let (mut p, _) = policy(2);
        let mut rng = Rng::seed_from_u64(0);
        assert_eq!(
            p.decide(&[0.0; 2], &[0.0; 2], true, &mut rng).unwrap_err(),
            PolicyError::ObservationLength {
                got: 2,
                expected: 3
            }
        );
        assert_eq!(
            p.decide(&[0.0; 3], &[], true, &mut rng).unwrap_err(),
            PolicyError::GoalLength {
                got: 0,
                expected: 2
            }
        );
        assert!(matches!(
            p.decide(&[0.0, f64::NAN, 0.0], &[0.0; 2], false, &mut rng),
            Err(PolicyError::NonFinite {
                field: "observation",
                index: 1,
                ..
            })
        ));
        assert!(p.decide(&[0.0; 3], &[0.5, 0.5], false, &mut rng).is_ok());
    }
}
