//! What crosses into the learner thread: the node's orders ([`Control`]) and the stream's
//! events, on one channel, so each order lands exactly between the events around it; and
//! the bound on the events waiting there ([`Slots`]), which is what lets the serving side
//! drop an event rather than wait, while an order is never dropped.

use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc::Sender;
use std::sync::Arc;

use egtqc_core::replay::RecentMix;

use super::autosave::AutosavePlan;
use super::budget::Switches;
use super::stats::LearnerStats;
use crate::policy::Snapshot;
use crate::transitions::Event;

/// What a save request is answered with: the checkpoint's folder, or why there is none (the
/// error with its causes, as `~/save_checkpoint` replies it).
pub type SaveReply = Result<PathBuf, String>;

/// An order to the learner thread ([`OnlineLearner::control`](super::OnlineLearner::control)).
/// It is applied after every event sent before it and before every event sent after it,
/// and it is never dropped, however full the event queue is.
///
/// The learner's own periodic job, the autosave, is switched by [`Control::Autosave`] and
/// run from the learner's turn, beside its update (`worker.rs`, `autosave.rs`).
#[derive(Debug)]
pub enum Control {
    /// `learning` (while active), `updates_per_step`, `adaptive_updates`: what the next
    /// transitions owe (see [`super::Budget::set`]).
    Switches(Switches),
    /// `recent_fraction` / `recent_window`: the minibatch mix of the updates from now on
    /// (`None`, or a fraction of 0: uniform over the whole buffer).
    RecentMix(Option<RecentMix>),
    /// `freeze_normalization`: whether the transitions stored from now on leave the input
    /// statistics as they are (inputs are normalized with them either way).
    FreezeNormalization(bool),
    /// Continue from `snapshot` (see the module docs of [`super`]); `epoch` is the number of
    /// rollbacks so far, which the snapshots published afterwards carry.
    RollBack {
        /// The weights to continue from: a snapshot this learner published.
        snapshot: Arc<Snapshot>,
        /// Rollbacks so far, this one included.
        epoch: u64,
    },
    /// `autosave_dir`, `autosave_transitions`, `autosave_seconds`: the autosave plan from now
    /// on (intervals count from the last autosave, or the start).
    Autosave(AutosavePlan),
    /// Write a resumable checkpoint of the learner and its experience into `dir`, with
    /// everything sent before stored; answered on `reply` once written.
    Save {
        /// The checkpoint's folder.
        dir: PathBuf,
        /// Where the answer goes.
        reply: Sender<SaveReply>,
    },
    /// Answered with the stats once everything sent before is processed and the learner has
    /// nothing left to run (no update owed or allowed, or too little experience to sample):
    /// what a caller waits on to see the learner at rest, without guessing how long that
    /// takes.
    Settle {
        /// Where the stats go.
        reply: Sender<LearnerStats>,
    },
}

/// What travels on the channel: an event (bounded by [`Slots`]) or an order (never dropped).
pub(super) enum Message {
    /// A stream event; it holds one of the queue's slots until the learner takes it.
    Event(Box<Event>),
    /// An order.
    Control(Control),
}

/// The number of events waiting in the channel, and its bound: the serving side takes a
/// slot before it sends an event, and drops the event when none is free; the learner gives
/// the slot back when it takes the event. Orders take no slot.
#[derive(Debug)]
pub(super) struct Slots {
    capacity: usize,
    taken: AtomicUsize,
}

impl Slots {
    /// `capacity` slots (at least one), all free.
    pub(super) fn new(capacity: usize) -> Self {
        Self {
            capacity: capacity.max(1),
            taken: AtomicUsize::new(0),
        }
    }

    /// Takes a slot; false when all are taken (the event must be dropped).
    pub(super) fn take(&self) -> bool {
        self.taken
            .fetch_update(Ordering::Relaxed, Ordering::Relaxed, |n| {
                (n < self.capacity).then_some(n + 1)
            })
            .is_ok()
    }

    /// Frees a slot taken with [`Slots::take`].
    pub(super) fn give_back(&self) {
        let _ = self
            .taken
            .fetch_update(Ordering::Relaxed, Ordering::Relaxed, |n| n.checked_sub(1));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slots_bound_the_waiting_events_and_come_back_when_taken() {
        let slots = Slots::new(2);
        assert!(slots.take() && slots.take());
        assert!(!slots.take(), "full: the third event is dropped");
        slots.give_back();
        assert!(slots.take(), "one taken by the learner frees one");
        assert!(!slots.take());
        for _ in 0..3 {
            slots.give_back();
        }
        assert!(
            slots.take() && slots.take() && !slots.take(),
            "never below zero"
        );
        assert!(Slots::new(0).take(), "at least one slot");
    }
}
