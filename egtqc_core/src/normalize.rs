//! Observation normalization: running statistics of what the policy sees, applied wherever it
//! looks, saved with the policy.
//!
//! Fetch's observation mixes metres (gripper and object positions, ~1), centimetres (relative
//! positions), radians and velocities of ~10⁻³; one learning rate fits them badly. Every
//! learner people compare with rescales its input by a running mean and variance:
//! stable-baselines3's `VecNormalize` (`RunningMeanStd`, clip ±10, ε = 1e-8) and the HER code's
//! normalizer (clip ±5), whose achieved and desired goals share one statistic. This module is
//! that, in `f64`:
//!
//! - [`RunningMeanStd`] is sb3's statistic to the bit: the same initial count (1e-4), the same
//!   parallel-merge update (Chan et al.), the batch moments summed row after row as numpy does
//!   along axis 0 (`tools/normalize/reference.py` checks it against sb3 itself);
//! - [`ObsNormalizer`] keeps one statistic for the observation and, for goal tasks, one shared
//!   by the achieved and the desired goal, and rescales a policy input `concat(obs, goal)` as
//!   `VecNormalize.normalize_obs` does: `clip((x − μ) / √(σ² + ε), ±clip)` in `f64`, then `f32`.
//!
//! Replay keeps **raw** observations. The statistics are updated once per collected step
//! (before its action is chosen, as `VecNormalize.step` updates and then returns the
//! normalized observation) and applied to every minibatch when it is sampled and to every
//! input when an action is chosen ([`crate::Learner`] owns the normalizer, so whatever acts
//! through a learner applies it). They are part of the checkpoint's model file, written and
//! read here ([`ObsNormalizer::tensors`] and [`ObsNormalizer::from_tensors`], as the F64
//! tensors `normalize.{obs,goal}.{mean,var,count}`), so a resumed run continues bit-exactly
//! and a deployed policy sees what it was trained on. Off unless a run file has
//! `[train.normalize]`: a run without it computes exactly what it did before the module
//! existed.

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::checkpoint::{CheckpointError, TensorReader, TensorWriter};
use crate::tqc::Batch;

/// sb3's `RunningMeanStd(epsilon=1e-4)`: the count a fresh statistic starts with, so that the
/// first update does not divide by zero.
pub const INITIAL_COUNT: f64 = 1e-4;

fn default_clip() -> f64 {
    10.0
}
fn default_epsilon() -> f64 {
    1e-8
}

/// `[train.normalize]`: how inputs are rescaled (defaults: `VecNormalize`'s).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NormalizeConfig {
    /// Normalized values are clipped to `[−clip, clip]` (sb3: 10; the HER code: 5).
    #[serde(default = "default_clip")]
    pub clip: f64,
    /// Added to the variance under the square root.
    #[serde(default = "default_epsilon")]
    pub epsilon: f64,
}

impl Default for NormalizeConfig {
    fn default() -> Self {
        Self {
            clip: default_clip(),
            epsilon: default_epsilon(),
        }
    }
}

impl NormalizeConfig {
    /// Whether `clip` is positive and `epsilon` non-negative, both finite.
    pub fn is_valid(&self) -> bool {
        self.clip.is_finite() && self.clip > 0.0 && self.epsilon.is_finite() && self.epsilon >= 0.0
    }
}

/// Statistics that cannot be used.
#[derive(Debug, Error, PartialEq)]
pub enum NormalizeError {
    /// A tensor of the wrong length.
    #[error("normalization tensor {name} has {got} values, expected {expected}")]
    Length {
        /// Tensor name.
        name: String,
        /// Values found.
        got: usize,
        /// Values expected.
        expected: usize,
    },
    /// NaN or infinity in a mean, variance or count.
    #[error("normalization tensor {name} holds a non-finite value")]
    NonFinite {
        /// Tensor name.
        name: String,
    },
    /// A negative variance, or a count that is not positive.
    #[error("normalization tensor {name} holds a negative value")]
    Negative {
        /// Tensor name.
        name: String,
    },
    /// A tensor the configuration needs is not there.
    #[error("normalization tensor {name} is missing")]
    Missing {
        /// Tensor name.
        name: String,
    },
    /// Rows whose width does not divide the data.
    #[error("{what} has {len} values, not a whole number of rows of {width}")]
    Rows {
        /// What was given.
        what: &'static str,
        /// Values given.
        len: usize,
        /// Row width.
        width: usize,
    },
}

/// Running mean and (population) variance of a stream of rows, as sb3's `RunningMeanStd`.
#[derive(Clone, Debug, PartialEq)]
pub struct RunningMeanStd {
    /// Per-dimension mean.
    pub mean: Vec<f64>,
    /// Per-dimension variance.
    pub var: Vec<f64>,
    /// Rows seen, plus [`INITIAL_COUNT`].
    pub count: f64,
}

impl RunningMeanStd {
    /// Mean 0, variance 1, count [`INITIAL_COUNT`] (sb3's start).
    pub fn new(dim: usize) -> Self {
        Self {
            mean: vec![0.0; dim],
            var: vec![1.0; dim],
            count: INITIAL_COUNT,
        }
    }

    /// Dimensions.
    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// Adds `rows` (row-major, `dim` wide; any whole number of rows, none is a no-op): their
    /// mean and variance, summed row after row, merged by [`RunningMeanStd::merge_moments`].
    ///
    /// # Panics
    /// `rows.len()` is not a multiple of the dimension (callers size rows from it).
    pub fn update<T: Copy + Into<f64>>(&mut self, rows: &[T]) {
        let d = self.dim();
        assert!(d > 0 && rows.len().is_multiple_of(d), "rows of {d} values");
        let n = rows.len() / d;
        if n == 0 {
            return;
        }
        let mut mean = vec![0.0f64; d];
        for row in rows.chunks_exact(d) {
            for (m, &x) in mean.iter_mut().zip(row) {
                *m += x.into();
            }
        }
        for m in &mut mean {
            *m /= n as f64;
        }
        let mut var = vec![0.0f64; d];
        for row in rows.chunks_exact(d) {
            for ((v, &x), m) in var.iter_mut().zip(row).zip(&mean) {
                let dx = x.into() - m;
                *v += dx * dx;
            }
        }
        for v in &mut var {
            *v /= n as f64;
        }
        self.merge_moments(&mean, &var, n as f64);
    }

    /// Merges the moments of another sample of `count` rows (the parallel form: two
    /// statistics of disjoint samples combine into that of their union).
    pub fn merge_moments(&mut self, mean: &[f64], var: &[f64], count: f64) {
        let total = self.count + count;
        for i in 0..self.dim() {
            let delta = mean[i] - self.mean[i];
            let m_a = self.var[i] * self.count;
            let m_b = var[i] * count;
            let m2 = m_a + m_b + delta * delta * self.count * count / total;
            self.mean[i] += delta * count / total;
            self.var[i] = m2 / total;
        }
        self.count = total;
    }

    /// Merges another statistic (of a disjoint sample) into this one.
    pub fn merge(&mut self, other: &RunningMeanStd) {
        self.merge_moments(&other.mean, &other.var, other.count);
    }

    /// Checks a loaded statistic (`name` prefixes the tensor names in errors).
    ///
    /// # Errors
    /// Wrong lengths, non-finite values, a negative variance or a non-positive count.
    pub fn validate(&self, name: &str, dim: usize) -> Result<(), NormalizeError> {
        for (field, v) in [("mean", &self.mean), ("var", &self.var)] {
            let name = format!("{name}.{field}");
            if v.len() != dim {
                return Err(NormalizeError::Length {
                    name,
                    got: v.len(),
                    expected: dim,
                });
            }
            if v.iter().any(|x| !x.is_finite()) {
                return Err(NormalizeError::NonFinite { name });
            }
        }
        if self.var.iter().any(|&v| v < 0.0) {
            return Err(NormalizeError::Negative {
                name: format!("{name}.var"),
            });
        }
        let count = format!("{name}.count");
        if !self.count.is_finite() {
            return Err(NormalizeError::NonFinite { name: count });
        }
        if self.count <= 0.0 {
            return Err(NormalizeError::Negative { name: count });
        }
        Ok(())
    }

    /// `clip((x − μ) / √(σ² + ε), ±clip)` of one row, in place.
    fn apply(&self, row: &mut [f32], config: &NormalizeConfig) {
        for ((x, m), v) in row.iter_mut().zip(&self.mean).zip(&self.var) {
            let z = (f64::from(*x) - m) / (v + config.epsilon).sqrt();
            *x = z.clamp(-config.clip, config.clip) as f32;
        }
    }
}

/// One named `f64` tensor of a normalizer (checkpoint layout: `normalize.obs.mean`, …).
#[derive(Clone, Debug, PartialEq)]
pub struct NamedStat {
    /// Tensor name.
    pub name: String,
    /// Values.
    pub values: Vec<f64>,
}

/// The statistics of a policy's input: the observation's and, for goal tasks, the goals'.
#[derive(Clone, Debug, PartialEq)]
pub struct ObsNormalizer {
    config: NormalizeConfig,
    obs: RunningMeanStd,
    goal: Option<RunningMeanStd>,
}

impl ObsNormalizer {
    /// Fresh statistics for an observation of `obs_dim` and, for goal tasks, goals of
    /// `goal_dim`.
    pub fn new(config: NormalizeConfig, obs_dim: usize, goal_dim: Option<usize>) -> Self {
        Self {
            config,
            obs: RunningMeanStd::new(obs_dim),
            goal: goal_dim.filter(|&g| g > 0).map(RunningMeanStd::new),
        }
    }

    /// The settings.
    pub fn config(&self) -> &NormalizeConfig {
        &self.config
    }

    /// The observation's statistic.
    pub fn obs(&self) -> &RunningMeanStd {
        &self.obs
    }

    /// The goals' statistic (goal tasks).
    pub fn goal(&self) -> Option<&RunningMeanStd> {
        self.goal.as_ref()
    }

    /// Observation size.
    pub fn obs_dim(&self) -> usize {
        self.obs.dim()
    }

    /// Goal size (0 for tasks without goals).
    pub fn goal_dim(&self) -> usize {
        self.goal.as_ref().map_or(0, RunningMeanStd::dim)
    }

    /// The policy's input size: observation, then goal.
    pub fn input_dim(&self) -> usize {
        self.obs_dim() + self.goal_dim()
    }

    /// Adds one step: `input` is the policy's raw input (`concat(obs, desired goal)`), and for
    /// goal tasks `achieved` the goal achieved at that observation. The goal statistic takes
    /// the achieved and the desired goal as one batch of two rows (they share it).
    ///
    /// # Panics
    /// Inputs not sized [`ObsNormalizer::input_dim`] / the goal size.
    pub fn observe(&mut self, input: &[f32], achieved: Option<&[f32]>) {
        let o = self.obs_dim();
        assert_eq!(input.len(), self.input_dim(), "policy input size");
        self.obs.update(&input[..o]);
        if let (Some(goal), Some(achieved)) = (self.goal.as_mut(), achieved) {
            let rows: Vec<f32> = achieved.iter().chain(&input[o..]).copied().collect();
            goal.update(&rows);
        }
    }

    /// Normalizes policy inputs in place (`rows × input_dim`).
    ///
    /// # Panics
    /// `inputs` is not a whole number of rows.
    pub fn normalize(&self, inputs: &mut [f32]) {
        let (o, w) = (self.obs_dim(), self.input_dim());
        assert!(inputs.len().is_multiple_of(w), "rows of {w} values");
        for row in inputs.chunks_exact_mut(w) {
            let (obs, goal) = row.split_at_mut(o);
            self.obs.apply(obs, &self.config);
            if let Some(g) = &self.goal {
                g.apply(goal, &self.config);
            }
        }
    }

    /// Normalizes a sampled minibatch's observations and next observations in place (the
    /// actions, rewards and flags are not inputs).
    pub fn normalize_batch(&self, batch: &mut Batch) {
        self.normalize(&mut batch.obs);
        self.normalize(&mut batch.next_obs);
    }

    /// The statistics as named `f64` tensors: `normalize.obs.{mean,var,count}` and, for goal
    /// tasks, `normalize.goal.{mean,var,count}`.
    pub fn tensors(&self) -> Vec<NamedStat> {
        let mut out = Vec::new();
        for (part, stat) in [("obs", Some(&self.obs)), ("goal", self.goal.as_ref())] {
            let Some(s) = stat else { continue };
            for (field, values) in [
                ("mean", s.mean.clone()),
                ("var", s.var.clone()),
                ("count", vec![s.count]),
            ] {
                out.push(NamedStat {
                    name: format!("normalize.{part}.{field}"),
                    values,
                });
            }
        }
        out
    }

    /// Rebuilds a normalizer from [`ObsNormalizer::tensors`] for an observation of `obs_dim`
    /// and goals of `goal_dim`; `read(name)` returns a stored tensor or `None`.
    ///
    /// # Errors
    /// A missing tensor, or one of the wrong length, with NaN, a negative variance or a
    /// non-positive count — each named.
    pub fn from_tensors(
        config: NormalizeConfig,
        obs_dim: usize,
        goal_dim: Option<usize>,
        mut read: impl FnMut(&str) -> Option<Vec<f64>>,
    ) -> Result<Self, NormalizeError> {
        let mut stat = |part: &str, dim: usize| -> Result<RunningMeanStd, NormalizeError> {
            let mut get = |field: &str| {
                let name = format!("normalize.{part}.{field}");
                read(&name).ok_or(NormalizeError::Missing { name })
            };
            let (mean, var, count) = (get("mean")?, get("var")?, get("count")?);
            if count.len() != 1 {
                return Err(NormalizeError::Length {
                    name: format!("normalize.{part}.count"),
                    got: count.len(),
                    expected: 1,
                });
            }
            let s = RunningMeanStd {
                mean,
                var,
                count: count[0],
            };
            s.validate(&format!("normalize.{part}"), dim)?;
            Ok(s)
        };
        let obs = stat("obs", obs_dim)?;
        let goal = match goal_dim.filter(|&g| g > 0) {
            Some(g) => Some(stat("goal", g)?),
            None => None,
        };
        Ok(Self { config, obs, goal })
    }
}

/// The normalizer's part of a checkpoint (its model file, beside the learner's tensors).
impl ObsNormalizer {
    /// Adds [`ObsNormalizer::tensors`] to `w`, as one-dimensional F64 tensors.
    pub(crate) fn write_tensors(&self, w: &mut TensorWriter) {
        for t in self.tensors() {
            w.f64s(t.name, vec![t.values.len()], &t.values);
        }
    }

    /// The statistics [`ObsNormalizer::write_tensors`] wrote into `r`, for a run normalizing
    /// with `config` an observation of `obs_dim` and goals of `goal_dim`.
    ///
    /// # Errors
    /// A stored tensor that is not a one-dimensional F64 one, or
    /// [`CheckpointError::Normalize`] naming a missing tensor or unusable statistics.
    pub(crate) fn read_tensors(
        r: &TensorReader<'_>,
        config: NormalizeConfig,
        obs_dim: usize,
        goal_dim: Option<usize>,
    ) -> Result<Self, CheckpointError> {
        // A missing tensor is the normalizer's to name; any other fault, the reader's.
        let mut failed = None;
        let read = |name: &str| match r.f64_vector(name) {
            Ok(v) => Some(v),
            Err(CheckpointError::MissingTensor { .. }) => None,
            Err(e) => {
                failed.get_or_insert(e);
                None
            }
        };
        let normalizer = Self::from_tensors(config, obs_dim, goal_dim, read);
        if let Some(e) = failed {
            return Err(e);
        }
        normalizer.map_err(|source| CheckpointError::Normalize {
            path: r.path().to_path_buf(),
            source,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_row_at_a_time_equals_the_whole_sample() {
        let rows: Vec<f64> = (0..40)
            .map(|i| ((i * 37) % 11) as f64 * 0.3 - 1.0)
            .collect();
        let mut stream = RunningMeanStd::new(4);
        for row in rows.chunks(4) {
            stream.update(row);
        }
        let mut whole = RunningMeanStd::new(4);
        whole.update(&rows);
        for i in 0..4 {
            assert!((stream.mean[i] - whole.mean[i]).abs() < 1e-12);
            assert!((stream.var[i] - whole.var[i]).abs() < 1e-12);
        }
        // The plain sample statistics, up to the initial count's weight.
        let col: Vec<f64> = rows.iter().step_by(4).copied().collect();
        let mean = col.iter().sum::<f64>() / 10.0;
        let var = col.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / 10.0;
        assert!((whole.mean[0] - mean).abs() < 1e-4);
        assert!((whole.var[0] - var).abs() < 1e-4);
        assert_eq!(whole.count, 10.0 + INITIAL_COUNT);
    }

    #[test]
    fn merging_two_halves_equals_updating_with_both() {
        let rows: Vec<f32> = (0..30).map(|i| (i as f32).sin()).collect();
        let mut a = RunningMeanStd::new(3);
        a.update(&rows[..15]);
        let mut b = RunningMeanStd::new(3);
        b.update(&rows[15..]);
        a.merge(&b);
        let mut both = RunningMeanStd::new(3);
        both.update(&rows[..15]);
        both.update(&rows[15..]);
        // Equal up to the weight (1e-4 of 30 rows) of the second statistic's start.
        for i in 0..3 {
            assert!((a.mean[i] - both.mean[i]).abs() < 1e-5);
            assert!((a.var[i] - both.var[i]).abs() < 1e-5);
        }
        assert_eq!(a.count, both.count + INITIAL_COUNT);
    }

    #[test]
    fn inputs_are_centred_scaled_and_clipped_per_part() {
        let config = NormalizeConfig {
            clip: 2.0,
            epsilon: 0.0,
        };
        let mut n = ObsNormalizer::new(config, 2, Some(1));
        for k in 0..100 {
            let x = if k % 2 == 0 { 1.0 } else { -1.0 };
            // obs (3 ± 1, 10), desired goal 5 ± 1 and achieved 5 ∓ 1.
            n.observe(&[3.0 + x, 10.0, 5.0 + x], Some(&[5.0 - x]));
        }
        let mut input = [4.0f32, 10.0, 100.0];
        n.normalize(&mut input);
        assert!((input[0] - 1.0).abs() < 1e-5, "{input:?}");
        // A constant dimension has variance ~0: 0 / √ε, here 0.
        assert!(input[1].abs() < 1e-3, "{input:?}");
        assert_eq!(input[2], 2.0, "clipped");
    }

    #[test]
    fn tensors_round_trip_and_bad_ones_are_named() {
        let mut n = ObsNormalizer::new(NormalizeConfig::default(), 3, Some(2));
        n.observe(&[1.0, 2.0, 3.0, 4.0, 5.0], Some(&[6.0, 7.0]));
        let stored = n.tensors();
        let read = |bad: Option<(&'static str, Vec<f64>)>| {
            let stored = stored.clone();
            move |name: &str| match &bad {
                Some((b, v)) if *b == name => Some(v.clone()),
                _ => stored
                    .iter()
                    .find(|t| t.name == name)
                    .map(|t| t.values.clone()),
            }
        };
        let back =
            ObsNormalizer::from_tensors(*n.config(), 3, Some(2), read(None)).expect("round trip");
        assert_eq!(back, n);
        for (name, values, want) in [
            (
                "normalize.obs.mean",
                vec![0.0; 2],
                "has 2 values, expected 3",
            ),
            ("normalize.goal.var", vec![1.0, f64::NAN], "non-finite"),
            ("normalize.obs.var", vec![1.0, -1.0, 1.0], "negative"),
            ("normalize.goal.count", vec![0.0], "negative"),
        ] {
            let err =
                ObsNormalizer::from_tensors(*n.config(), 3, Some(2), read(Some((name, values))))
                    .unwrap_err()
                    .to_string();
            assert!(err.contains(name) && err.contains(want), "{err}");
        }
        let missing = ObsNormalizer::from_tensors(*n.config(), 3, Some(2), |name| {
            (name != "normalize.goal.mean").then(|| vec![1.0])
        })
        .unwrap_err();
        assert!(matches!(
            missing,
            NormalizeError::Missing { .. } | NormalizeError::Length { .. }
        ));
    }
}
