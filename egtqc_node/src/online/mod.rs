//! The learner thread: stores transitions, runs EG-TQC updates at a configurable
//! update-to-data ratio, and hands the serving side new actor/critic snapshots.
//!
//! Four parts: [`budget`], the update budget as plain values (how many updates the stored
//! transitions owe, the backlog cap, the adaptive extra updates, the effective-rate meter),
//! tested without threads or clocks; [`autosave`], when the learner checkpoints itself (every
//! so many stored transitions and/or seconds), as plain values too; the learner thread
//! (`worker.rs`), which owns the [`Learner`](egtqc_core::Learner), the replay memory and the
//! random draws, follows the budget and writes the autosaves; and the handle
//! ([`OnlineLearner`]) the node holds.
//!
//! Every checkpoint the learner writes (autosave, `save_checkpoint`, the exit save) records
//! the online session in its sidecar ([`egtqc_core::checkpoint::OnlineProgress`]: the
//! transitions stored, by this process and in all, and the checkpoint the session started
//! from, and how many learner events it holds), so a node started with `resume` can
//! continue from it ([`crate::load::resume`]) and replay what the write-ahead log ([`wal`])
//! holds past it.
//!
//! Everything the node tells the learner travels on one channel, in order: the stream's
//! events ([`OnlineLearner::offer`]) and the [`Control`] orders (switches, minibatch mix,
//! `freeze_normalization`, rollbacks, saves). An order applies exactly between the events
//! sent before it and those sent after, so for a given sequence of transitions and orders
//! the learner stores, updates and draws the same whatever the threads' timing (as far as
//! the budget goes: how many updates run between two transitions still depends on how fast
//! the learner is, see below).
//!
//! The serving loop never waits on it: events are bounded (a full queue drops the event and
//! counts it, `dropped_transitions`), orders are never dropped and never block either (they
//! are few, and the channel has no bound of its own), and snapshots are picked up with
//! `try_lock`. When updates fall behind the data, the backlog is capped rather than allowed
//! to grow without bound; the backlog, the updates skipped beyond the cap and the updates
//! actually run per transition are in the stats, so status says how far behind the learner
//! is.
//!
//! With `adaptive_updates` the learner uses the time it would spend waiting for the next
//! transition: once it owes nothing, it runs extra updates until the next transition arrives,
//! at most [`MAX_UPDATES_PER_STEP`](crate::params::MAX_UPDATES_PER_STEP) per transition in
//! all (the budget is per transition and does not accumulate, so a robot standing still is
//! not overfitted to). Without it the updates and their random draws are exactly those of
//! `updates_per_step`.
//!
//! A rollback ([`Control::RollBack`]) makes the learner continue from a snapshot it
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

pub mod autosave;
pub mod budget;
mod control;
mod handle;
mod shared;
mod stats;
pub mod wal;
mod worker;

pub use autosave::{AutosavePlan, Lineage};
pub use budget::{Budget, RateMeter, Switches, Update, MAX_BACKLOG, RATE_WINDOW};
pub use control::{Control, SaveReply};
pub use handle::OnlineLearner;
pub use shared::OnlineOptions;
pub use stats::LearnerStats;

#[cfg(test)]
mod tests;
