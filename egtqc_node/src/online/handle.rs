//! The node's side of the learner thread: [`OnlineLearner`] starts it, hands it events and
//! orders without waiting, and reads what it publishes ([`LearnerStats`], snapshots) from a
//! board the learner only ever holds locked long enough to copy into.

use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::sync::mpsc::{self, Receiver, Sender};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use egtqc_core::env::TaskInterface;
use egtqc_core::memory::Memory;
use egtqc_core::run_config::RunConfig;
use egtqc_core::Learner;

use super::control::{Control, Message, SaveReply};
use super::shared::{Board, OnlineOptions};
use super::stats::LearnerStats;
use super::wal::{self, WalWriter};
use super::worker::Worker;
use crate::policy::Snapshot;
use crate::transitions::Event;

/// Handle of the running learner thread.
pub struct OnlineLearner {
    tx: Option<Sender<Message>>,
    board: Arc<Board>,
    handle: Option<JoinHandle<()>>,
    /// The write-ahead log every event handed over goes to ([`wal`]), if there is one.
    log: Option<Mutex<Log>>,
}

/// The write-ahead log as the sending side keeps it: the writer and the normalization
/// switch in force, which each record carries.
struct Log {
    writer: WalWriter,
    frozen: bool,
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
            log: None,
        })
    }

    /// Logs every event handed over from now on to `writer` ([`wal`]); `frozen` is
    /// `freeze_normalization` at start (later changes come through [`Self::control`]).
    pub fn with_log(mut self, writer: WalWriter, frozen: bool) -> Self {
        self.log = Some(Mutex::new(Log { writer, frozen }));
        self
    }

    /// Hands over a stream event; never blocks. Returns false when it was dropped (the
    /// queue was full, or the learner stopped), which `dropped_transitions` counts.
    pub fn offer(&self, event: Event) -> bool {
        // Held across the send, so records are numbered in the order the learner takes them.
        let mut log = self.log.as_ref().and_then(|l| l.lock().ok());
        let record = log
            .as_ref()
            .and_then(|l| wal::experience(&event, !l.frozen));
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
        if let (true, Some(log), Some(record)) = (sent, log.as_mut(), record) {
            if let Err(e) = log.writer.append(record) {
                let failures = self.board.wal_failures.fetch_add(1, Ordering::Relaxed) + 1;
                if failures.is_power_of_two() {
                    tracing::error!(
                        "write-ahead log: {failures} events not logged (learning goes on, a \
                         kill now loses them): {}",
                        egtqc_ros::with_causes(&e)
                    );
                }
            }
        }
        sent
    }

    /// Hands over an order; never blocks, never drops it while the learner runs (see
    /// [`Control`]). Returns false, and logs why, when the learner has stopped; a reply
    /// channel in the order is then closed unanswered.
    pub fn control(&self, control: Control) -> bool {
        if let (Control::FreezeNormalization(frozen), Some(Ok(mut log))) =
            (&control, self.log.as_ref().map(Mutex::lock))
        {
            log.frozen = *frozen;
        }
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

    /// Saves a resumable checkpoint in `dir` and waits up to `limit` for it, logging the
    /// outcome as `what` (the exit save of a node or of the fleet learner); the folder
    /// written, or `None` when it failed or took too long.
    pub fn save_and_wait(&self, dir: &Path, limit: Duration, what: &str) -> Option<PathBuf> {
        match self.request_save(dir).recv_timeout(limit) {
            Ok(Ok(dir)) => {
                tracing::info!("saved {what} to {}", dir.display());
                Some(dir)
            }
            Ok(Err(e)) => {
                tracing::error!("could not save {what}: {e}");
                None
            }
            Err(_) => {
                tracing::error!("the learner did not save {what} in time");
                None
            }
        }
    }

    /// The stats once the learner is at rest (everything handed over stored, the updates it
    /// owes run), waiting up to `limit`; the current ones after that.
    pub fn settled_stats(&self, limit: Duration) -> LearnerStats {
        self.settle()
            .recv_timeout(limit)
            .unwrap_or_else(|_| self.stats())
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
        let log = self.log.take().map(Mutex::into_inner);
        if let Some(Ok(log)) = log {
            if let Err(e) = log.writer.finish() {
                tracing::warn!(
                    "write-ahead log not finished cleanly (it reads to its last record): {}",
                    egtqc_ros::with_causes(&e)
                );
            }
        }
    }
}

impl Drop for OnlineLearner {
    fn drop(&mut self) {
        self.shutdown();
    }
}
