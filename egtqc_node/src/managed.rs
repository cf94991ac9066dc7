//! The policy node's lifecycle ([`Session`], the machine's callbacks): what `configure`,
//! `activate`, `deactivate`, `cleanup`, `shutdown` and error processing do.
//!
//! - `configure` loads and checks the checkpoint named by the `checkpoint` parameter,
//!   starts the learner (paused) and the serving core (inactive); a checkpoint that does not
//!   load is an error: logged, named in `/diagnostics`, and the node returns to
//!   `unconfigured` through error processing, ready to be configured again;
//! - `activate` starts commanding and learning; `deactivate` sends one zero command, stops
//!   commanding and pauses learning;
//! - `cleanup` (and `shutdown`) end the session as an exit does (the online checkpoint is
//!   saved when `save_on_exit` says so) and unload it.
//!
//! Nothing here touches DDS: parameter changes the node must make on itself (locking
//! `checkpoint`, filling in the action bounds) are [`ParamEffect`]s for the shell.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use egtqc_core::checkpoint::SaveHook;
use egtqc_core::memory::Memory;
use egtqc_ros::lifecycle::{Callbacks, LifecycleReport, Outcome, State};
use ros2_client::ParameterValue;

use crate::load::{load, LoadError, Loaded};
use crate::online::{OnlineLearner, OnlineOptions};
use crate::params::{PolicyParams, CHECKPOINT_LOCKED};
use crate::policy::{Policy, Snapshot};
use crate::serving::{Serving, ServingConfig};
use crate::summary::PolicySummary;
use crate::transitions::TransitionBuilder;

/// How long ending a session waits for the learner to write the online checkpoint.
const SAVE_LIMIT: Duration = Duration::from_secs(120);

/// What the learner is started with (from the command line).
#[derive(Clone, Debug)]
pub struct SessionOptions {
    /// Expected task; must match the checkpoint's when given.
    pub task: Option<String>,
    /// Seed of action sampling and of the learner's minibatches.
    pub seed: u64,
    /// Threads of the learner's matrix products.
    pub learner_threads: usize,
    /// New actor weights are served every this many updates.
    pub sync_interval: u64,
    /// Told of each stage of the online checkpoint's saves (fault injection; see
    /// [`OnlineOptions::save_hook`]).
    pub save_hook: Option<Arc<dyn SaveHook>>,
}

/// Why `configure` failed.
#[derive(Debug, thiserror::Error)]
pub enum ConfigureError {
    /// The `checkpoint` parameter is empty.
    #[error("no checkpoint to serve: give --checkpoint DIR or set the `checkpoint` parameter")]
    NoCheckpoint,
    /// The checkpoint cannot be served.
    #[error(transparent)]
    Load(#[from] LoadError),
    /// The learner thread did not start.
    #[error("cannot start the learner thread")]
    Learner(#[source] std::io::Error),
    /// Parameters that do not fit the checkpoint's task.
    #[error("{0}")]
    Params(&'static str),
}

/// A parameter change the node makes on itself (through ros2-client, so `ros2 param` sees
/// it and the usual change notification follows).
#[derive(Clone, Debug, PartialEq)]
pub enum ParamEffect {
    /// Refuse every change of the parameter, with this reason.
    Lock(&'static str, &'static str),
    /// Accept changes again.
    Unlock(&'static str),
    /// Set it.
    Set(&'static str, ParameterValue),
}

/// What is loaded between `configure` and `cleanup`.
pub struct Live {
    /// The serving core.
    pub serving: Serving,
    /// The learner thread.
    pub learner: OnlineLearner,
    /// The action bounds `configure` filled in from the checkpoint, if it did.
    filled: [Option<Vec<f64>>; 2],
}

/// The node's lifecycle side: parameters, the loaded session, and the lifecycle report.
pub struct Session {
    options: SessionOptions,
    params: PolicyParams,
    preloaded: Option<Loaded>,
    live: Option<Live>,
    report: LifecycleReport,
    effects: Vec<ParamEffect>,
    summary: PolicySummary,
    failure: Option<ConfigureError>,
    /// The node's clock now (simulated under `use_sim_time`), set by the shell.
    now: Instant,
}

impl Session {
    /// A session not configured yet, with the node's parameters at start. `preloaded` is a
    /// checkpoint already loaded from `params.checkpoint` (the `autostart` path loads it
    /// before DDS starts, as the node always did); the first `configure` uses it.
    pub fn new(
        options: SessionOptions,
        params: PolicyParams,
        preloaded: Option<Loaded>,
        now: Instant,
    ) -> Self {
        let hardware = options.task.clone().unwrap_or_default();
        Self {
            options,
            params,
            preloaded,
            live: None,
            report: LifecycleReport::new("egtqc_policy", &hardware, now),
            effects: Vec::new(),
            summary: PolicySummary::default(),
            failure: None,
            now,
        }
    }

    /// The node's clock reads `now` (call before each round of callbacks).
    pub fn set_now(&mut self, now: Instant) {
        self.now = now;
    }

    /// Whether the parameters say to follow `/clock`.
    pub fn use_sim_time(&self) -> bool {
        self.params.use_sim_time
    }

    /// Loads the checkpoint the parameters name, checked against `--task`.
    ///
    /// # Errors
    /// [`ConfigureError::NoCheckpoint`] or the loader's error.
    pub fn load(params: &PolicyParams, task: Option<&str>) -> Result<Loaded, ConfigureError> {
        if params.checkpoint.is_empty() {
            return Err(ConfigureError::NoCheckpoint);
        }
        Ok(load(Path::new(&params.checkpoint), task)?)
    }

    /// The loaded session, between `configure` and `cleanup`.
    pub fn live_mut(&mut self) -> Option<&mut Live> {
        self.live.as_mut()
    }

    /// Whether it commands and learns.
    pub fn is_active(&self) -> bool {
        self.live.as_ref().is_some_and(|l| l.serving.is_active())
    }

    /// The lifecycle entry of `/diagnostics`.
    pub fn report_mut(&mut self) -> &mut LifecycleReport {
        &mut self.report
    }

    /// The parameter changes to make on the node, oldest first.
    pub fn take_effects(&mut self) -> Vec<ParamEffect> {
        std::mem::take(&mut self.effects)
    }

    /// Why the last `configure` failed (taken).
    pub fn take_failure(&mut self) -> Option<ConfigureError> {
        self.failure.take()
    }

    /// A parameter changed (validated by the declarations).
    ///
    /// # Errors
    /// The value does not fit [`PolicyParams`]; nothing changed then.
    pub fn set_parameter(&mut self, name: &str, value: &ParameterValue) -> Result<(), String> {
        use egtqc_ros::params::TypedParams;
        self.params.set(name, value)?;
        match &mut self.live {
            Some(live) => live.serving.set_parameter(name, value),
            None => Ok(()),
        }
    }

    /// The summary of the run: the live session is ended first (saving as on exit).
    pub fn finish(mut self) -> PolicySummary {
        self.end();
        self.summary
    }

    /// Ends the live session, if any: save (see [`Serving::exit_save_dir`]), stop the
    /// learner, keep its summary, unlock `checkpoint` and empty the bounds it filled in.
    fn end(&mut self) {
        let Some(live) = self.live.take() else { return };
        let Live {
            serving,
            learner,
            filled,
        } = live;
        self.summary = finish(&serving, learner);
        self.effects.push(ParamEffect::Unlock("checkpoint"));
        let [low, high] = filled;
        for (name, filled, current) in [
            ("action_low", low, &mut self.params.action_low),
            ("action_high", high, &mut self.params.action_high),
        ] {
            // Bounds the user changed since are the user's: they stay.
            if filled.is_some_and(|f| f == *current) {
                current.clear();
                self.effects.push(ParamEffect::Set(
                    name,
                    ParameterValue::DoubleArray(Vec::new()),
                ));
            }
        }
    }

    /// Fills in the action bounds the parameters leave empty from the checkpoint's.
    fn fill_bounds(&mut self, loaded: &Loaded) -> [Option<Vec<f64>>; 2] {
        let interface = &loaded.interface;
        let mut filled = [None, None];
        for (slot, (name, task_bounds, current)) in filled.iter_mut().zip([
            (
                "action_low",
                &interface.action_low,
                &mut self.params.action_low,
            ),
            (
                "action_high",
                &interface.action_high,
                &mut self.params.action_high,
            ),
        ]) {
            if current.is_empty() {
                current.clone_from(task_bounds);
                self.effects.push(ParamEffect::Set(
                    name,
                    ParameterValue::DoubleArray(task_bounds.clone()),
                ));
                *slot = Some(task_bounds.clone());
            }
        }
        filled
    }

    fn configure(&mut self) -> Result<(), ConfigureError> {
        let loaded = match self.preloaded.take() {
            Some(loaded) => loaded,
            None => Self::load(&self.params, self.options.task.as_deref())?,
        };
        let filled = self.fill_bounds(&loaded);
        let checkpoint = PathBuf::from(&self.params.checkpoint);
        tracing::info!(
            "configuring: task {}, checkpoint {}",
            loaded.task(),
            checkpoint.display()
        );
        let (serving, learner) = start(&self.options, loaded, self.params.clone(), checkpoint)?;
        self.live = Some(Live {
            serving: serving.inactive(),
            learner,
            filled,
        });
        self.effects
            .push(ParamEffect::Lock("checkpoint", CHECKPOINT_LOCKED));
        Ok(())
    }
}

impl Callbacks for Session {
    fn on_configure(&mut self) -> Outcome {
        match self.configure() {
            Ok(()) => {
                self.report.succeeded();
                Outcome::Success
            }
            Err(e) => {
                let text = format!("configure failed: {}", egtqc_ros::with_causes(&e));
                tracing::error!("{text}");
                self.report.failed(text);
                self.failure = Some(e);
                Outcome::Error
            }
        }
    }

    fn on_activate(&mut self) -> Outcome {
        let Some(live) = &mut self.live else {
            return Outcome::Error;
        };
        live.serving.activate(self.now);
        self.report.succeeded();
        Outcome::Success
    }

    fn on_deactivate(&mut self) -> Outcome {
        let Some(live) = &mut self.live else {
            return Outcome::Error;
        };
        live.serving.deactivate();
        self.report.succeeded();
        Outcome::Success
    }

    fn on_cleanup(&mut self) -> Outcome {
        self.end();
        self.report.succeeded();
        Outcome::Success
    }

    fn on_shutdown(&mut self, _from: State) -> Outcome {
        self.end();
        self.preloaded = None;
        self.report.succeeded();
        Outcome::Success
    }

    fn on_error(&mut self, from: State) -> Outcome {
        tracing::warn!("error processing after a transition from {from}: unloading");
        // Whatever the failed callback left half-done goes; the node can be configured again.
        self.end();
        Outcome::Success
    }
}

/// The serving core and the learner thread (paused), from the checkpoint.
fn start(
    opts: &SessionOptions,
    loaded: Loaded,
    params: PolicyParams,
    checkpoint: PathBuf,
) -> Result<(Serving, OnlineLearner), ConfigureError> {
    let Loaded {
        checkpoint: mut ckpt,
        interface,
    } = loaded;
    let (spec, goal_dim) = (interface.spec(), interface.goal_dim().unwrap_or(0));
    if goal_dim > 0 && params.recent_mix().is_some() {
        return Err(ConfigureError::Params(crate::params::RECENT_MIX_HER));
    }
    let config = ckpt.meta.config.clone();
    let policy = Policy::new(
        Snapshot::of(&ckpt.learner, 1),
        spec.clone(),
        goal_dim,
        config.learner.kept_atoms(),
    );
    // Continue on the experience the checkpoint was trained with (plain or hindsight): a
    // fresh, tiny buffer with updates on every step overfits and undoes the training.
    let mut memory = ckpt.take_memory().unwrap_or_else(|| {
        Memory::new(
            config.train.buffer_size,
            spec.obs_dim,
            spec.act_dim(),
            (goal_dim > 0).then_some(goal_dim),
            config.train.her.unwrap_or_default(),
        )
    });
    // A checkpoint saved inside an episode holds its first steps; what the node sees next
    // belongs to other episodes, and relabelling must not join the two.
    memory.abandon_episode();
    tracing::info!(
        "online learning starts with {} stored transitions",
        memory.len()
    );
    let online = OnlineOptions {
        initial_version: 1,
        // Paused until `activate`.
        learning: false,
        updates_per_step: params.updates_per_step,
        adaptive: params.adaptive_updates,
        recent_mix: params.recent_mix(),
        freeze_normalization: params.freeze_normalization,
        sync_interval: opts.sync_interval,
        threads: opts.learner_threads,
        channel: 4096,
        seed: opts.seed ^ 0x5eed,
        save_hook: opts.save_hook.clone(),
    };
    let (task, goal) = (interface.name.clone(), interface.goal);
    let learner = OnlineLearner::spawn(ckpt.learner, memory, config, interface, online)
        .map_err(ConfigureError::Learner)?;
    let serving = ServingConfig {
        task,
        policy,
        transitions: TransitionBuilder::new(spec, goal_dim),
        goal,
        params,
        checkpoint,
        seed: opts.seed,
    };
    Ok((Serving::new(serving, Instant::now()), learner))
}

/// The summary, after the save (see [`Serving::exit_save_dir`]); stops the learner.
fn finish(serving: &Serving, learner: OnlineLearner) -> PolicySummary {
    let stats = learner.stats();
    let mut summary =
        PolicySummary::new(serving.counters(), serving.policy_version(), stats.totals());
    // What was learned online is worth keeping: save it when the session ends cleanly.
    if let Some(dir) = serving.exit_save_dir(summary.learner.updates) {
        match learner.request_save(&dir).recv_timeout(SAVE_LIMIT) {
            Ok(Ok(dir)) => {
                tracing::info!("saved the online checkpoint to {}", dir.display());
                summary.saved_checkpoint = Some(dir);
            }
            Ok(Err(e)) => tracing::error!("could not save the online checkpoint: {e}"),
            Err(_) => tracing::error!("the learner did not save the online checkpoint in time"),
        }
    }
    learner.stop();
    summary
}

#[cfg(test)]
mod tests {
    use super::*;
    use egtqc_core::checkpoint::{self, CheckpointError, Save};
    use egtqc_core::env::{GoalRewardKind, GoalRule, TaskInterface};
    use egtqc_core::inference::Inference;
    use egtqc_core::normalize::{NormalizeConfig, ObsNormalizer};
    use egtqc_core::rng::Rng;
    use egtqc_core::run_config::{RunConfig, PENDULUM_TOML};
    use egtqc_core::Learner;
    use egtqc_msgs::GetActionRequest;

    /// A goal task without a simulator: 3 observations, 2-value goals, 2 actions in ±2.
    fn goal_task() -> TaskInterface {
        TaskInterface {
            name: "test:goal".into(),
            obs_dim: 3,
            action_low: vec![-2.0, -2.0],
            action_high: vec![2.0, 2.0],
            max_episode_steps: 5,
            control_timestep: 0.04,
            goal: Some(GoalRule {
                goal_dim: 2,
                distance_threshold: 0.05,
                reward: GoalRewardKind::Sparse,
            }),
        }
    }

    /// Saves, in `dir`, a small goal-task checkpoint trained with `[train.normalize]` whose
    /// statistics have seen inputs far from (0, 1); with `poison` one observation carried NaN
    /// (what a damaged checkpoint holds), so its statistics cannot be loaded.
    fn normalized_checkpoint(dir: &Path, poison: bool) {
        let mut config = RunConfig::parse(PENDULUM_TOML, "pendulum.toml").unwrap();
        config.learner.actor_hidden = vec![16];
        config.learner.critic_hidden = vec![16];
        config.train.normalize = Some(NormalizeConfig::default());
        let mut rng = Rng::seed_from_u64(7);
        let mut learner = Learner::new(config.learner.clone(), 5, 2, &mut rng).unwrap();
        let mut n = ObsNormalizer::new(NormalizeConfig::default(), 3, Some(2));
        for k in 0..30 {
            let x = (k % 7) as f32 * 0.2;
            let obs0 = if poison && k == 3 { f32::NAN } else { 5.0 + x };
            n.observe(
                &[obs0, -4.0 - x, 0.1 * x, 2.0 + x, 2.0],
                Some(&[2.0 - x, 2.5]),
            );
        }
        learner.set_normalizer(Some(n)).unwrap();
        checkpoint::save(Save::new(dir, &config, &goal_task(), &learner)).unwrap();
    }

    /// A session on `dir` that does not save on exit.
    fn session(dir: &Path) -> Session {
        let options = SessionOptions {
            task: None,
            seed: 0,
            learner_threads: 1,
            sync_interval: 50,
            save_hook: None,
        };
        let params = PolicyParams {
            checkpoint: dir.display().to_string(),
            save_on_exit: false,
            ..PolicyParams::default()
        };
        Session::new(options, params, None, Instant::now())
    }

    /// What the node serves for a checkpoint with statistics is what `egtqc eval` computes
    /// with that checkpoint (`Learner::act(input, true, …)`, which normalizes), to the bit,
    /// return atoms included; and it is not what the raw networks would do.
    #[test]
    fn served_mean_actions_with_statistics_are_what_eval_computes() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("normalized");
        normalized_checkpoint(&dir, false);
        let mut eval = checkpoint::load(&dir).unwrap().learner;
        assert!(eval.normalizer().is_some(), "the statistics were saved");
        let mut s = session(&dir);
        assert_eq!(s.on_configure(), Outcome::Success);
        assert_eq!(s.on_activate(), Outcome::Success);
        let spec = goal_task().spec();
        let kept = eval.config().kept_atoms();
        let mut raw = Inference::new(eval.actor(), eval.critic());
        let mut rng = Rng::seed_from_u64(0);
        for (obs, goal) in [
            ([5.3, -4.4, 0.2], [2.1, 2.5]),
            ([4.0, -3.0, 1.0], [1.0, 3.0]),
            ([0.0, 0.0, 0.0], [0.0, 0.0]),
        ] {
            let live = s.live_mut().unwrap();
            let served = live.serving.get_action(&GetActionRequest {
                observation: obs.to_vec(),
                desired_goal: goal.to_vec(),
                deterministic: true,
            });
            assert!(served.success, "{}", served.message);
            let input: Vec<f32> = obs.iter().chain(&goal).map(|&x| x as f32).collect();
            let mut unit = [0.0f32; 2];
            eval.act(&input, true, &mut rng, &mut unit);
            let mut action = vec![0.0; 2];
            spec.scale_action(&unit, &mut action);
            let action = live.serving.params().clip(action);
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&served.action), bits(&action), "{obs:?}");
            let mut normalized = input.clone();
            eval.normalizer().unwrap().normalize(&mut normalized);
            let atoms: Vec<f64> = raw
                .return_atoms(eval.critic(), &normalized, &unit, kept)
                .iter()
                .map(|&z| f64::from(z))
                .collect();
            assert_eq!(bits(&served.return_atoms), bits(&atoms), "{obs:?}");
            // The raw networks on the raw input act otherwise.
            let mut unnormalized = [0.0f32; 2];
            raw.act(eval.actor(), &input, true, &mut rng, &mut unnormalized);
            assert_ne!(unnormalized, unit, "{obs:?}");
        }
        s.finish();
    }

    /// Statistics that do not load (here NaN in the observation mean) make `configure` fail
    /// with the loader's error naming the tensor, and leave the node unconfigured: no panic.
    #[test]
    fn a_checkpoint_with_bad_statistics_fails_configure_with_the_loader_error() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("poisoned");
        normalized_checkpoint(&dir, true);
        let mut s = session(&dir);
        assert_eq!(s.on_configure(), Outcome::Error);
        assert!(s.live_mut().is_none(), "nothing is loaded");
        let err = s.take_failure().expect("the failure is kept");
        let ConfigureError::Load(LoadError::Checkpoint { source, .. }) = &err else {
            panic!("{err:?}")
        };
        assert!(
            matches!(source, CheckpointError::Normalize { .. }),
            "{source:?}"
        );
        let text = egtqc_ros::with_causes(&err);
        assert!(
            text.contains("normalize.obs.mean holds a non-finite value"),
            "{text}"
        );
        // The node can be configured again once the checkpoint is fixed.
        assert_eq!(s.on_error(State::Configuring), Outcome::Success);
        normalized_checkpoint(&dir, false);
        assert_eq!(s.on_configure(), Outcome::Success);
        s.finish();
    }
}
