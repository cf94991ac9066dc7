//! The configuration file of a training run (`egtqc train --config FILE`).

use std::path::Path;

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::config::{ConfigError, LearnerConfig};
use crate::discount::{DiscountConfig, EntropyGuidedConfig};
use crate::env::dynamics::Dynamics;
use crate::env::TaskInterface;
use crate::normalize::NormalizeConfig;
use crate::replay::RecentMix;

/// Problems reading or combining run settings.
#[derive(Debug, Error)]
pub enum RunConfigError {
    /// The file could not be read.
    #[error("cannot read {path}")]
    Io {
        /// File.
        path: String,
        /// Cause.
        source: std::io::Error,
    },
    /// The file is not valid TOML for a run.
    #[error("invalid run configuration {path}")]
    Parse {
        /// File.
        path: String,
        /// Cause.
        source: Box<toml::de::Error>,
    },
    /// Settings that contradict each other.
    #[error(transparent)]
    Learner(#[from] ConfigError),
    /// A trainer setting out of range.
    #[error("train.{0}")]
    Train(String),
}

/// Which learner a run uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Algo {
    /// TQC with the entropy-guided discount.
    EgTqc,
    /// TQC with a fixed discount.
    Tqc,
}

impl Algo {
    /// Every algorithm, in the order a help text lists them.
    pub const ALL: [Algo; 2] = [Algo::EgTqc, Algo::Tqc];

    /// The CLI and run-file spelling.
    pub fn name(self) -> &'static str {
        match self {
            Self::EgTqc => "eg-tqc",
            Self::Tqc => "tqc",
        }
    }
}

impl std::str::FromStr for Algo {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|a| a.name() == s)
            .ok_or_else(|| format!("unknown algorithm {s:?}; expected eg-tqc or tqc"))
    }
}

fn default_learning_starts() -> u64 {
    100
}
fn default_updates_per_step() -> usize {
    1
}
fn default_buffer() -> usize {
    1_000_000
}
fn default_eval_interval() -> u64 {
    5_000
}
fn default_eval_episodes() -> usize {
    5
}
fn default_log_interval() -> u64 {
    1_000
}
fn default_threads() -> usize {
    2
}

fn default_envs() -> usize {
    1
}

/// Settings of the training loop.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Task registry name.
    pub task: String,
    /// Environment steps in total.
    pub steps: u64,
    /// Seed of everything random in the run.
    #[serde(default)]
    pub seed: u64,
    /// Uniformly random actions before this many steps; updates start after it.
    #[serde(default = "default_learning_starts")]
    pub learning_starts: u64,
    /// Gradient steps per environment step.
    #[serde(default = "default_updates_per_step")]
    pub updates_per_step: usize,
    /// Replay capacity.
    #[serde(default = "default_buffer")]
    pub buffer_size: usize,
    /// Deterministic evaluation every this many steps (and at the end).
    #[serde(default = "default_eval_interval")]
    pub eval_interval: u64,
    /// Episodes per evaluation.
    #[serde(default = "default_eval_episodes")]
    pub eval_episodes: usize,
    /// Training metrics are aggregated and written every this many steps.
    #[serde(default = "default_log_interval")]
    pub log_interval: u64,
    /// A resumable checkpoint at the first episode end after every this many steps
    /// (0: only at the end).
    #[serde(default)]
    pub checkpoint_interval: u64,
    /// Threads for the matrix products.
    #[serde(default = "default_threads")]
    pub threads: usize,
    /// Copies of the task stepped in parallel, each on its own thread; every collection
    /// round adds one step per copy and `envs × updates_per_step` gradient steps.
    #[serde(default = "default_envs")]
    pub envs: usize,
    /// Goal relabelling for goal-conditioned tasks (default: `future`, k = 4); ignored for
    /// other tasks.
    #[serde(default)]
    pub her: Option<crate::her::HerConfig>,
    /// A shifted robot to train on (`KEY=VALUE,…` as `sim_bridge --dynamics`; default: the
    /// task as ported). Fine-tuning a policy on the robot it will meet is what `train --init`
    /// with this key does; left out of the file when it is the identity, so run files and
    /// checkpoints of unshifted runs read and compare exactly as before.
    #[serde(default, skip_serializing_if = "Dynamics::is_identity")]
    pub dynamics: Dynamics,
    /// Start from another run's trained policy instead of fresh networks (fine-tuning; see
    /// the trainer's docs). Part of the run file, so that `--resume` and a re-run of the same
    /// file start from the same policy.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub init: Option<Init>,
    /// Draw part of every minibatch from the newest transitions (plain replay only; default:
    /// every row uniform over the whole buffer).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub recent_mix: Option<RecentMix>,
    /// Normalize the policy's input with running statistics (`[train.normalize]`, see
    /// [`crate::normalize`]); absent: raw inputs, and run files and checkpoints without it
    /// read and compare exactly as before it existed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub normalize: Option<NormalizeConfig>,
    /// Append the last this many actions the task received (task units, newest first, zeros
    /// after a reset) to every observation ([`crate::env::history::ActionHistory`]): a robot
    /// whose commands arrive late is not Markov in its observation alone, and with the
    /// commands still in flight it is again. The robot file's last term is then
    /// `{type: action_history, length: K}`. 0 (the default) is off and left out of the file,
    /// so run files and checkpoints without it read and compare exactly as before.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub action_history: usize,
    /// Append the time left in the episode, `1 − t / max_episode_steps` (1 after a reset, 0
    /// at the time limit), as the observation's last component
    /// ([`crate::env::time_feature::TimeFeature`]): sb3-contrib's `TimeFeatureWrapper`, which
    /// the RL Zoo's TQC + HER agents for Fetch train with, so runs compare with theirs like
    /// for like. A task cut by a time limit is Markov again with it. It comes after an action
    /// history; for goal tasks it ends the observation, not the goals. The policy node appends
    /// it to what the robot shows (from the step counter; a `get_action` caller appends it
    /// itself). `false` (the default) is off and left out of the file, so run files and
    /// checkpoints without it read and compare exactly as before.
    #[serde(default, skip_serializing_if = "is_false")]
    pub time_feature: bool,
    /// Apply each of the policy's actions for this many task steps, their rewards summed and
    /// the last observation kept ([`crate::env::action_repeat::ActionRepeat`]), as the SAC
    /// and BRO baselines on DeepMind Control do (action repeat 2). An episode's return is
    /// still the sum of every task reward, so evaluation returns compare with runs without
    /// it; the episode has `⌈T / k⌉` of the policy's steps and its control period is `k`
    /// times the task's. `steps`, `learning_starts`, `eval_interval` and the metrics count
    /// the policy's steps, so the simulator advances `k` times `steps` (a baseline plotted
    /// against simulator steps is compared at `steps × k`). Not for goal tasks (hindsight
    /// relabelling recomputes one task step's reward); the policy node holds each command for
    /// `k` robot steps and learns from them as one, and an action history cannot be combined
    /// with it on a robot ([`NotServable`]). From 1 (the default, off and left out of the
    /// file, so run files and checkpoints without it read and compare exactly as before) to 16
    /// ([`MAX_ACTION_REPEAT`]).
    #[serde(
        default = "default_action_repeat",
        skip_serializing_if = "is_default_action_repeat"
    )]
    pub action_repeat: usize,
}

/// The most actions [`TrainConfig::action_history`] keeps (as many as the robot file's term).
pub const MAX_ACTION_HISTORY: usize = 16;

/// The largest [`TrainConfig::action_repeat`]: published DMC baselines use 2 to 8; more than
/// this is a typo rather than a setting.
pub const MAX_ACTION_REPEAT: usize = 16;

#[allow(clippy::trivially_copy_pass_by_ref)] // serde's `skip_serializing_if` passes a reference
fn is_zero(n: &usize) -> bool {
    *n == 0
}

#[allow(clippy::trivially_copy_pass_by_ref)] // serde's `skip_serializing_if` passes a reference
fn is_false(b: &bool) -> bool {
    !*b
}

fn default_action_repeat() -> usize {
    1
}

#[allow(clippy::trivially_copy_pass_by_ref)] // serde's `skip_serializing_if` passes a reference
fn is_default_action_repeat(n: &usize) -> bool {
    *n == 1
}

/// A combination of task wrappers that a robot cannot be served with: the policy node turns
/// a robot's control steps into the trained task's steps for the time feature and action
/// repeat, but not this.
#[derive(Clone, Copy, Debug, Error, PartialEq, Eq)]
pub enum NotServable {
    /// An action history over repeated actions: a robot file's `action_history` term holds
    /// the commands of every control period, the policy was trained on its own actions.
    #[error(
        "the checkpoint was trained with train.action_history = {history} and \
         train.action_repeat = {repeat}: its action history holds one entry per policy step, \
         a robot file's action_history term one per command, so no robot can be served it"
    )]
    HistoryOverRepeat {
        /// `train.action_history`.
        history: usize,
        /// `train.action_repeat`.
        repeat: usize,
    },
}

impl TrainConfig {
    /// Whether a robot can be served the policy of this run.
    ///
    /// # Errors
    /// [`NotServable`] naming the keys.
    pub fn servable(&self) -> Result<(), NotServable> {
        if self.action_repeat > 1 && self.action_history > 0 {
            return Err(NotServable::HistoryOverRepeat {
                history: self.action_history,
                repeat: self.action_repeat,
            });
        }
        Ok(())
    }

    /// What the robot shows and takes for a policy of this run trained on `policy` (its
    /// task interface, the wrapped task's): the observation without the time feature, k
    /// times as many steps of a k-th of the period for action repeat k. An episode of ⌈T/k⌉
    /// policy steps is k·⌈T/k⌉ robot steps (T itself when k divides it, as DMC's 1000 for
    /// the repeats people use).
    pub fn robot_interface(&self, policy: &TaskInterface) -> TaskInterface {
        let repeat = self.action_repeat.max(1);
        TaskInterface {
            obs_dim: self.robot_obs_dim(policy.obs_dim),
            max_episode_steps: policy.max_episode_steps * repeat,
            control_timestep: policy.control_timestep / repeat as f64,
            ..policy.clone()
        }
    }

    /// The robot's observation size for a policy input of `policy_obs_dim` values: without
    /// the time feature, which the policy's side appends.
    pub fn robot_obs_dim(&self, policy_obs_dim: usize) -> usize {
        policy_obs_dim.saturating_sub(usize::from(self.time_feature))
    }
}

/// The trained policy a fine-tuning run starts from (`[train.init]`, `train --init`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Init {
    /// Checkpoint directory; its `[learner]` table must equal the run's.
    pub checkpoint: std::path::PathBuf,
    /// Keep the checkpoint's replay buffer (the data it was trained on) instead of starting
    /// with an empty one.
    #[serde(default)]
    pub replay: bool,
}

/// A whole run: `[train]` and `[learner]` tables.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    /// Training loop.
    pub train: TrainConfig,
    /// Learner hyper-parameters.
    #[serde(default)]
    pub learner: LearnerConfig,
}

impl RunConfig {
    /// Reads a TOML run file.
    ///
    /// # Errors
    /// Unreadable file, invalid TOML or fields, or inconsistent values.
    pub fn load(path: &Path) -> Result<Self, RunConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| RunConfigError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::parse(&text, &path.display().to_string())
    }

    /// Parses TOML text (`origin` names it in errors).
    ///
    /// # Errors
    /// Invalid TOML or fields, or inconsistent values.
    pub fn parse(text: &str, origin: &str) -> Result<Self, RunConfigError> {
        let cfg: Self = toml::from_str(text).map_err(|source| RunConfigError::Parse {
            path: origin.to_string(),
            source: Box::new(source),
        })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// The fingerprint of this configuration as a run file: FNV-1a 64 ([`crate::hash`]), in
    /// hex, of `toml::to_string(self)`, the text `egtqc sweep` writes into a run's `run.toml`.
    /// Run summaries record it, so that two runs (or a run and its rerun) can be seen to have
    /// trained with the same settings without comparing files. `None` if the TOML writer
    /// refuses the configuration (it has no such case for one that validates, but it is
    /// fallible, and a run should not fail over its fingerprint).
    pub fn file_hash(&self) -> Option<String> {
        toml::to_string(self)
            .ok()
            .map(|text| crate::hash::fnv1a_hex(text.as_bytes()))
    }

    /// Checks every setting.
    ///
    /// # Errors
    /// The first bad value.
    pub fn validate(&self) -> Result<(), RunConfigError> {
        self.learner.validate()?;
        let t = &self.train;
        if t.buffer_size == 0
            || t.eval_episodes == 0
            || t.threads == 0
            || t.envs == 0
            || t.log_interval == 0
            || t.eval_interval == 0
        {
            return Err(RunConfigError::Train(
                "buffer_size, eval_episodes, eval_interval, log_interval, threads and envs must \
                 be positive"
                    .into(),
            ));
        }
        if t.normalize.is_some_and(|n| !n.is_valid()) {
            return Err(RunConfigError::Train(
                "normalize needs a positive clip and a non-negative epsilon".into(),
            ));
        }
        if t.recent_mix.is_some_and(|m| !m.is_valid()) {
            return Err(RunConfigError::Train(
                "recent_mix needs fraction in [0, 1] and window ≥ 1".into(),
            ));
        }
        if t.action_history > MAX_ACTION_HISTORY {
            return Err(RunConfigError::Train(format!(
                "action_history = {} is more than {MAX_ACTION_HISTORY} actions",
                t.action_history
            )));
        }
        if !(1..=MAX_ACTION_REPEAT).contains(&t.action_repeat) {
            return Err(RunConfigError::Train(format!(
                "action_repeat = {} is not between 1 (off) and {MAX_ACTION_REPEAT} task steps per \
                 action",
                t.action_repeat
            )));
        }
        Ok(())
    }

    /// The algorithm this configuration runs.
    pub fn algo(&self) -> Algo {
        match self.learner.discount {
            DiscountConfig::Fixed { .. } => Algo::Tqc,
            DiscountConfig::EntropyGuided(_) => Algo::EgTqc,
        }
    }

    /// Switches the algorithm and/or γ, as `--algo` and `--gamma` do.
    ///
    /// For `tqc`, `gamma` is the fixed discount (default: the configured fixed γ, else the
    /// upper end of the entropy-guided range, else 0.99). For `eg-tqc`, `gamma` is the initial
    /// γ_H; the range, ω and η come from the file (or the paper's DMC values when the file
    /// configures a fixed discount).
    ///
    /// # Errors
    /// A γ outside the allowed range.
    pub fn with_algo(mut self, algo: Algo, gamma: Option<f64>) -> Result<Self, RunConfigError> {
        let current = self.learner.discount;
        self.learner.discount = match (algo, current) {
            (Algo::Tqc, DiscountConfig::Fixed { gamma: g }) => DiscountConfig::Fixed {
                gamma: gamma.unwrap_or(g),
            },
            (Algo::Tqc, DiscountConfig::EntropyGuided(c)) => DiscountConfig::Fixed {
                gamma: gamma.unwrap_or(c.gamma_max),
            },
            (Algo::EgTqc, DiscountConfig::EntropyGuided(c)) => {
                DiscountConfig::EntropyGuided(EntropyGuidedConfig {
                    initial: gamma.or(c.initial),
                    ..c
                })
            }
            (Algo::EgTqc, DiscountConfig::Fixed { .. }) => {
                DiscountConfig::EntropyGuided(EntropyGuidedConfig {
                    initial: gamma,
                    ..EntropyGuidedConfig::dmc()
                })
            }
        };
        self.validate()?;
        Ok(self)
    }
}

/// The shipped Pendulum configuration, embedded so the binary works from anywhere.
pub const PENDULUM_TOML: &str = include_str!("../configs/pendulum.toml");

/// The shipped DeepMind Control configuration (paper settings).
pub const DMC_TOML: &str = include_str!("../configs/dmc.toml");

/// The shipped Fetch + HER configuration (paper settings).
pub const FETCH_TOML: &str = include_str!("../configs/fetch.toml");

/// A run file shipped with egtqc, embedded in the binary.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ShippedRunFile {
    /// Its name (`pendulum`, `dmc`, `fetch`), as the CLI and the sweep grid spell it.
    pub name: &'static str,
    /// Its TOML text.
    pub text: &'static str,
}

impl ShippedRunFile {
    /// Every shipped run file.
    pub const ALL: [ShippedRunFile; 3] = [
        ShippedRunFile {
            name: "pendulum",
            text: PENDULUM_TOML,
        },
        ShippedRunFile {
            name: "dmc",
            text: DMC_TOML,
        },
        ShippedRunFile {
            name: "fetch",
            text: FETCH_TOML,
        },
    ];

    /// The run file of a task's family: `fetch.toml` for `fetch:*`, `dmc.toml` for `dmc:*`,
    /// `pendulum.toml` otherwise.
    pub fn for_task(task: &str) -> Self {
        let name = match task.split_once(':') {
            Some(("fetch", _)) => "fetch",
            Some(("dmc", _)) => "dmc",
            _ => "pendulum",
        };
        Self::by_name(name).expect("every family has a shipped run file")
    }

    /// The shipped run file called `name` (with or without `.toml`).
    pub fn by_name(name: &str) -> Option<Self> {
        let name = name.strip_suffix(".toml").unwrap_or(name);
        Self::ALL.into_iter().find(|f| f.name == name)
    }

    /// Parses it, with `task` as the run's task.
    ///
    /// # Errors
    /// Never for the shipped text unless `task` makes it inconsistent (see [`RunConfig::parse`]).
    pub fn config_for(self, task: &str) -> Result<RunConfig, RunConfigError> {
        let mut config = RunConfig::parse(self.text, &format!("{}.toml", self.name))?;
        config.train.task = task.to_string();
        Ok(config)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_pendulum_config_parses_and_switches_algorithms() {
        let cfg = RunConfig::parse(PENDULUM_TOML, "pendulum.toml").unwrap();
        assert_eq!(cfg.train.task, "pendulum");
        assert_eq!(cfg.algo(), Algo::EgTqc);
        let tqc = cfg.clone().with_algo(Algo::Tqc, Some(0.98)).unwrap();
        assert_eq!(tqc.learner.discount, DiscountConfig::Fixed { gamma: 0.98 });
        let back = tqc.with_algo(Algo::EgTqc, None).unwrap();
        assert_eq!(back.algo(), Algo::EgTqc);
        assert!(
            cfg.with_algo(Algo::EgTqc, Some(0.5)).is_err(),
            "initial γ_H outside the range"
        );
    }

    #[test]
    fn shipped_dmc_config_has_the_paper_settings() {
        let cfg = RunConfig::parse(DMC_TOML, "dmc.toml").unwrap();
        assert_eq!(cfg.train.buffer_size, 1_000_000);
        assert_eq!(
            (
                cfg.learner.critics,
                cfg.learner.atoms,
                cfg.learner.batch_size
            ),
            (2, 25, 256)
        );
        assert_eq!(cfg.learner.actor_lr, 3e-4);
        assert_eq!(
            cfg.learner.discount,
            DiscountConfig::EntropyGuided(EntropyGuidedConfig::dmc())
        );
    }

    #[test]
    fn shipped_fetch_config_uses_her_and_the_fetch_discount_range() {
        let cfg = RunConfig::parse(FETCH_TOML, "fetch.toml").unwrap();
        assert_eq!(cfg.train.her, Some(crate::her::HerConfig::default()));
        assert_eq!(
            cfg.learner.discount,
            DiscountConfig::EntropyGuided(EntropyGuidedConfig::fetch())
        );
    }

    #[test]
    fn the_file_hash_fingerprints_the_run_file_text() {
        let cfg = RunConfig::parse(PENDULUM_TOML, "pendulum.toml").unwrap();
        let hash = cfg.file_hash().unwrap();
        assert_eq!(hash.len(), 16);
        assert!(hash.bytes().all(|b| b.is_ascii_hexdigit()), "{hash}");
        assert_eq!(
            hash,
            crate::hash::fnv1a_hex(toml::to_string(&cfg).unwrap().as_bytes())
        );
        let mut other = cfg.clone();
        other.train.seed += 1;
        assert_ne!(other.file_hash(), Some(hash));
    }

    #[test]
    fn action_history_is_left_out_when_off_and_round_trips_when_on() {
        let cfg = RunConfig::parse(PENDULUM_TOML, "pendulum.toml").unwrap();
        assert_eq!(cfg.train.action_history, 0);
        let text = toml::to_string(&cfg).unwrap();
        assert!(!text.contains("action_history"), "{text}");
        // Off, the file (and so the hash a checkpoint records) is what it was before the key.
        let reread = RunConfig::parse(&text, "x.toml").unwrap();
        assert_eq!(toml::to_string(&reread).unwrap(), text);
        let mut on = cfg.clone();
        on.train.action_history = 2;
        let text = toml::to_string(&on).unwrap();
        assert!(text.contains("action_history = 2"), "{text}");
        assert_eq!(RunConfig::parse(&text, "x.toml").unwrap(), on);
        assert_ne!(on.file_hash(), cfg.file_hash());
    }

    #[test]
    fn too_long_an_action_history_is_refused_by_name() {
        let text = "[train]\ntask = \"pendulum\"\nsteps = 1\naction_history = 17\n";
        let err = RunConfig::parse(text, "x.toml").unwrap_err().to_string();
        assert!(err.contains("action_history = 17"), "{err}");
        assert!(err.contains("16"), "{err}");
        let ok = text.replace("17", "16");
        assert_eq!(
            RunConfig::parse(&ok, "x.toml")
                .unwrap()
                .train
                .action_history,
            16
        );
    }

    #[test]
    fn time_feature_and_action_repeat_are_left_out_when_off_and_round_trip_when_on() {
        for shipped in ShippedRunFile::ALL {
            let cfg = RunConfig::parse(shipped.text, shipped.name).unwrap();
            assert!(!cfg.train.time_feature);
            assert_eq!(cfg.train.action_repeat, 1);
            let text = toml::to_string(&cfg).unwrap();
            assert!(!text.contains("time_feature"), "{text}");
            assert!(!text.contains("action_repeat"), "{text}");
            // A checkpoint's meta.json holds the configuration as JSON: off, no trace either.
            let json = serde_json::to_string(&cfg).unwrap();
            assert!(!json.contains("time_feature") && !json.contains("action_repeat"));
            let reread = RunConfig::parse(&text, "x.toml").unwrap();
            assert_eq!(toml::to_string(&reread).unwrap(), text);
            let explicit = text.replace(
                "[train]\n",
                "[train]\ntime_feature = false\naction_repeat = 1\n",
            );
            let explicit = RunConfig::parse(&explicit, "x.toml").unwrap();
            assert_eq!(explicit.file_hash(), cfg.file_hash(), "{}", shipped.name);
        }
        let cfg = RunConfig::parse(DMC_TOML, "dmc.toml").unwrap();
        let mut on = cfg.clone();
        on.train.time_feature = true;
        on.train.action_repeat = 2;
        let text = toml::to_string(&on).unwrap();
        assert!(text.contains("time_feature = true"), "{text}");
        assert!(text.contains("action_repeat = 2"), "{text}");
        assert_eq!(RunConfig::parse(&text, "x.toml").unwrap(), on);
        assert_ne!(on.file_hash(), cfg.file_hash());
        let json = serde_json::to_string(&on).unwrap();
        assert_eq!(serde_json::from_str::<RunConfig>(&json).unwrap(), on);
        assert_eq!(
            (on.train.robot_obs_dim(25), cfg.train.robot_obs_dim(25)),
            (24, 25)
        );
    }

    #[test]
    fn an_action_repeat_out_of_range_is_refused_by_name() {
        for bad in [0, 17] {
            let text = format!("[train]\ntask = \"pendulum\"\nsteps = 1\naction_repeat = {bad}\n");
            let err = RunConfig::parse(&text, "x.toml").unwrap_err().to_string();
            assert!(err.contains(&format!("action_repeat = {bad}")), "{err}");
            assert!(err.contains("16"), "{err}");
        }
        let ok = "[train]\ntask = \"pendulum\"\nsteps = 1\naction_repeat = 16\n";
        assert_eq!(
            RunConfig::parse(ok, "x.toml").unwrap().train.action_repeat,
            16
        );
    }

    #[test]
    fn unknown_keys_are_reported_with_the_file_name() {
        let err = RunConfig::parse(
            "[train]\ntask = \"pendulum\"\nsteps = 1\nstpes = 2\n",
            "x.toml",
        )
        .unwrap_err();
        // The message names the file; its cause, the TOML error, names the key.
        let msg = err.to_string();
        let cause = std::error::Error::source(&err).map(ToString::to_string);
        assert!(msg.contains("x.toml"), "{msg}");
        assert!(
            cause.as_deref().is_some_and(|c| c.contains("stpes")),
            "{cause:?}"
        );
    }
}
