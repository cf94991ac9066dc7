//! The learner thread: stores transitions, runs EG-TQC updates at a configurable
//! update-to-data ratio, and hands the serving side new actor/critic snapshots.
//!
//! The serving loop never waits on it: transitions go through a bounded channel with
//! `try_send` (a full channel drops the transition and counts it), and snapshots are picked
//! up with `try_lock`. When updates fall behind the data, the backlog is capped rather than
//! allowed to grow without bound.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use egtqc_core::checkpoint::{self, CheckpointError};
use egtqc_core::env::{GoalReward, TaskInterface};
use egtqc_core::memory::{Memory, StepGoals};
use egtqc_core::rng::Rng;
use egtqc_core::run_config::RunConfig;
use egtqc_core::{Batch, Learner};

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
}

/// State shared between the learner thread and the node.
#[derive(Debug)]
pub struct Shared {
    /// Whether updates run (transitions are stored either way).
    pub learning: AtomicBool,
    /// Updates per stored transition.
    pub updates_per_step: AtomicU64,
    stats: Mutex<LearnerStats>,
    snapshot: Mutex<Option<Snapshot>>,
    dropped: AtomicU64,
    /// Set when the node shuts down: queued work is abandoned.
    stopping: AtomicBool,
}

impl Shared {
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
            stats: Mutex::new(LearnerStats::default()),
            snapshot: Mutex::new(None),
            dropped: AtomicU64::new(0),
            stopping: AtomicBool::new(false),
        });
        let (tx, rx) = mpsc::sync_channel(opts.channel.max(1));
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
                    rng: Rng::seed_from_u64(opts.seed),
                    opts,
                };
                match rayon::ThreadPoolBuilder::new().num_threads(threads).build() {
                    Ok(pool) => pool.install(|| worker.run(rx)),
                    Err(e) => tracing::error!("learner thread pool: {e}; learning disabled"),
                }
            })?;
        let learner = Self {
            tx: Some(tx),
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

struct Worker {
    learner: Learner,
    memory: Memory,
    config: RunConfig,
    task: TaskInterface,
    shared: Arc<Shared>,
    version: u64,
    rng: Rng,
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
        let mut owed: u64 = 0;
        let mut stats = LearnerStats {
            policy_version: self.version,
            gamma_h: self.learner.discount().gamma(),
            gamma_velocity: self.learner.discount().velocity(),
            alpha: f64::from(self.learner.temperature().alpha()),
            ..LearnerStats::default()
        };
        let mut since_sync = 0u64;
        loop {
            if self.shared.stopping.load(Ordering::Relaxed) {
                break;
            }
            // Store everything that has arrived before the next update: storing is cheap,
            // and a transition left in the channel may be dropped when it fills up.
            let idle = owed == 0 || !self.can_update();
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
                owed = 0;
            }
            if owed > 0 && self.can_update() {
                match self.update(&mut batch, &mut stats, &mut since_sync) {
                    Ok(()) => owed -= 1,
                    Err(e) => {
                        tracing::warn!("cannot sample a batch: {e}");
                        owed = 0;
                    }
                }
            }
            stats.updates = self.learner.updates();
            stats.buffer_size = self.memory.len() as u64;
            stats.policy_version = self.version;
            if let Ok(mut s) = self.shared.stats.lock() {
                *s = stats.clone();
            }
        }
    }

    /// One update on a fresh minibatch (relabelled with the goal rule on goal tasks); every
    /// `sync_interval` updates the new weights are published.
    fn update(
        &mut self,
        batch: &mut Batch,
        stats: &mut LearnerStats,
        since_sync: &mut u64,
    ) -> Result<(), egtqc_core::memory::MemoryError> {
        let goal = self.task.goal.as_ref().map(|g| g as &dyn GoalReward);
        self.memory.sample_into(batch, goal, &mut self.rng)?;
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
                *slot = Some(Snapshot::of(&self.learner, self.version));
            }
        }
        Ok(())
    }

    fn handle(&mut self, command: Command, owed: &mut u64, stats: &mut LearnerStats) {
        match command {
            Command::Event(event) => match *event {
                Event::Transition(t) => match self.store(&t) {
                    Ok(()) => {
                        stats.transitions += 1;
                        if self.shared.learning.load(Ordering::Relaxed) {
                            let per = self.shared.updates_per_step.load(Ordering::Relaxed);
                            let want = *owed + per;
                            stats.skipped_updates += want.saturating_sub(MAX_BACKLOG);
                            *owed = want.min(MAX_BACKLOG);
                        }
                    }
                    Err(e) => tracing::warn!("transition not stored: {e}"),
                },
                Event::Gap => {
                    stats.gaps += 1;
                    self.memory.abandon_episode();
                }
                Event::Start => {}
            },
            Command::Save { dir, reply } => {
                let result = self.save(&dir).map(|()| dir).map_err(|e| e.to_string());
                let _ = reply.send(result);
            }
        }
    }

    /// A resumable checkpoint of the current learner and experience, with the task
    /// interface, so the online checkpoint is served the way the trained one was.
    fn save(&self, dir: &Path) -> Result<(), CheckpointError> {
        checkpoint::save(
            dir,
            &self.config,
            &self.task,
            &self.learner,
            Some(&self.memory),
            None,
        )
    }

    fn can_update(&self) -> bool {
        self.shared.learning.load(Ordering::Relaxed)
            && self.memory.ready()
            && self.memory.len() >= self.config.learner.batch_size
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
    use egtqc_core::run_config::PENDULUM_TOML;
    use std::time::Instant;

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
        let opts = OnlineOptions {
            sync_interval: 2,
            threads: 1,
            channel: 64,
            seed: 0,
            initial_version: 1,
            learning: true,
            updates_per_step: 1,
        };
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
}
