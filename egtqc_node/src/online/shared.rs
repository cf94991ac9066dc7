//! What the node's handle and the learner thread share: the options the thread starts with
//! and the board it publishes on. Kept apart from both so that neither side imports the
//! other's module for them (the handle starts the worker; the worker only sees these).

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use egtqc_core::checkpoint::SaveHook;
use egtqc_core::replay::RecentMix;

use super::autosave::{AutosavePlan, Lineage};
use super::control::Slots;
use super::stats::LearnerStats;
use super::wal::Replay;
use crate::policy::Snapshot;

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
    /// What the write-ahead log holds past the checkpoint, stored before anything else
    /// (empty: nothing to replay).
    pub replay: Replay,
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
    pub(super) dropped: AtomicU64,
    /// Events handed over that the write-ahead log could not take (the sending side logs).
    pub(super) wal_failures: AtomicU64,
    /// Set when the node shuts down: queued work is abandoned.
    pub(super) stopping: AtomicBool,
}

impl Board {
    pub(super) fn new(capacity: usize, initial_version: u64) -> Self {
        Self {
            stats: Mutex::new(LearnerStats {
                policy_version: initial_version,
                ..LearnerStats::default()
            }),
            snapshot: Mutex::new(None),
            slots: Slots::new(capacity),
            dropped: AtomicU64::new(0),
            wal_failures: AtomicU64::new(0),
            stopping: AtomicBool::new(false),
        }
    }

    /// `stats` with the dropped events and the log's failures, which only the sending side
    /// sees.
    pub(super) fn with_dropped(&self, mut stats: LearnerStats) -> LearnerStats {
        stats.dropped_transitions = self.dropped.load(Ordering::Relaxed);
        stats.autosave.wal_failures = self.wal_failures.load(Ordering::Relaxed);
        stats
    }

    /// Whether the node is shutting down.
    pub(super) fn stopping(&self) -> bool {
        self.stopping.load(Ordering::Relaxed)
    }
}
