//! The policy node's lifecycle ([`Session`], the machine's callbacks): what `configure`,
//! `activate`, `deactivate`, `cleanup`, `shutdown` and error processing do.
//!
//! - `configure` loads and checks the checkpoint named by the `checkpoint` parameter (with
//!   `resume`, the autosave of its online session when there is a valid one: see
//!   [`crate::load::resume`]; a refused autosave is logged, set aside as
//!   `<autosave>.refused-<unix seconds>` so the autosaves that follow do not overwrite it, and
//!   the checkpoint is loaded), starts the learner (paused, autosaving as the `autosave_*`
//!   parameters say) and the serving core (inactive); a checkpoint that does not load is an
//!   error: logged, named in `/diagnostics`, and the node returns to `unconfigured` through
//!   error processing, ready to be configured again;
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
use egtqc_core::run_config::NotServable;
use egtqc_ros::lifecycle::{Callbacks, LifecycleReport, Outcome, State};
use ros2_client::ParameterValue;

use crate::load::{load, resume, LoadError, Loaded, ResumeError};
use crate::online::wal::{self, Replay, WalFolder, WalWriter};
use crate::online::{AutosavePlan, Control, Lineage, OnlineLearner, OnlineOptions};
use crate::params::{PolicyParams, CHECKPOINT_LOCKED};
use crate::policy::{Policy, Snapshot};
use crate::policy_steps::PolicyStream;
use crate::serving::{Serving, ServingConfig};
use crate::summary::PolicySummary;
use crate::transitions::TransitionBuilder;

/// How long ending a session waits for the learner to write the online checkpoint.
const SAVE_LIMIT: Duration = Duration::from_secs(120);
/// How long ending a session waits for the learner to store what is queued and run what it
/// owes (at most the backlog cap of updates) before it takes the counts as they stand.
const SETTLE_LIMIT: Duration = Duration::from_secs(30);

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
    /// A policy that reads past commands after the task's observation, on the custom-message
    /// path, whose `Observation` (what sim_bridge publishes) is the task's alone.
    #[error(
        "the checkpoint was trained with train.action_history = {length}: its input ends with \
         the last {length} commands, which an egtqc_msgs/Observation does not carry; serve it \
         with a robot file whose last observation term is {{type: action_history, length: \
         {length}}} (`egtqc robot-config --checkpoint` writes one)"
    )]
    ActionHistory {
        /// The checkpoint's `train.action_history`.
        length: usize,
    },
    /// A combination of `train.time_feature`, `train.action_repeat` and
    /// `train.action_history` the node cannot undo on a robot.
    #[error(transparent)]
    NotServable(#[from] NotServable),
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
    /// How the robot is read; see [`Session::set_robot`].
    robot: RobotPath,
}

/// How the node reads its robot (what `configure` checks a checkpoint against, and whether
/// the observation that ends an episode is answered).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum RobotPath {
    /// sim_bridge's `egtqc_msgs/Observation` messages (the default).
    #[default]
    Messages,
    /// A robot file's standard interfaces ([`crate::robot`]), the robot resetting itself at
    /// episodes' ends: the last observation it shows still needs a command.
    File,
    /// A robot file whose robot holds at episodes' ends until the node resets it
    /// (`robot.reset`): the episode's last observation is not answered.
    FileWithReset,
}

impl RobotPath {
    /// The path of a node with `file` (none: the custom messages).
    pub fn of(file: Option<&egtqc_robot::RobotFile>) -> Self {
        match file {
            None => Self::Messages,
            Some(f) if f.reset.is_some() => Self::FileWithReset,
            Some(_) => Self::File,
        }
    }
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
            robot: RobotPath::Messages,
        }
    }

    /// How the robot is read: through a robot file (`robot.…` parameters) or not. Without one
    /// (the default, the custom-message path) `configure` refuses a checkpoint trained with
    /// `train.action_history`: the `Observation` messages hold the task's observation only,
    /// and the policy would be fed inputs of the wrong size.
    pub fn set_robot(&mut self, robot: RobotPath) {
        self.robot = robot;
    }

    /// The node's clock reads `now` (call before each round of callbacks).
    pub fn set_now(&mut self, now: Instant) {
        self.now = now;
    }

    /// Whether the parameters say to follow `/clock`.
    pub fn use_sim_time(&self) -> bool {
        self.params.use_sim_time
    }

    /// Loads the checkpoint the parameters name, checked against `--task`; with `resume`,
    /// the autosave of its online session instead when there is a valid one (a refused one
    /// is logged and set aside, see the module docs). Logs which it loaded, with its counts.
    ///
    /// # Errors
    /// [`ConfigureError::NoCheckpoint`] or the loader's error (of the checkpoint: an autosave
    /// that does not load is refused, not an error).
    pub fn load(params: &PolicyParams, task: Option<&str>) -> Result<Loaded, ConfigureError> {
        if params.checkpoint.is_empty() {
            return Err(ConfigureError::NoCheckpoint);
        }
        let checkpoint = Path::new(&params.checkpoint);
        if params.resume {
            let autosave = params.autosave_folder(checkpoint);
            match resume(&autosave, checkpoint, task) {
                Ok(Some(loaded)) => {
                    log_loaded("resuming from the autosave", &autosave, &loaded);
                    return Ok(loaded);
                }
                Ok(None) => tracing::info!(
                    "resume: no autosave in {} yet; starting from the checkpoint",
                    autosave.display()
                ),
                Err(e) => refuse(&autosave, &e),
            }
        }
        let loaded = load(checkpoint, task)?;
        log_loaded("starting from the checkpoint", checkpoint, &loaded);
        Ok(loaded)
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
        let Some(live) = &mut self.live else {
            return Ok(());
        };
        live.serving.set_parameter(name, value)?;
        if name.starts_with("autosave_") {
            let plan = autosave_plan(&self.params, live.serving.checkpoint());
            live.learner.control(Control::Autosave(plan));
        }
        Ok(())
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
        let length = loaded.checkpoint.meta.config.train.action_history;
        if length > 0 && self.robot == RobotPath::Messages {
            return Err(ConfigureError::ActionHistory { length });
        }
        let filled = self.fill_bounds(&loaded);
        let checkpoint = PathBuf::from(&self.params.checkpoint);
        tracing::info!(
            "configuring: task {}, checkpoint {}",
            loaded.task(),
            checkpoint.display()
        );
        let (serving, learner) = start(
            &self.options,
            loaded,
            self.params.clone(),
            checkpoint,
            self.robot,
        )?;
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

/// The serving core and the learner thread (paused), from the checkpoint; `robot`: how the
/// robot is read ([`ServingConfig::answers_episode_ends`]).
fn start(
    opts: &SessionOptions,
    loaded: Loaded,
    params: PolicyParams,
    checkpoint: PathBuf,
    robot: RobotPath,
) -> Result<(Serving, OnlineLearner), ConfigureError> {
    let Loaded {
        checkpoint: mut ckpt,
        interface,
        resumed,
    } = loaded;
    let (spec, goal_dim) = (interface.spec(), interface.goal_dim().unwrap_or(0));
    if goal_dim > 0 && params.recent_mix().is_some() {
        return Err(ConfigureError::Params(crate::params::RECENT_MIX_HER));
    }
    let config = ckpt.meta.config.clone();
    let policy_steps = PolicyStream::for_run(&interface, &config.train)?;
    let policy = Policy::new(
        Snapshot::of(&ckpt.learner, 1),
        spec.clone(),
        goal_dim,
        config.learner.kept_atoms(),
    );
    let memory = crate::load::memory(&mut ckpt, &interface);
    // The learner thread breaks the episode the checkpoint (or the write-ahead log) ends
    // inside before it takes anything new (`worker.rs`, `replay`).
    tracing::info!(
        "online learning starts with {} stored transitions",
        memory.len()
    );
    // A fresh start begins a session of its own, even from a checkpoint a node saved. With
    // `resume` the log is replayed past what the loaded checkpoint holds: an autosave's
    // count, or nothing of the session when there was none yet (an autosave of a node
    // without the log holds an unknown part of it: no replay).
    let (lineage, replay_after) = match resumed {
        Some(r) => (
            Lineage {
                origin: r.online.origin,
                transitions: r.online.transitions,
                events: r.online.events.unwrap_or(0),
            },
            r.online.events,
        ),
        None => (
            Lineage {
                origin: ckpt.meta.model_checksum.clone(),
                transitions: 0,
                events: 0,
            },
            Some(0),
        ),
    };
    let autosave = autosave_plan(&params, &checkpoint);
    let (replay, log) = write_ahead_log(
        &autosave,
        &lineage.origin,
        replay_after.filter(|_| params.resume),
    );
    let frozen = params.freeze_normalization;
    let online = OnlineOptions {
        autosave,
        lineage,
        replay,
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
    let mut learner = OnlineLearner::spawn(ckpt.learner, memory, config, interface, online)
        .map_err(ConfigureError::Learner)?;
    if let Some(log) = log {
        learner = learner.with_log(log, frozen);
    }
    let serving = ServingConfig {
        task,
        policy,
        transitions: TransitionBuilder::new(spec, goal_dim),
        policy_steps,
        goal,
        params,
        checkpoint,
        seed: opts.seed,
        answers_episode_ends: robot == RobotPath::File,
    };
    Ok((Serving::new(serving, Instant::now()), learner))
}

/// The session's write-ahead log, on with autosave ([`wal`]): what to replay and the
/// writer of this process's bag. `replay_after` is the count of events the loaded
/// checkpoint holds when it continues the logged session (`resume`); `None` starts a new
/// session, whose log replaces the old one (at its first event). A log that cannot be read
/// is logged and replaced, and one that cannot be written is counted (`wal_failures`): a log
/// is a safety net, not a reason not to serve.
fn write_ahead_log(
    plan: &AutosavePlan,
    origin: &str,
    replay_after: Option<u64>,
) -> (Replay, Option<WalWriter>) {
    if !plan.is_on() {
        return (Replay::default(), None);
    }
    let folder = WalFolder::of_autosave(&plan.dir);
    let Some(after) = replay_after else {
        return (
            Replay::default(),
            Some(WalWriter::new(folder, origin, 1, true)),
        );
    };
    let replay = match folder.read(origin) {
        Ok(logged) => {
            let replay = wal::plan_replay(logged, after);
            if let Err(e) = folder.prune(after) {
                tracing::warn!("write-ahead log: {}", egtqc_ros::with_causes(&e));
            }
            if !replay.holes.is_empty() {
                tracing::warn!(
                    "write-ahead log: events {:?} are missing (handed over, not logged, \
                     before a kill); each is replayed as a gap",
                    replay.holes
                );
            }
            replay
        }
        Err(e) => {
            tracing::error!(
                "write-ahead log: {}; a new log starts",
                egtqc_ros::with_causes(&e)
            );
            clear(&folder);
            Replay {
                last: after,
                ..Replay::default()
            }
        }
    };
    let next = replay.last + 1;
    (replay, Some(WalWriter::new(folder, origin, next, false)))
}

fn clear(folder: &WalFolder) {
    if let Err(e) = folder.clear() {
        tracing::warn!("write-ahead log: {}", egtqc_ros::with_causes(&e));
    }
}

/// The autosave plan the parameters give for the served `checkpoint`: off when it would
/// write over the served checkpoint itself (a save replaces its folder whole).
fn autosave_plan(params: &PolicyParams, checkpoint: &Path) -> AutosavePlan {
    let dir = params.autosave_folder(checkpoint);
    let plan = AutosavePlan {
        dir,
        every_transitions: params.autosave_transitions,
        every: params.autosave_period(),
    };
    if plan.is_on() && same_folder(&plan.dir, checkpoint) {
        tracing::error!(
            "autosave_dir {} is the served checkpoint: autosave is off (give another folder)",
            plan.dir.display()
        );
        return AutosavePlan::off();
    }
    if plan.is_on() {
        tracing::info!(
            "autosave to {} every {}{}{}",
            plan.dir.display(),
            plan.every
                .map_or(String::new(), |p| format!("{:.1} s", p.as_secs_f64())),
            if plan.every.is_some() && plan.every_transitions > 0 {
                " and every "
            } else {
                ""
            },
            match plan.every_transitions {
                0 => String::new(),
                n => format!("{n} transitions"),
            }
        );
    }
    plan
}

/// Whether `a` and `b` name the same folder (as they are, or once resolved when both exist).
fn same_folder(a: &Path, b: &Path) -> bool {
    a == b
        || matches!(
            (a.canonicalize(), b.canonicalize()),
            (Ok(a), Ok(b)) if a == b
        )
}

/// Logs what `configure` starts from: `what` in `dir`, with its counts.
fn log_loaded(what: &str, dir: &Path, loaded: &Loaded) {
    let meta = &loaded.checkpoint.meta;
    let buffer = meta.her.as_ref().map_or(meta.replay_len, |h| h.n_complete);
    match &loaded.resumed {
        Some(r) => tracing::info!(
            "{what} {}: {} updates, {buffer} transitions in the buffer, {} transitions stored \
             in the online session ({} by the process that saved it)",
            dir.display(),
            meta.updates,
            r.online.transitions,
            r.online.session_transitions
        ),
        None => tracing::info!(
            "{what} {}: {} updates, {buffer} transitions in the buffer",
            dir.display(),
            meta.updates
        ),
    }
}

/// Logs why the autosave in `dir` is not resumed from, and sets it aside (unless the fault
/// is the served checkpoint's), so the autosaves of this session do not replace it.
fn refuse(dir: &Path, e: &ResumeError) {
    tracing::error!(
        "resume: refusing the autosave: {}; starting from the checkpoint",
        egtqc_ros::with_causes(e)
    );
    if matches!(e, ResumeError::Served(_)) || !dir.exists() {
        return;
    }
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let name = dir
        .file_name()
        .map_or_else(|| "autosave".into(), |n| n.to_string_lossy().into_owned());
    let aside = dir.with_file_name(format!("{name}.refused-{secs}"));
    match std::fs::rename(dir, &aside) {
        Ok(()) => tracing::warn!("the refused autosave is kept as {}", aside.display()),
        Err(e) => tracing::warn!(
            "could not set the refused autosave {} aside ({e}): the next autosave replaces it",
            dir.display()
        ),
    }
    // Its write-ahead log goes with it: replayed onto the checkpoint it would hand over a
    // session's later part without its start.
    let log = WalFolder::of_autosave(dir);
    if log.path().exists() {
        let aside = WalFolder::of_autosave(&aside);
        if let Err(e) = std::fs::rename(log.path(), aside.path()) {
            tracing::warn!(
                "could not set the write-ahead log {} aside ({e}): a new session replaces it",
                log.path().display()
            );
        }
    }
}

/// The summary, after the save (see [`Serving::exit_save_dir`]); stops the learner.
fn finish(serving: &Serving, learner: OnlineLearner) -> PolicySummary {
    // Everything handed over is stored, and the updates it owes are run, before the counts
    // are taken: the summary then counts what the exit save holds (the numbers posted last
    // can be a turn behind the events still queued).
    let stats = learner.settled_stats(SETTLE_LIMIT);
    let mut summary =
        PolicySummary::new(serving.counters(), serving.policy_version(), stats.totals());
    // What was learned online is worth keeping: save it when the session ends cleanly.
    if let Some(dir) = serving.exit_save_dir(summary.learner.updates) {
        summary.saved_checkpoint = learner.save_and_wait(&dir, SAVE_LIMIT, "the online checkpoint");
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

    /// A checkpoint trained with an action history is refused on the custom-message path,
    /// naming the key and the way out, and served through a robot file.
    #[test]
    fn an_action_history_checkpoint_needs_a_robot_file() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("history");
        let mut config = RunConfig::parse(PENDULUM_TOML, "pendulum.toml").unwrap();
        config.learner.actor_hidden = vec![16];
        config.learner.critic_hidden = vec![16];
        config.train.action_history = 2;
        let mut task = goal_task();
        task.obs_dim += 2 * 2;
        let mut rng = Rng::seed_from_u64(7);
        let learner = Learner::new(config.learner.clone(), 9, 2, &mut rng).unwrap();
        checkpoint::save(Save::new(&dir, &config, &task, &learner)).unwrap();
        let mut s = session(&dir);
        assert_eq!(s.on_configure(), Outcome::Error);
        let text = egtqc_ros::with_causes(s.failure.as_ref().unwrap());
        assert!(text.contains("train.action_history = 2"), "{text}");
        assert!(text.contains("robot file"), "{text}");
        assert!(s.live.is_none());
        s.set_robot(RobotPath::File);
        assert_eq!(s.on_configure(), Outcome::Success);
        s.finish();
    }

    /// A pendulum checkpoint trained with `time_feature`, `action_repeat` and `history`.
    fn wrapped_checkpoint(dir: &Path, time_feature: bool, repeat: usize, history: usize) {
        let mut config = RunConfig::parse(PENDULUM_TOML, "pendulum.toml").unwrap();
        config.learner.actor_hidden = vec![16];
        config.learner.critic_hidden = vec![16];
        config.train.time_feature = time_feature;
        config.train.action_repeat = repeat;
        config.train.action_history = history;
        let mut task = goal_task();
        task.obs_dim += usize::from(time_feature) + 2 * history;
        task.max_episode_steps = task.max_episode_steps.div_ceil(repeat);
        task.control_timestep *= repeat as f64;
        let mut rng = Rng::seed_from_u64(7);
        let input = task.policy_input_dim();
        let learner = Learner::new(config.learner.clone(), input, 2, &mut rng).unwrap();
        checkpoint::save(Save::new(dir, &config, &task, &learner)).unwrap();
    }

    /// A checkpoint trained with the time feature or action repeat is served on every path
    /// (the robot's steps become the policy's, `policy_steps`); one whose action history
    /// would run over repeated actions is refused, naming both keys.
    #[test]
    fn time_feature_and_action_repeat_checkpoints_are_served_on_every_path() {
        let tmp = tempfile::tempdir().unwrap();
        for (time_feature, repeat) in [(true, 1), (false, 2), (true, 3)] {
            let dir = tmp.path().join(format!("{time_feature}-{repeat}"));
            wrapped_checkpoint(&dir, time_feature, repeat, 0);
            for robot in [
                RobotPath::Messages,
                RobotPath::File,
                RobotPath::FileWithReset,
            ] {
                let mut s = session(&dir);
                s.set_robot(robot);
                assert_eq!(s.on_configure(), Outcome::Success, "{robot:?}");
                s.finish();
            }
        }
        let dir = tmp.path().join("history-over-repeat");
        wrapped_checkpoint(&dir, false, 2, 1);
        let mut s = session(&dir);
        s.set_robot(RobotPath::File);
        assert_eq!(s.on_configure(), Outcome::Error);
        let text = egtqc_ros::with_causes(s.failure.as_ref().unwrap());
        assert!(text.contains("train.action_history = 1"), "{text}");
        assert!(text.contains("train.action_repeat = 2"), "{text}");
        assert!(s.live.is_none());
        s.finish();
    }

    /// A session on `dir` that autosaves every 5 transitions beside it, resuming or not.
    fn autosaving(dir: &Path, resume: bool) -> Session {
        let mut s = session(dir);
        s.params.autosave_transitions = 5;
        s.params.autosave_seconds = 0.0;
        s.params.resume = resume;
        s
    }

    /// The session's learner stats once it is at rest.
    fn settled(s: &mut Session) -> crate::online::LearnerStats {
        let live = s.live_mut().unwrap();
        live.learner
            .settle()
            .recv_timeout(Duration::from_secs(30))
            .unwrap()
    }

    /// Offers one 5-step episode of the goal task to the session's learner and returns the
    /// learner's stats once it is at rest.
    fn episode(s: &mut Session) -> crate::online::LearnerStats {
        use crate::transitions::{Event, Transition};
        let live = s.live_mut().unwrap();
        for t in 0..5 {
            let x = t as f32 * 0.1;
            live.learner.offer(Event::Transition(Transition {
                obs: vec![x, 1.0, -x],
                action: vec![0.5, -0.5],
                reward: -1.0,
                next_obs: vec![x + 0.1, 1.0, -x],
                terminated: false,
                truncated: t == 4,
                goals: Some([vec![x, 0.0], vec![1.0, 1.0], vec![x + 0.1, 0.0]]),
            }));
        }
        settled(s)
    }

    /// `resume` configures from the autosave of this checkpoint's session and continues
    /// its counts; a damaged autosave is refused and set aside, and the node starts from its
    /// checkpoint (and autosaves afresh).
    #[test]
    fn resume_continues_from_the_autosave_and_a_damaged_one_is_refused() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("checkpoint");
        normalized_checkpoint(&dir, false);
        let auto = crate::params::default_autosave_dir(&dir);
        let mut first = autosaving(&dir, false);
        assert_eq!(first.on_configure(), Outcome::Success);
        assert_eq!(episode(&mut first).autosave.autosaves, 1);
        // What a SIGKILL leaves: the autosave (the summary's exit save is off anyway).
        drop(first);
        let saved = checkpoint::load_meta(&auto).unwrap();
        assert_eq!(saved.online.as_ref().map(|o| o.transitions), Some(5));

        let mut second = autosaving(&dir, true);
        assert_eq!(second.on_configure(), Outcome::Success);
        let s = settled(&mut second);
        assert_eq!(
            (s.updates, s.buffer_size),
            (saved.updates, 5),
            "the autosave's learner and buffer"
        );
        let s = episode(&mut second);
        assert_eq!((s.buffer_size, s.transitions), (10, 5));
        let again = checkpoint::load_meta(&auto).unwrap().online.unwrap();
        assert_eq!((again.transitions, again.session_transitions), (10, 5));
        second.finish();

        let model = auto.join(checkpoint::MODEL_FILE);
        let mut bytes = std::fs::read(&model).unwrap();
        bytes[100] ^= 1;
        std::fs::write(&model, bytes).unwrap();
        let mut third = autosaving(&dir, true);
        assert_eq!(third.on_configure(), Outcome::Success);
        assert_eq!(
            settled(&mut third).buffer_size,
            0,
            "the checkpoint's (empty) buffer"
        );
        let aside: Vec<_> = std::fs::read_dir(tmp.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.starts_with("checkpoint-autosave.refused-"))
            .collect();
        assert_eq!(aside.len(), 2, "set aside, with its log: {aside:?}");
        assert_eq!(aside.iter().filter(|n| n.ends_with(".wal")).count(), 1);
        assert!(!auto.exists());
        let s = episode(&mut third);
        assert_eq!(s.autosave.autosaves, 1);
        let fresh = checkpoint::load_meta(&auto).unwrap().online.unwrap();
        assert_eq!(fresh.transitions, 5, "a session of its own");
        third.finish();
    }

    /// The autosave parameters are live: set while configured, they reach the learner.
    #[test]
    fn autosave_parameters_set_while_configured_reach_the_learner() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("checkpoint");
        normalized_checkpoint(&dir, false);
        let mut s = session(&dir);
        s.params.autosave_seconds = 0.0;
        assert_eq!(s.on_configure(), Outcome::Success);
        assert_eq!(episode(&mut s).autosave.autosaves, 0, "off");
        let auto = tmp.path().join("elsewhere");
        let text = ParameterValue::String(auto.display().to_string());
        s.set_parameter("autosave_dir", &text).unwrap();
        s.set_parameter("autosave_transitions", &ParameterValue::Integer(5))
            .unwrap();
        // Counted from the start (no autosave yet): due at the 6th transition, inside the
        // second episode, whose first step the autosave holds as the episode in progress.
        let a = episode(&mut s).autosave;
        assert_eq!((a.autosaves, a.last_autosave_transitions), (1, 6));
        let her = checkpoint::load_meta(&auto).unwrap().her.unwrap();
        assert_eq!((her.n_complete, her.cur_len), (5, 1));
        // Over the served checkpoint: refused, autosave off, the checkpoint untouched.
        let served = ParameterValue::String(dir.display().to_string());
        s.set_parameter("autosave_dir", &served).unwrap();
        let before = std::fs::read(dir.join(checkpoint::META_FILE)).unwrap();
        assert_eq!(episode(&mut s).autosave.autosaves, 1);
        assert_eq!(
            std::fs::read(dir.join(checkpoint::META_FILE)).unwrap(),
            before
        );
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
