//! When the learner checkpoints itself, as plain values without threads or clocks of its own
//! (as [`super::budget`] is for updates): the plan the node's parameters give
//! ([`AutosavePlan`]: a folder, every so many stored transitions and/or every so many
//! seconds) and the schedule that follows it ([`Schedule`]), which the learner thread asks
//! after each stored transition and once a turn.
//!
//! Why the learner thread and not the node's loop: the learner owns the weights, optimiser,
//! input statistics and replay memory, so it can write them as they are without copying
//! them out under a lock, and the time a save takes is time it does not learn, never time
//! serving waits (serving only ever `try_lock`s what the learner publishes). Events that
//! arrive meanwhile wait in the bounded queue (4096 of them: over a minute and a half at
//! Fetch's 25 Hz), so a save drops nothing unless it takes longer than that.
//!
//! A count-based autosave is taken right after the transition that makes it due, before the
//! next event is handled, so (under a plan in force from the start) the `k`-th one holds
//! exactly the first `k · every_transitions` transitions of the session; whatever the plan,
//! each records how many it holds, which is what lets the transitions recorded after it be
//! found again in the node's bag. A plan changed while running counts from the last
//! autosave (or the start). A time-based one is taken at the first turn after the period has passed
//! (at most the learner's idle wait, 50 ms, late) and only when something changed since the
//! previous one (a transition stored or an update run): an idle robot does not rewrite the
//! same checkpoint every period. A failed save starts the period again like a written one,
//! so a full disk is retried once a period, not once a turn.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use egtqc_core::checkpoint::OnlineProgress;

/// Where and how often the learner checkpoints itself (`autosave_dir`,
/// `autosave_transitions`, `autosave_seconds`).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct AutosavePlan {
    /// The autosave's checkpoint folder (replaced whole by each save).
    pub dir: PathBuf,
    /// Save every this many stored transitions; 0 is off.
    pub every_transitions: u64,
    /// Save every this long (when something changed); `None` is off.
    pub every: Option<Duration>,
}

impl AutosavePlan {
    /// No autosave.
    pub fn off() -> Self {
        Self::default()
    }

    /// Whether either interval is on (and there is a folder to save into).
    pub fn is_on(&self) -> bool {
        !self.dir.as_os_str().is_empty() && (self.every_transitions > 0 || self.every.is_some())
    }
}

/// The online session a learner continues: what every checkpoint it saves records as its
/// `online` progress ([`OnlineProgress`]), autosaves and `save_checkpoint` alike, so any of
/// them can be resumed.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Lineage {
    /// `model_checksum` of the checkpoint the session started from.
    pub origin: String,
    /// Transitions stored by the processes before this one (0 unless it resumed).
    pub transitions: u64,
    /// Learner events the checkpoint this process started from holds (0 unless it
    /// resumed): where this process's count of events, and its write-ahead log, go on from.
    pub events: u64,
}

impl Lineage {
    /// The record of a save taken when this process has stored `session_transitions` and
    /// the session counts `events` learner events handled in all.
    pub fn record(&self, session_transitions: u64, events: u64) -> OnlineProgress {
        OnlineProgress {
            transitions: self.transitions + session_transitions,
            session_transitions,
            origin: self.origin.clone(),
            events: Some(events),
        }
    }
}

/// Where the session stood at a save: the learner's stored transitions (this process's
/// count) and updates, to tell whether anything changed since.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Progress {
    /// Transitions stored by this process.
    pub transitions: u64,
    /// The learner's update count.
    pub updates: u64,
}

/// The plan in force and where the last save (or the start) left the session.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Schedule {
    plan: AutosavePlan,
    last: Instant,
    at_last: Progress,
}

impl Schedule {
    /// A schedule under `plan`, counting from `now` and `progress` (the start).
    pub fn new(plan: AutosavePlan, now: Instant, progress: Progress) -> Self {
        Self {
            plan,
            last: now,
            at_last: progress,
        }
    }

    /// The plan in force.
    pub fn plan(&self) -> &AutosavePlan {
        &self.plan
    }

    /// A new plan; the intervals keep counting from the last save (or the start), so a
    /// period shortened below the time already passed saves at the next turn.
    pub fn set(&mut self, plan: AutosavePlan) {
        self.plan = plan;
    }

    /// Whether the transition just stored (`progress.transitions` of them now) makes a
    /// count-based save due.
    pub fn due_by_count(&self, progress: Progress) -> bool {
        let every = self.plan.every_transitions;
        self.plan.is_on()
            && every > 0
            && progress
                .transitions
                .saturating_sub(self.at_last.transitions)
                >= every
    }

    /// Whether a time-based save is due at `now`: the period has passed since the last save
    /// and something changed since.
    pub fn due_by_time(&self, now: Instant, progress: Progress) -> bool {
        match self.plan.every {
            Some(every) if self.plan.is_on() => {
                progress != self.at_last && now.saturating_duration_since(self.last) >= every
            }
            _ => false,
        }
    }

    /// A save was attempted at `now` with the session at `progress` (written or failed:
    /// both start the intervals again).
    pub fn attempted(&mut self, now: Instant, progress: Progress) {
        self.last = now;
        self.at_last = progress;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan(every_transitions: u64, every: Option<u64>) -> AutosavePlan {
        AutosavePlan {
            dir: PathBuf::from("/tmp/autosave"),
            every_transitions,
            every: every.map(Duration::from_secs),
        }
    }

    fn at(transitions: u64, updates: u64) -> Progress {
        Progress {
            transitions,
            updates,
        }
    }

    #[test]
    fn off_unless_an_interval_and_a_folder_are_given() {
        assert!(!AutosavePlan::off().is_on());
        assert!(!plan(0, None).is_on());
        assert!(plan(10, None).is_on() && plan(0, Some(5)).is_on());
        let no_dir = AutosavePlan {
            dir: PathBuf::new(),
            ..plan(10, Some(5))
        };
        assert!(!no_dir.is_on());
        let t0 = Instant::now();
        let s = Schedule::new(no_dir, t0, at(0, 0));
        assert!(!s.due_by_count(at(100, 0)));
        assert!(!s.due_by_time(t0 + Duration::from_secs(60), at(100, 0)));
    }

    #[test]
    fn count_based_saves_fall_on_exact_multiples() {
        let t0 = Instant::now();
        let mut s = Schedule::new(plan(3, None), t0, at(0, 0));
        let mut saved_at = Vec::new();
        for n in 1..=10 {
            if s.due_by_count(at(n, n * 2)) {
                saved_at.push(n);
                s.attempted(t0, at(n, n * 2));
            }
            assert!(!s.due_by_time(t0 + Duration::from_secs(999), at(n, 0)));
        }
        assert_eq!(saved_at, [3, 6, 9]);
    }

    #[test]
    fn time_based_saves_need_the_period_and_a_change() {
        let t0 = Instant::now();
        let secs = Duration::from_secs;
        let mut s = Schedule::new(plan(0, Some(10)), t0, at(5, 7));
        assert!(!s.due_by_time(t0 + secs(9), at(6, 7)), "too early");
        assert!(!s.due_by_time(t0 + secs(30), at(5, 7)), "nothing changed");
        assert!(
            s.due_by_time(t0 + secs(10), at(5, 8)),
            "an update is a change"
        );
        assert!(s.due_by_time(t0 + secs(10), at(6, 7)));
        // A failed save counts as an attempt: the next try is a period later.
        s.attempted(t0 + secs(10), at(6, 7));
        assert!(!s.due_by_time(t0 + secs(19), at(9, 9)));
        assert!(s.due_by_time(t0 + secs(20), at(9, 9)));
        assert!(!s.due_by_count(at(1000, 0)), "no count interval");
        // A shorter period applies at once, counted from the last attempt.
        s.set(plan(0, Some(2)));
        assert!(s.due_by_time(t0 + secs(12), at(7, 7)));
        s.set(plan(0, None));
        assert!(!s.due_by_time(t0 + secs(1000), at(7, 7)));
    }
}
