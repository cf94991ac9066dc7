//! The node's side of the learner thread: [`OnlineLearner`] starts it, hands it events and
//! orders without waiting, and reads what it publishes ([`LearnerStats`], snapshots) from a
//! board the learner only ever holds locked long enough to copy into.

use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, Sender};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use egtqc_core::checkpoint::SaveHook;
use egtqc_core::env::TaskInterface;
use egtqc_core::memory::Memory;
use egtqc_core::replay::RecentMix;
use egtqc_core::run_config::RunConfig;
use egtqc_core::Learner;
use egtqc_summary::AutosaveTotals;

use super::autosave::{AutosavePlan, Lineage};
use super::control::{Control, Message, SaveReply, Slots};
use super::worker::Worker;
use crate::policy::Snapshot;
use crate::transitions::Event;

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
    /// Updates run per stored transition over the last [`RATE_WINDOW`](super::RATE_WINDOW)
    /// with transitions.
    pub updates_per_step_effective: f64,
    /// Updates `adaptive_updates` ran beyond `updates_per_step`.
    pub extra_updates: u64,
    /// Rollbacks the learner applied.
    pub rollbacks: u64,
    /// What the autosaves did.
    pub autosave: AutosaveTotals,
}

/// How the learner thread runs.
#[derive(Clone, Debug)]
pub struct OnlineOptions {
    /// Publish a snapshot every this many updates.
    pub sync_interval: u64,
    /// Threads for the matrix products.
    pub threads: usize,
    /// How many events may wait for the learner; more are dropped.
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
    /// When the learner checkpoints itself ([`AutosavePlan::off`]: never).
    pub autosave: AutosavePlan,
    /// The online session it continues, which its saves record.
    pub lineage: Lineage,
}

/// What the learner thread publishes and the node reads, and the two things both sides
/// count: the event queue's slots and the events dropped. The learner locks `stats` only to
/// copy its numbers in and `snapshot` only to put one in, so a reader never waits on an
/// update.
#[derive(Debug)]
pub(super) struct Board {
    pub(super) stats: Mutex<LearnerStats>,
    pub(super) snapshot: Mutex<Option<Snapshot>>,
    pub(super) slots: Slots,
    dropped: AtomicU64,
    /// Set when the node shuts down: queued work is abandoned.
    stopping: AtomicBool,
}

impl Board {
    fn new(capacity: usize, initial_version: u64) -> Self {
        Self {
            stats: Mutex::new(LearnerStats {
                policy_version: initial_version,
                ..LearnerStats::default()
            }),
            snapshot: Mutex::new(None),
            slots: Slots::new(capacity),
            dropped: AtomicU64::new(0),
            stopping: AtomicBool::new(false),
        }
    }

    /// `stats` with the dropped events, which only the sending side sees.
    pub(super) fn with_dropped(&self, mut stats: LearnerStats) -> LearnerStats {
        stats.dropped_transitions = self.dropped.load(Ordering::Relaxed);
        stats
    }

    /// Whether the node is shutting down.
    pub(super) fn stopping(&self) -> bool {
        self.stopping.load(Ordering::Relaxed)
    }
}

/// Handle of the running learner thread.
pub struct OnlineLearner {
    tx: Option<Sender<Message>>,
    board: Arc<Board>,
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
        let board = Arc::new(Board::new(opts.channel, opts.initial_version));
        let (tx, rx) = mpsc::channel();
        let thread_board = Arc::clone(&board);
        let handle = std::thread::Builder::new()
            .name("learner".into())
            .spawn(move || {
                let threads = opts.threads.max(1);
                let learner = learner.with_threads(threads);
                let worker = Worker::new(learner, memory, config, task, thread_board, opts);
                match rayon::ThreadPoolBuilder::new().num_threads(threads).build() {
                    Ok(pool) => pool.install(|| worker.run(rx)),
                    Err(e) => tracing::error!("learner thread pool: {e}; learning disabled"),
                }
            })?;
        Ok(Self {
            tx: Some(tx),
            board,
            handle: Some(handle),
        })
    }

    /// Hands over a stream event; never blocks. Returns false when it was dropped (the
    /// queue was full, or the learner stopped), which `dropped_transitions` counts.
    pub fn offer(&self, event: Event) -> bool {
        let sent = match &self.tx {
            Some(tx) if self.board.slots.take() => {
                let sent = tx.send(Message::Event(Box::new(event))).is_ok();
                if !sent {
                    self.board.slots.give_back();
                }
                sent
            }
            _ => false,
        };
        if !sent {
            self.board.dropped.fetch_add(1, Ordering::Relaxed);
        }
        sent
    }

    /// Hands over an order; never blocks, never drops it while the learner runs (see
    /// [`Control`]). Returns false, and logs why, when the learner has stopped; a reply
    /// channel in the order is then closed unanswered.
    pub fn control(&self, control: Control) -> bool {
        let sent = self
            .tx
            .as_ref()
            .is_some_and(|tx| tx.send(Message::Control(control)).is_ok());
        if !sent {
            tracing::error!("the learner stopped: an order to it was not applied");
        }
        sent
    }

    /// Asks for a resumable checkpoint in `dir` ([`Control::Save`]); the answer comes on the
    /// returned channel.
    pub fn request_save(&self, dir: &Path) -> Receiver<SaveReply> {
        let (reply, rx) = mpsc::channel();
        let dir = dir.to_path_buf();
        if !self.control(Control::Save {
            dir,
            reply: reply.clone(),
        }) {
            let _ = reply.send(Err("the learner stopped".into()));
        }
        rx
    }

    /// Asks to be told when the learner is at rest ([`Control::Settle`]); the stats of that
    /// moment come on the returned channel (closed unanswered if the learner stops first).
    pub fn settle(&self) -> Receiver<LearnerStats> {
        let (reply, rx) = mpsc::channel();
        self.control(Control::Settle { reply });
        rx
    }

    /// A copy of the current numbers.
    pub fn stats(&self) -> LearnerStats {
        let stats = self
            .board
            .stats
            .lock()
            .map(|s| s.clone())
            .unwrap_or_default();
        self.board.with_dropped(stats)
    }

    /// The newest snapshot not yet taken, if the lock is free right now.
    pub fn take_snapshot(&self) -> Option<Snapshot> {
        self.board
            .snapshot
            .try_lock()
            .ok()
            .and_then(|mut s| s.take())
    }

    /// Stops the thread; queued events, orders and owed updates are abandoned.
    pub fn stop(mut self) {
        self.shutdown();
    }

    fn shutdown(&mut self) {
        self.board.stopping.store(true, Ordering::Relaxed);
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
