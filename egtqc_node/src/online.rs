//! The learner thread: stores transitions, runs EG-TQC updates at a configurable
//! update-to-data ratio, and hands the serving side new actor/critic snapshots.
//!
//! The serving loop never waits on it: transitions go through a bounded channel with
//! `try_send` (a full channel drops the transition and counts it), and snapshots are picked
//! up with `try_lock`. When updates fall behind the data, the backlog is capped rather than
//! allowed to grow without bound; the backlog, the updates skipped beyond the cap and the
//! updates actually run per transition are in the stats, so status says how far behind the
//! learner is.
//!
//! With `adaptive_updates` the learner uses the time it would spend waiting for the next
//! transition: once it owes nothing, it runs extra updates until the next transition arrives,
//! at most [`MAX_UPDATES_PER_STEP`] per transition in all (the budget is per transition and
//! does not accumulate, so a robot standing still is not overfitted to). Without it the
//! updates and their random draws are exactly those of `updates_per_step`.
//!
//! A rollback ([`OnlineLearner::rollback`]) makes the learner continue from a snapshot it
//! published earlier: actor, critics, target critics, log α, γ_H and its velocity come from
//! the snapshot; the Adam states of actor, critics and α are kept (their second moments are
//! the gradient scale, which a restart at zero would turn into full-size first steps, and
//! the first moments fade within ~10 updates); the update count keeps counting; the replay
//! buffer is kept whole (it is data, not policy). Snapshots it made before are discarded.
//! The input statistics come back with the snapshot too: the weights were trained on inputs
//! scaled by those, not by what the statistics have drifted to since.
//!
//! A learner trained with observation normalization (`[train.normalize]`) owns its input
//! statistics ([`egtqc_core::normalize`]); replay keeps raw observations. Every stored
//! transition updates the statistics with the input its action was chosen on (observation
//! and desired goal, and for goal tasks the goal achieved then), as the trainer updates them
//! with every collected step, unless `freeze_normalization` holds them still; every sampled
//! minibatch is normalized before the update; the snapshots published carry the statistics
//! of their moment, so serving normalizes as the learner did; a checkpoint saved here stores
//! them (the learner owns them, and the run configuration is the checkpoint's, whose
//! `[train.normalize]` is the one they were made with). Without statistics all of this is a
//! no-op and the numbers are those of a node that never heard of normalization.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use egtqc_core::checkpoint::{self, CheckpointError, Save, SaveHook};
use egtqc_core::env::{GoalReward, TaskInterface};
use egtqc_core::memory::{Memory, StepGoals};
use egtqc_core::replay::RecentMix;
use egtqc_core::rng::Rng;
use egtqc_core::run_config::RunConfig;
use egtqc_core::{Batch, Learner, LearnerState};

use crate::params::MAX_UPDATES_PER_STEP;
use crate::policy::Snapshot;
use crate::transitions::{Event, Transition};

/// Numbers for `/egtqc_policy/status`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LearnerStats {
    /// The learned discount γ_H.
    pub gamma_h: f64,
    /// Its velocity (the discount's optimiser state).
    pub gamma_velocity: f64,
    /// The temperature loss J(α) of the last update.
    pub j_alpha: f64,
    /// The entropy temperature α.
    pub alpha: f64,
    /// The policy's entropy estimate of the last update.
    pub entropy: f64,
    /// Critic loss of the last update.
    pub critic_loss: f64,
    /// Actor loss of the last update.
    pub actor_loss: f64,
    /// Gradient steps taken (including the checkpoint's).
    pub updates: u64,
    /// Transitions in the replay buffer.
    pub buffer_size: u64,
    /// Version of the newest published weights.
    pub policy_version: u64,
    /// Transitions stored since the start.
    pub transitions: u64,
    /// Transitions dropped because the channel was full.
    pub dropped_transitions: u64,
    /// Updates owed beyond the backlog cap, never run.
    pub skipped_updates: u64,
    /// Breaks in the observation stream (lost messages).
    pub gaps: u64,
    /// Updates owed right now.
    pub update_backlog: u64,
    /// Updates run per stored transition over the last [`RATE_WINDOW`] with transitions.
    pub updates_per_step_effective: f64,
    /// Updates `adaptive_updates` ran beyond `updates_per_step`.
    pub extra_updates: u64,
    /// Rollbacks the learner applied.
    pub rollbacks: u64,
}

/// State shared between the learner thread and the node.
#[derive(Debug)]
pub struct Shared {
    /// Whether updates run (transitions are stored either way).
    pub learning: AtomicBool,
    /// Updates per stored transition.
    pub updates_per_step: AtomicU64,
    /// Whether idle time goes into extra updates (see the module docs).
    pub adaptive: AtomicBool,
    /// Whether stored transitions leave the input statistics alone (`freeze_normalization`).
    pub freeze_normalization: AtomicBool,
    /// `recent_fraction` as f64 bits (0: uniform minibatches) and `recent_window`.
    recent_fraction: AtomicU64,
    recent_window: AtomicU64,
    stats: Mutex<LearnerStats>,
    snapshot: Mutex<Option<Snapshot>>,
    dropped: AtomicU64,
    /// Set when the node shuts down: queued work is abandoned.
    stopping: AtomicBool,
}

impl Shared {
    /// Sets the minibatch mix the next updates use (`None`: uniform over the whole buffer).
    pub fn set_recent_mix(&self, mix: Option<RecentMix>) {
        let (fraction, window) = mix.map_or((0.0, 1), |m| (m.fraction, m.window as u64));
        self.recent_window.store(window, Ordering::Relaxed);
        self.recent_fraction
            .store(fraction.to_bits(), Ordering::Relaxed);
    }

    /// The minibatch mix in force.
    pub fn recent_mix(&self) -> Option<RecentMix> {
        let fraction = f64::from_bits(self.recent_fraction.load(Ordering::Relaxed));
        (fraction > 0.0).then(|| RecentMix {
            fraction,
            window: self.recent_window.load(Ordering::Relaxed) as usize,
        })
    }

    /// A copy of the current numbers.
    pub fn stats(&self) -> LearnerStats {
        let mut s = self.stats.lock().map(|s| s.clone()).unwrap_or_default();
        s.dropped_transitions = self.dropped.load(Ordering::Relaxed);
        s
    }
}

/// How the learner thread runs.
#[derive(Clone, Debug)]
pub struct OnlineOptions {
    /// Publish a snapshot every this many updates.
    pub sync_interval: u64,
    /// Threads for the matrix products.
    pub threads: usize,
    /// Capacity of the transition channel.
    pub channel: usize,
    /// Seed of the minibatch sampling.
    pub seed: u64,
    /// Version number of the weights the learner starts from.
    pub initial_version: u64,
    /// Whether learning starts switched on.
    pub learning: bool,
    /// Initial updates per stored transition.
    pub updates_per_step: u64,
    /// Whether `adaptive_updates` starts switched on.
    pub adaptive: bool,
    /// The minibatch mix at start (`recent_fraction`, `recent_window`).
    pub recent_mix: Option<RecentMix>,
    /// Whether the input statistics start frozen (`freeze_normalization`).
    pub freeze_normalization: bool,
    /// Told of each stage of the online checkpoint's saves: the fault tests' hook, which
    /// the binary builds from `EGTQC_FAULT_SAVE_PAUSE`; `None` in normal use.
    pub save_hook: Option<Arc<dyn SaveHook>>,
}

/// Orders that bypass the bounded transition queue (they must never be dropped).
enum Control {
    RollBack { snapshot: Arc<Snapshot>, epoch: u64 },
}

enum Command {
    Event(Box<Event>),
    Save {
        dir: PathBuf,
        reply: mpsc::Sender<Result<PathBuf, String>>,
    },
}

/// Handle of the running learner thread.
pub struct OnlineLearner {
    tx: Option<SyncSender<Command>>,
    control: mpsc::Sender<Control>,
    shared: Arc<Shared>,
    handle: Option<JoinHandle<()>>,
}

impl OnlineLearner {
    /// Starts the thread. `task` is the interface saved checkpoints record; for goal tasks
    /// its goal rule is HER's reward function.
    ///
    /// # Errors
    /// The thread cannot be spawned.
    pub fn spawn(
        learner: Learner,
        memory: Memory,
        config: RunConfig,
        task: TaskInterface,
        opts: OnlineOptions,
    ) -> std::io::Result<Self> {
        let (initial_version, learning, updates_per_step) =
            (opts.initial_version, opts.learning, opts.updates_per_step);
        let shared = Arc::new(Shared {
            learning: AtomicBool::new(learning),
            updates_per_step: AtomicU64::new(updates_per_step),
            adaptive: AtomicBool::new(opts.adaptive),
            freeze_normalization: AtomicBool::new(opts.freeze_normalization),
            recent_fraction: AtomicU64::new(0),
            recent_window: AtomicU64::new(1),
            stats: Mutex::new(LearnerStats::default()),
            snapshot: Mutex::new(None),
            dropped: AtomicU64::new(0),
            stopping: AtomicBool::new(false),
        });
        shared.set_recent_mix(opts.recent_mix);
        let (tx, rx) = mpsc::sync_channel(opts.channel.max(1));
        let (control, control_rx) = mpsc::channel();
        let thread_shared = Arc::clone(&shared);
        let handle = std::thread::Builder::new()
            .name("learner".into())
            .spawn(move || {
                let threads = opts.threads.max(1);
                let worker = Worker {
                    learner: learner.with_threads(threads),
                    memory,
                    config,
                    task,
                    shared: thread_shared,
                    version: initial_version,
                    epoch: 0,
                    rng: Rng::seed_from_u64(opts.seed),
                    seen: Vec::new(),
                    control: control_rx,
                    opts,
                };
                match rayon::ThreadPoolBuilder::new().num_threads(threads).build() {
                    Ok(pool) => pool.install(|| worker.run(rx)),
                    Err(e) => tracing::error!("learner thread pool: {e}; learning disabled"),
                }
            })?;
        let learner = Self {
            tx: Some(tx),
            control,
            shared,
            handle: Some(handle),
        };
        learner.publish_initial(initial_version);
        Ok(learner)
    }

    fn publish_initial(&self, version: u64) {
        if let Ok(mut s) = self.shared.stats.lock() {
            s.policy_version = version;
        }
    }

    /// The shared switches and numbers.
    pub fn shared(&self) -> &Arc<Shared> {
        &self.shared
    }

    /// Hands over a stream event; never blocks. Returns false when it was dropped.
    pub fn offer(&self, event: Event) -> bool {
        let Some(tx) = &self.tx else { return false };
        match tx.try_send(Command::Event(Box::new(event))) {
            Ok(()) => true,
            Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => {
                self.shared.dropped.fetch_add(1, Ordering::Relaxed);
                false
            }
        }
    }

    /// Makes the learner continue from `snapshot` (see the module docs); `epoch` is the
    /// number of rollbacks so far, which the snapshots it publishes afterwards carry.
    pub fn rollback(&self, snapshot: Arc<Snapshot>, epoch: u64) {
        if self
            .control
            .send(Control::RollBack { snapshot, epoch })
            .is_err()
        {
            tracing::error!("the learner stopped: it cannot roll back");
        }
    }

    /// Asks for a resumable checkpoint in `dir`; the answer comes on the returned channel.
    pub fn request_save(&self, dir: &Path) -> Receiver<Result<PathBuf, String>> {
        let (reply, rx) = mpsc::channel();
        let command = Command::Save {
            dir: dir.to_path_buf(),
            reply: reply.clone(),
        };
        let sent = self
            .tx
            .as_ref()
            .is_some_and(|tx| tx.try_send(command).is_ok());
        if !sent {
            let _ = reply.send(Err("the learner is busy or stopped; try again".into()));
        }
        rx
    }

    /// The newest snapshot not yet taken, if the lock is free right now.
    pub fn take_snapshot(&self) -> Option<Snapshot> {
        self.shared
            .snapshot
            .try_lock()
            .ok()
            .and_then(|mut s| s.take())
    }

    /// Stops the thread; queued transitions and owed updates are abandoned.
    pub fn stop(mut self) {
        self.shutdown();
    }

    fn shutdown(&mut self) {
        self.shared.stopping.store(true, Ordering::Relaxed);
        self.tx = None;
        if let Some(h) = self.handle.take() {
            if h.join().is_err() {
                tracing::error!("the learner thread panicked");
            }
        }
    }
}

impl Drop for OnlineLearner {
    fn drop(&mut self) {
        self.shutdown();
    }
}

/// Most updates owed at once: beyond this the learner cannot keep up, and piling up work
/// would only make the policy lag further behind the data.
const MAX_BACKLOG: u64 = 64;

/// Period over which `updates_per_step_effective` is measured.
pub const RATE_WINDOW: Duration = Duration::from_secs(1);

/// Updates per transition over the last [`RATE_WINDOW`] that had transitions.
struct RateMeter {
    start: Instant,
    transitions: u64,
    updates: u64,
}

impl RateMeter {
    fn new(transitions: u64, updates: u64) -> Self {
        Self {
            start: Instant::now(),
            transitions,
            updates,
        }
    }

    /// The ratio when a window closed with transitions in it.
    fn measure(&mut self, transitions: u64, updates: u64) -> Option<f64> {
        if self.start.elapsed() < RATE_WINDOW {
            return None;
        }
        let (dt, du) = (transitions - self.transitions, updates - self.updates);
        *self = Self::new(transitions, updates);
        (dt > 0).then(|| du as f64 / dt as f64)
    }
}

/// The learner's work in hand: updates owed, and the extra ones `adaptive_updates` may still
/// run before the next transition.
#[derive(Default)]
struct Owed {
    updates: u64,
    extra: u64,
}

struct Worker {
    learner: Learner,
    memory: Memory,
    config: RunConfig,
    task: TaskInterface,
    shared: Arc<Shared>,
    version: u64,
    epoch: u64,
    rng: Rng,
    /// The policy input of the transition being stored (observation, desired goal), for the
    /// input statistics; reused so storing allocates nothing for it.
    seen: Vec<f32>,
    control: Receiver<Control>,
    opts: OnlineOptions,
}

impl Worker {
    fn run(mut self, rx: Receiver<Command>) {
        let lc = &self.config.learner;
        let mut batch = Batch::zeros(
            lc.batch_size,
            self.learner.obs_dim(),
            self.learner.act_dim(),
        );
        let mut owed = Owed::default();
        let mut stats = LearnerStats {
            policy_version: self.version,
            gamma_h: self.learner.discount().gamma(),
            gamma_velocity: self.learner.discount().velocity(),
            alpha: f64::from(self.learner.temperature().alpha()),
            ..LearnerStats::default()
        };
        let mut since_sync = 0u64;
        let mut rate = RateMeter::new(0, self.learner.updates());
        loop {
            if self.shared.stopping.load(Ordering::Relaxed) {
                break;
            }
            while let Ok(control) = self.control.try_recv() {
                self.apply(control, &mut stats, &mut since_sync);
            }
            // Store everything that has arrived before the next update: storing is cheap,
            // and a transition left in the channel may be dropped when it fills up.
            let idle = (owed.updates == 0 && owed.extra == 0) || !self.can_update();
            let mut next = if idle {
                match rx.recv_timeout(Duration::from_millis(50)) {
                    Ok(c) => Some(c),
                    Err(RecvTimeoutError::Timeout) => None,
                    Err(RecvTimeoutError::Disconnected) => break,
                }
            } else {
                rx.try_recv().ok()
            };
            while let Some(command) = next.take() {
                self.handle(command, &mut owed, &mut stats);
                next = rx.try_recv().ok();
            }
            if !self.shared.learning.load(Ordering::Relaxed) {
                owed = Owed::default();
            }
            if !self.shared.adaptive.load(Ordering::Relaxed) {
                owed.extra = 0;
            }
            self.step(&mut owed, &mut batch, &mut stats, &mut since_sync);
            stats.updates = self.learner.updates();
            stats.buffer_size = self.memory.len() as u64;
            stats.policy_version = self.version;
            stats.update_backlog = owed.updates;
            if let Some(r) = rate.measure(stats.transitions, stats.updates) {
                stats.updates_per_step_effective = r;
            }
            if let Ok(mut s) = self.shared.stats.lock() {
                *s = stats.clone();
            }
        }
    }

    /// One owed update, else (nothing owed, nothing waiting in the queue) one extra update.
    fn step(
        &mut self,
        owed: &mut Owed,
        batch: &mut Batch,
        stats: &mut LearnerStats,
        since_sync: &mut u64,
    ) {
        if !self.can_update() || (owed.updates == 0 && owed.extra == 0) {
            return;
        }
        let extra = owed.updates == 0;
        match self.update(batch, stats, since_sync) {
            Ok(()) if extra => {
                owed.extra -= 1;
                stats.extra_updates += 1;
            }
            Ok(()) => owed.updates -= 1,
            Err(e) => {
                tracing::warn!("cannot sample a batch: {}", egtqc_ros::with_causes(&e));
                *owed = Owed::default();
            }
        }
    }

    fn apply(&mut self, control: Control, stats: &mut LearnerStats, since_sync: &mut u64) {
        let Control::RollBack { snapshot, epoch } = control;
        match self.restore(&snapshot) {
            Ok(learner) => {
                self.learner = learner;
                self.epoch = epoch;
                *since_sync = 0;
                stats.rollbacks += 1;
                // Weights made before the rollback must not be served after it.
                if let Ok(mut slot) = self.shared.snapshot.lock() {
                    *slot = None;
                }
                tracing::info!(
                    "learner continues from policy version {} (rollback {epoch})",
                    snapshot.version
                );
            }
            // Cannot happen with the learner's own snapshots; the node then keeps serving the
            // best weights (it drops snapshots of the old epoch) while this is in the log.
            Err(e) => tracing::error!(
                "the learner cannot roll back: {}",
                egtqc_ros::with_causes(&e)
            ),
        }
    }

    /// A learner with `snapshot`'s networks, controllers and input statistics and this one's
    /// optimiser state and update count (see the module docs).
    fn restore(&self, snapshot: &Snapshot) -> Result<Learner, egtqc_core::tqc::LearnerError> {
        let current = self.learner.export_state();
        let state = LearnerState {
            actor: snapshot.actor.net().params().to_vec(),
            critic: snapshot.critic.params().to_vec(),
            critic_target: snapshot.critic_target.params().to_vec(),
            log_alpha: snapshot.log_alpha,
            gamma: snapshot.gamma,
            velocity: snapshot.velocity,
            ..current
        };
        let mut learner = Learner::from_state(
            self.learner.config().clone(),
            self.learner.obs_dim(),
            self.learner.act_dim(),
            state,
        )?;
        learner.set_normalizer(snapshot.normalizer.clone())?;
        Ok(learner.with_threads(self.opts.threads.max(1)))
    }

    /// One update on a fresh minibatch (relabelled with the goal rule on goal tasks, then
    /// normalized with the input statistics, if any: replay holds raw observations); every
    /// `sync_interval` updates the new weights are published.
    fn update(
        &mut self,
        batch: &mut Batch,
        stats: &mut LearnerStats,
        since_sync: &mut u64,
    ) -> Result<(), egtqc_core::memory::MemoryError> {
        let goal = self.task.goal.as_ref().map(|g| g as &dyn GoalReward);
        let mix = self.shared.recent_mix();
        self.memory
            .sample_mixed_into(batch, goal, mix, &mut self.rng)?;
        self.learner.normalize_batch(batch);
        let u = self.learner.update(batch, &mut self.rng);
        stats.gamma_h = u.discount.gamma;
        stats.gamma_velocity = u.discount.velocity;
        stats.j_alpha = u.alpha_loss;
        stats.alpha = u.alpha;
        stats.entropy = u.entropy;
        stats.critic_loss = u.critic_loss;
        stats.actor_loss = u.actor_loss;
        *since_sync += 1;
        if *since_sync >= self.opts.sync_interval.max(1) {
            *since_sync = 0;
            self.version += 1;
            if let Ok(mut slot) = self.shared.snapshot.lock() {
                *slot = Some(Snapshot::of(&self.learner, self.version).with_epoch(self.epoch));
            }
        }
        Ok(())
    }

    fn handle(&mut self, command: Command, owed: &mut Owed, stats: &mut LearnerStats) {
        match command {
            Command::Event(event) => match *event {
                Event::Transition(t) => match self.store(&t) {
                    Ok(()) => {
                        stats.transitions += 1;
                        if !self.shared.freeze_normalization.load(Ordering::Relaxed) {
                            self.observe(&t);
                        }
                        if self.shared.learning.load(Ordering::Relaxed) {
                            let per = self.shared.updates_per_step.load(Ordering::Relaxed);
                            let want = owed.updates + per;
                            stats.skipped_updates += want.saturating_sub(MAX_BACKLOG);
                            owed.updates = want.min(MAX_BACKLOG);
                            // A fresh budget per transition, never banked across them.
                            owed.extra = (MAX_UPDATES_PER_STEP as u64).saturating_sub(per);
                        }
                    }
                    Err(e) => {
                        tracing::warn!("transition not stored: {}", egtqc_ros::with_causes(&e))
                    }
                },
                Event::Gap => {
                    stats.gaps += 1;
                    self.memory.abandon_episode();
                }
                Event::Start => {}
            },
            Command::Save { dir, reply } => {
                let result = self
                    .save(&dir)
                    .map(|()| dir)
                    .map_err(|e| egtqc_ros::with_causes(&e));
                let _ = reply.send(result);
            }
        }
    }

    /// A resumable checkpoint of the current learner and experience, with the task
    /// interface, so the online checkpoint is served the way the trained one was. The input
    /// statistics go with the learner; `self.config` is the served checkpoint's, whose
    /// `[train.normalize]` is there exactly when the learner has statistics (the loader
    /// builds them from it), as `checkpoint::save` requires.
    fn save(&self, dir: &Path) -> Result<(), CheckpointError> {
        let save = Save {
            hook: self.opts.save_hook.as_deref(),
            ..Save::new(dir, &self.config, &self.task, &self.learner).with_memory(&self.memory)
        };
        checkpoint::save(save)
    }

    fn can_update(&self) -> bool {
        self.shared.learning.load(Ordering::Relaxed)
            && self.memory.ready()
            && self.memory.len() >= self.config.learner.batch_size
    }

    /// Adds a stored transition's first observation to the input statistics, if the learner
    /// has any: the input its action was chosen on (observation, desired goal) and, for goal
    /// tasks, the goal achieved then. Sizes were checked when the transition was built and
    /// stored; one that still does not fit the statistics is skipped with a warning rather
    /// than let the learner thread panic.
    fn observe(&mut self, t: &Transition) {
        let Some(n) = self.learner.normalizer_mut() else {
            return;
        };
        let (desired, achieved) = match &t.goals {
            Some([achieved, desired, _]) => (&desired[..], Some(&achieved[..])),
            None => (&[][..], None),
        };
        self.seen.clear();
        self.seen.extend_from_slice(&t.obs);
        self.seen.extend_from_slice(desired);
        let fits =
            self.seen.len() == n.input_dim() && achieved.map_or(0, <[f32]>::len) == n.goal_dim();
        if fits {
            n.observe(&self.seen, achieved);
        } else {
            tracing::warn!(
                "a transition of {} + {} values does not fit input statistics of {}; not counted",
                t.obs.len(),
                desired.len(),
                n.input_dim()
            );
        }
    }

    fn store(&mut self, t: &Transition) -> Result<(), egtqc_core::memory::MemoryError> {
        let goals = t
            .goals
            .as_ref()
            .map(|[achieved, desired, next_achieved]| StepGoals {
                achieved,
                desired,
                next_achieved,
            });
        self.memory.push(
            &t.obs,
            &t.action,
            t.reward,
            &t.next_obs,
            t.terminated,
            t.truncated,
            goals,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use egtqc_core::env::{GoalRewardKind, GoalRule};
    use egtqc_core::normalize::{NormalizeConfig, ObsNormalizer, INITIAL_COUNT};
    use egtqc_core::run_config::PENDULUM_TOML;
    use std::time::Instant;

    /// The options most tests run the learner thread with: publish every 2 updates, one
    /// thread, learning, no mix, no hooks; each test states what it changes.
    fn test_options() -> OnlineOptions {
        OnlineOptions {
            sync_interval: 2,
            threads: 1,
            channel: 64,
            seed: 0,
            initial_version: 1,
            learning: true,
            updates_per_step: 1,
            adaptive: false,
            recent_mix: None,
            freeze_normalization: false,
            save_hook: None,
        }
    }

    /// A goal task without a simulator: 2 observations, 2-value goals, 1 action.
    fn goal_task() -> TaskInterface {
        TaskInterface {
            name: "test:goal".into(),
            obs_dim: 2,
            action_low: vec![-1.0],
            action_high: vec![1.0],
            max_episode_steps: 5,
            control_timestep: 0.04,
            goal: Some(GoalRule {
                goal_dim: 2,
                distance_threshold: 0.05,
                reward: GoalRewardKind::Sparse,
            }),
        }
    }

    fn transition(t: usize) -> Transition {
        let x = t as f32 * 0.1;
        Transition {
            obs: vec![x, -x],
            action: vec![0.5],
            reward: -1.0,
            next_obs: vec![x + 0.1, -x],
            terminated: false,
            truncated: t == 4,
            goals: Some([vec![x, 0.0], vec![1.0, 1.0], vec![x + 0.1, 0.0]]),
        }
    }

    #[test]
    fn hindsight_updates_use_the_interface_goal_rule_and_saves_record_it() {
        let mut config = RunConfig::parse(PENDULUM_TOML, "pendulum.toml").unwrap();
        config.learner.actor_hidden = vec![8];
        config.learner.critic_hidden = vec![8];
        config.learner.batch_size = 8;
        let task = goal_task();
        let mut rng = Rng::seed_from_u64(2);
        let learner = Learner::new(config.learner.clone(), 4, 1, &mut rng).unwrap();
        let memory = Memory::new(256, 2, 1, Some(2), Default::default());
        let opts = OnlineOptions { ..test_options() };
        let online = OnlineLearner::spawn(learner, memory, config, task.clone(), opts).unwrap();
        for _ in 0..4 {
            for t in 0..5 {
                assert!(online.offer(Event::Transition(transition(t))));
            }
        }
        let deadline = Instant::now() + Duration::from_secs(30);
        while online.shared().stats().updates < 4 && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(10));
        }
        let stats = online.shared().stats();
        assert!(
            stats.updates >= 4,
            "HER sampling needs the goal rule: {stats:?}"
        );
        assert_eq!(stats.transitions, 20);
        let snapshot = online.take_snapshot().expect("new weights every 2 updates");
        assert!(snapshot.version > 1);

        let dir = tempfile::tempdir().unwrap();
        let saved = online
            .request_save(&dir.path().join("online"))
            .recv_timeout(Duration::from_secs(30))
            .unwrap()
            .unwrap();
        online.stop();
        let meta = checkpoint::load_meta(&saved).unwrap();
        assert_eq!(meta.task_interface(), Some(&task));
    }

    /// A goal-task learner thread with fresh input statistics (`[train.normalize]`), updating
    /// every transition and publishing every 2 updates; `frozen` is `freeze_normalization` at
    /// start.
    fn normalizing_learner(frozen: bool) -> OnlineLearner {
        let mut config = RunConfig::parse(PENDULUM_TOML, "pendulum.toml").unwrap();
        config.learner.actor_hidden = vec![8];
        config.learner.critic_hidden = vec![8];
        config.learner.batch_size = 8;
        let normalize = NormalizeConfig::default();
        config.train.normalize = Some(normalize);
        let mut rng = Rng::seed_from_u64(2);
        let mut learner = Learner::new(config.learner.clone(), 4, 1, &mut rng).unwrap();
        learner
            .set_normalizer(Some(ObsNormalizer::new(normalize, 2, Some(2))))
            .unwrap();
        let memory = Memory::new(256, 2, 1, Some(2), Default::default());
        let opts = OnlineOptions {
            freeze_normalization: frozen,
            ..test_options()
        };
        OnlineLearner::spawn(learner, memory, config, goal_task(), opts).unwrap()
    }

    /// The input statistics of a checkpoint the learner saves now: the save is queued behind
    /// every transition offered before, so they count all of those.
    fn saved_statistics(online: &OnlineLearner, dir: &Path) -> ObsNormalizer {
        let saved = online
            .request_save(dir)
            .recv_timeout(Duration::from_secs(30))
            .unwrap()
            .unwrap();
        let ckpt = checkpoint::load(&saved).unwrap();
        ckpt.learner
            .normalizer()
            .cloned()
            .expect("saved with the learner")
    }

    /// Statistics fed what the node stores for `transition(t)`, t in `range`: the observation
    /// the action was chosen on with its desired goal, and the goal achieved then.
    fn expected_statistics(mut n: ObsNormalizer, range: std::ops::Range<usize>) -> ObsNormalizer {
        for t in range {
            let t = transition(t);
            let [achieved, desired, _] = t.goals.unwrap();
            let input: Vec<f32> = t.obs.iter().chain(&desired).copied().collect();
            n.observe(&input, Some(&achieved));
        }
        n
    }

    /// Stored transitions update the statistics exactly as the trainer's per-step update
    /// would; `freeze_normalization` (at start and switched at run time) holds them still
    /// while the learner keeps updating on normalized minibatches, and the snapshots it
    /// publishes carry the statistics of their moment.
    #[test]
    fn stored_transitions_update_the_statistics_unless_frozen() {
        let dir = tempfile::tempdir().unwrap();
        let online = normalizing_learner(true);
        let fresh = ObsNormalizer::new(NormalizeConfig::default(), 2, Some(2));
        for t in 0..10 {
            assert!(online.offer(Event::Transition(transition(t % 5))));
        }
        let s = wait_for(&online, |s| s.updates == 10);
        assert_eq!(s.updates, 10, "learning goes on while frozen: {s:?}");
        let frozen = saved_statistics(&online, &dir.path().join("frozen"));
        assert_eq!(frozen, fresh, "frozen from the start");

        let shared = online.shared();
        shared.freeze_normalization.store(false, Ordering::Relaxed);
        for t in 0..6 {
            assert!(online.offer(Event::Transition(transition(t))));
        }
        let learned = saved_statistics(&online, &dir.path().join("learned"));
        assert_eq!(learned, expected_statistics(fresh, 0..6));
        assert_eq!(learned.obs().count, 6.0 + INITIAL_COUNT);
        let goal_rows = learned.goal().unwrap().count;
        assert_eq!(goal_rows, 12.0 + INITIAL_COUNT, "achieved and desired");
        // Update 16 needs all 16 transitions stored, and it publishes (every 2 updates).
        let s = wait_for(&online, |s| s.updates == 16);
        assert!(s.critic_loss.is_finite(), "{s:?}");
        let published = online.take_snapshot().expect("published at update 16");
        assert_eq!(published.normalizer.as_ref(), Some(&learned));

        shared.freeze_normalization.store(true, Ordering::Relaxed);
        for t in 0..5 {
            assert!(online.offer(Event::Transition(transition(t))));
        }
        let again = saved_statistics(&online, &dir.path().join("frozen-again"));
        assert_eq!(again, learned, "frozen at run time");
        let s = wait_for(&online, |s| s.transitions == 21);
        assert_eq!(s.transitions, 21);
        online.stop();
    }

    /// A rollback takes the snapshot's statistics back with its weights: what the learner
    /// saves afterwards has them, not the ones it had moved on to, and the transitions
    /// stored next update them from there.
    #[test]
    fn a_rollback_takes_the_snapshots_statistics_back() {
        let dir = tempfile::tempdir().unwrap();
        let online = normalizing_learner(false);
        for t in 0..10 {
            assert!(online.offer(Event::Transition(transition(t % 5))));
        }
        // Update 10 (published) needs all ten transitions stored.
        wait_for(&online, |s| s.updates == 10);
        let best = online.take_snapshot().expect("published at update 10");
        let kept = best.normalizer.clone().expect("published with statistics");
        let fresh = ObsNormalizer::new(NormalizeConfig::default(), 2, Some(2));
        let mut ten = expected_statistics(fresh, 0..5);
        ten = expected_statistics(ten, 0..5);
        assert_eq!(kept, ten);
        online.shared().learning.store(false, Ordering::Relaxed);
        for t in 0..5 {
            assert!(online.offer(Event::Transition(transition(t))));
        }
        let moved = saved_statistics(&online, &dir.path().join("moved"));
        assert_ne!(moved, kept, "the statistics moved on");
        online.rollback(Arc::new(best), 1);
        wait_for(&online, |s| s.rollbacks == 1);
        let back = saved_statistics(&online, &dir.path().join("rolled-back"));
        assert_eq!(back, kept, "the snapshot's statistics are back");
        assert!(online.offer(Event::Transition(transition(0))));
        let next = saved_statistics(&online, &dir.path().join("next"));
        assert_eq!(next, expected_statistics(kept, 0..1));
        online.stop();
    }

    /// The update the learner thread runs is the trainer's: a minibatch sampled from raw
    /// replay, normalized with the current statistics, then the update, with the thread's
    /// seeded draws; repeated here by hand, its weights come out bit for bit. Without
    /// statistics the same holds on raw minibatches, and the two differ.
    #[test]
    fn updates_learn_on_normalized_minibatches() {
        let mut actors = Vec::new();
        for normalize in [None, Some(NormalizeConfig::default())] {
            let mut config = RunConfig::parse(PENDULUM_TOML, "pendulum.toml").unwrap();
            config.learner.actor_hidden = vec![8];
            config.learner.critic_hidden = vec![8];
            config.learner.batch_size = 8;
            config.train.normalize = normalize;
            let fresh = || {
                let mut rng = Rng::seed_from_u64(5);
                let mut l = Learner::new(config.learner.clone(), 2, 1, &mut rng).unwrap();
                l.set_normalizer(normalize.map(|n| ObsNormalizer::new(n, 2, None)))
                    .unwrap();
                l.with_threads(1)
            };
            let memory = || Memory::new(1024, 2, 1, None, Default::default());
            let opts = OnlineOptions {
                sync_interval: 1000,
                seed: 9,
                learning: false,
                ..test_options()
            };
            let online =
                OnlineLearner::spawn(fresh(), memory(), config.clone(), plain_task(), opts)
                    .unwrap();
            // Ten stored while paused, then one owed update on all eleven.
            offer(&online, 0..10);
            wait_for(&online, |s| s.transitions == 10);
            online.shared().learning.store(true, Ordering::Relaxed);
            offer(&online, 10..11);
            assert_eq!(wait_for(&online, |s| s.updates == 1).updates, 1);
            let dir = tempfile::tempdir().unwrap();
            let saved = online
                .request_save(&dir.path().join("online"))
                .recv_timeout(Duration::from_secs(30))
                .unwrap()
                .unwrap();
            online.stop();
            let online_learner = checkpoint::load(&saved).unwrap().learner;

            let (mut learner, mut replay) = (fresh(), memory());
            for t in (0..11).map(plain_transition) {
                if let Some(n) = learner.normalizer_mut() {
                    n.observe(&t.obs, None);
                }
                let (o, a, r, n) = (&t.obs, &t.action, t.reward, &t.next_obs);
                replay
                    .push(o, a, r, n, t.terminated, t.truncated, None)
                    .unwrap();
            }
            let mut rng = Rng::seed_from_u64(9);
            let mut batch = Batch::zeros(8, 2, 1);
            replay
                .sample_mixed_into(&mut batch, None, None, &mut rng)
                .unwrap();
            learner.normalize_batch(&mut batch);
            learner.update(&batch, &mut rng);
            assert_eq!(online_learner.normalizer(), learner.normalizer());
            let bits = |l: &Learner| -> Vec<u32> {
                let critic = l.critic().params().iter();
                let actor = l.actor().net().params().iter();
                actor.chain(critic).map(|x| x.to_bits()).collect()
            };
            assert_eq!(bits(&online_learner), bits(&learner), "{normalize:?}");
            actors.push(bits(&learner));
        }
        assert_ne!(
            actors[0], actors[1],
            "normalized minibatches teach otherwise"
        );
    }

    /// A plain task without a simulator: 2 observations, 1 action.
    fn plain_task() -> TaskInterface {
        TaskInterface {
            goal: None,
            ..goal_task()
        }
    }

    fn plain_transition(t: usize) -> Transition {
        Transition {
            goals: None,
            truncated: false,
            ..transition(t % 4)
        }
    }

    /// A learner thread on tiny networks for the plain task.
    fn plain_learner(sync_interval: u64, adaptive: bool) -> OnlineLearner {
        let mut config = RunConfig::parse(PENDULUM_TOML, "pendulum.toml").unwrap();
        config.learner.actor_hidden = vec![8];
        config.learner.critic_hidden = vec![8];
        config.learner.batch_size = 8;
        let mut rng = Rng::seed_from_u64(5);
        let learner = Learner::new(config.learner.clone(), 2, 1, &mut rng).unwrap();
        let memory = Memory::new(1024, 2, 1, None, Default::default());
        let opts = OnlineOptions {
            sync_interval,
            seed: 1,
            adaptive,
            ..test_options()
        };
        OnlineLearner::spawn(learner, memory, config, plain_task(), opts).unwrap()
    }

    /// Waits (at most 30 s) until `done` holds for the stats, and returns them.
    fn wait_for(online: &OnlineLearner, done: impl Fn(&LearnerStats) -> bool) -> LearnerStats {
        let deadline = Instant::now() + Duration::from_secs(30);
        loop {
            let stats = online.shared().stats();
            if done(&stats) || Instant::now() > deadline {
                return stats;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// The stats once updates stopped changing for 100 ms (at most 30 s).
    fn settled(online: &OnlineLearner) -> LearnerStats {
        let deadline = Instant::now() + Duration::from_secs(30);
        let mut last = online.shared().stats();
        loop {
            std::thread::sleep(Duration::from_millis(100));
            let now = online.shared().stats();
            if now.updates == last.updates || Instant::now() > deadline {
                return now;
            }
            last = now;
        }
    }

    fn offer(online: &OnlineLearner, range: std::ops::Range<usize>) {
        for t in range {
            assert!(online.offer(Event::Transition(plain_transition(t))));
        }
    }

    /// The mix set through `Shared` is the one the next updates sample with; `None` (and a
    /// zero fraction) is uniform sampling, and the learner keeps updating with a mix set.
    #[test]
    fn the_minibatch_mix_is_shared_with_the_learner_thread() {
        let online = plain_learner(1, false);
        let shared = Arc::clone(online.shared());
        assert_eq!(shared.recent_mix(), None);
        let mix = RecentMix {
            fraction: 0.25,
            window: 3,
        };
        shared.set_recent_mix(Some(mix));
        assert_eq!(shared.recent_mix(), Some(mix));
        assert!(online.offer(Event::Start));
        for t in 0..40 {
            assert!(online.offer(Event::Transition(plain_transition(t))));
        }
        let stats = wait_for(&online, |s| s.updates >= 30);
        assert!(stats.critic_loss.is_finite());
        shared.set_recent_mix(None);
        assert_eq!(shared.recent_mix(), None);
        online.stop();
    }

    #[test]
    fn pausing_keeps_storing_and_resuming_updates_again() {
        let online = plain_learner(1000, false);
        offer(&online, 0..10);
        // One update per transition, owed while the buffer fills up to a batch.
        let s = wait_for(&online, |s| s.updates == 10);
        assert_eq!((s.updates, s.buffer_size), (10, 10), "{s:?}");
        online.shared().learning.store(false, Ordering::Relaxed);
        offer(&online, 10..20);
        let s = wait_for(&online, |s| s.transitions == 20);
        std::thread::sleep(Duration::from_millis(100));
        let s2 = online.shared().stats();
        assert_eq!((s.buffer_size, s2.updates), (20, 10), "paused: {s2:?}");
        online.shared().learning.store(true, Ordering::Relaxed);
        offer(&online, 20..25);
        let s = wait_for(&online, |s| s.updates == 15);
        assert_eq!((s.updates, s.buffer_size, s.update_backlog), (15, 25, 0));
        assert_eq!(s.skipped_updates, 0);
        online.stop();
    }

    #[test]
    fn adaptive_updates_fill_idle_time_up_to_the_cap_per_transition() {
        let online = plain_learner(1000, true);
        let max = MAX_UPDATES_PER_STEP as u64;
        offer(&online, 0..8);
        // The 8th transition makes a batch: 8 owed, then 63 extra before the next one.
        let s = wait_for(&online, |s| s.updates == 8 + (max - 1));
        assert_eq!(s.updates, 8 + max - 1, "{s:?}");
        for t in 8..28 {
            offer(&online, t..t + 1);
            std::thread::sleep(Duration::from_millis(60));
        }
        let s = settled(&online);
        // Never more than the cap per transition (1351 when the idle time suffices for all).
        assert!(s.updates <= 8 + max - 1 + 20 * max, "{s:?}");
        assert!(
            s.updates >= 8 + 20 * max / 2,
            "idle time went unused: {s:?}"
        );
        assert!(s.extra_updates >= s.updates - 28, "{s:?}");
        assert!(
            s.updates_per_step_effective > 1.0,
            "status reports the effective ratio: {s:?}"
        );
        // Off: exactly updates_per_step again.
        online.shared().adaptive.store(false, Ordering::Relaxed);
        std::thread::sleep(Duration::from_millis(20));
        let before = online.shared().stats().updates;
        for t in 28..33 {
            offer(&online, t..t + 1);
            std::thread::sleep(Duration::from_millis(20));
        }
        let s = settled(&online);
        assert_eq!((s.transitions, s.updates), (33, before + 5), "{s:?}");
        online.stop();
    }

    #[test]
    fn after_a_rollback_the_learner_continues_from_the_snapshot() {
        let online = plain_learner(2, false);
        offer(&online, 0..12);
        wait_for(&online, |s| s.updates == 12);
        let best = online.take_snapshot().expect("published every 2 updates");
        assert_eq!((best.version, best.epoch), (7, 0));
        offer(&online, 12..20);
        let s = wait_for(&online, |s| s.updates == 20);
        assert_eq!(s.policy_version, 11);
        online.shared().learning.store(false, Ordering::Relaxed);
        online.rollback(Arc::new(best.clone()), 1);
        let s = wait_for(&online, |s| s.rollbacks == 1);
        assert_eq!(
            (s.rollbacks, s.updates, s.buffer_size),
            (1, 20, 20),
            "the count and the buffer go on"
        );
        assert!(
            online.take_snapshot().is_none(),
            "older weights are dropped"
        );

        let dir = tempfile::tempdir().unwrap();
        let saved = online
            .request_save(&dir.path().join("rolled-back"))
            .recv_timeout(Duration::from_secs(30))
            .unwrap()
            .unwrap();
        let restored = checkpoint::load(&saved).unwrap().learner;
        assert_eq!(restored.actor().net().params(), best.actor.net().params());
        assert_eq!(restored.critic().params(), best.critic.params());
        assert_eq!(
            restored.critic_target().params(),
            best.critic_target.params()
        );
        assert_eq!(restored.temperature().log_alpha, best.log_alpha);
        assert_eq!(restored.discount().gamma(), best.gamma);
        assert_eq!(restored.updates(), 20);

        // Learning on again: new versions, in the new epoch.
        online.shared().learning.store(true, Ordering::Relaxed);
        offer(&online, 20..22);
        wait_for(&online, |s| s.updates == 22);
        let next = online.take_snapshot().expect("a new version");
        assert_eq!((next.version, next.epoch), (12, 1));
        online.stop();
    }
}
