//! The learner's update budget as plain values, without threads or clocks of its own: what
//! the stored transitions owe ([`Budget`]) and the updates-per-transition meter of `~/status`
//! ([`RateMeter`]). The learner thread asks the budget what to run next and tells it what it
//! ran, so the rules (one `updates_per_step` per transition, the backlog cap, the adaptive
//! extra updates that never accumulate) are tested here step by step, deterministically.

use std::time::{Duration, Instant};

use crate::params::MAX_UPDATES_PER_STEP;

/// Most updates owed at once: beyond this the learner cannot keep up, and piling up work
/// would only make the policy lag further behind the data.
pub const MAX_BACKLOG: u64 = 64;

/// Period over which `updates_per_step_effective` is measured.
pub const RATE_WINDOW: Duration = Duration::from_secs(1);

/// The switches the budget follows: the node's `learning` (while active), `updates_per_step`
/// and `adaptive_updates`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Switches {
    /// Whether updates run (transitions are stored either way).
    pub learning: bool,
    /// Updates owed per stored transition.
    pub updates_per_step: u64,
    /// Whether idle time goes into extra updates (see the module docs of [`super`]).
    pub adaptive: bool,
}

/// What the budget allows next.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Update {
    /// An update a stored transition owes (`updates_per_step`).
    Owed,
    /// An extra update of `adaptive_updates`: nothing is owed and time is left before the
    /// next transition.
    Extra,
}

/// The learner's work in hand: updates owed (at most [`MAX_BACKLOG`]), the extra updates
/// `adaptive_updates` may still run before the next transition, and the running counts of
/// skipped and extra updates that `~/status` shows.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Budget {
    switches: Switches,
    owed: u64,
    extra: u64,
    skipped: u64,
    extra_run: u64,
}

impl Budget {
    /// Nothing owed yet, under `switches`.
    pub fn new(switches: Switches) -> Self {
        Self {
            switches,
            owed: 0,
            extra: 0,
            skipped: 0,
            extra_run: 0,
        }
    }

    /// The switches in force.
    pub fn switches(&self) -> Switches {
        self.switches
    }

    /// New switches, in force from the next transition on. Switching learning off drops
    /// everything owed (a paused learner does not catch up on what it saw while paused when
    /// it resumes), switching `adaptive` off the extra updates still allowed;
    /// `updates_per_step` changes what the next transitions owe, not what is owed.
    pub fn set(&mut self, switches: Switches) {
        self.switches = switches;
        if !switches.learning {
            self.owed = 0;
            self.extra = 0;
        }
        if !switches.adaptive {
            self.extra = 0;
        }
    }

    /// A transition was stored: while learning it owes `updates_per_step` updates (what the
    /// backlog cannot hold is counted as skipped, never run) and, with `adaptive`, opens a
    /// fresh allowance of extra updates that tops its own up to [`MAX_UPDATES_PER_STEP`]
    /// (replacing what the previous transition left, never added to it).
    pub fn stored(&mut self) {
        let Switches {
            learning,
            updates_per_step: per,
            adaptive,
        } = self.switches;
        if !learning {
            return;
        }
        let want = self.owed + per;
        self.skipped += want.saturating_sub(MAX_BACKLOG);
        self.owed = want.min(MAX_BACKLOG);
        self.extra = if adaptive {
            max_per_step().saturating_sub(per)
        } else {
            0
        };
    }

    /// The update to run now, if any: owed ones first, then extra ones.
    pub fn next(&self) -> Option<Update> {
        if self.owed > 0 {
            Some(Update::Owed)
        } else if self.extra > 0 {
            Some(Update::Extra)
        } else {
            None
        }
    }

    /// `update` (what [`Budget::next`] allowed) ran.
    pub fn ran(&mut self, update: Update) {
        match update {
            Update::Owed => self.owed = self.owed.saturating_sub(1),
            Update::Extra => {
                self.extra = self.extra.saturating_sub(1);
                self.extra_run += 1;
            }
        }
    }

    /// No minibatch could be sampled: what is owed and allowed is dropped rather than
    /// retried on every turn (the next transition owes afresh).
    pub fn abandon(&mut self) {
        self.owed = 0;
        self.extra = 0;
    }

    /// Updates owed right now (`update_backlog`).
    pub fn backlog(&self) -> u64 {
        self.owed
    }

    /// Updates owed beyond the backlog cap since the start, never run (`skipped_updates`).
    pub fn skipped(&self) -> u64 {
        self.skipped
    }

    /// Extra updates run since the start (`extra_updates`).
    pub fn extra_run(&self) -> u64 {
        self.extra_run
    }
}

/// [`MAX_UPDATES_PER_STEP`] as a count (the parameter's bound is a ROS integer).
fn max_per_step() -> u64 {
    u64::try_from(MAX_UPDATES_PER_STEP).unwrap_or(0)
}

/// Updates per transition over the last [`RATE_WINDOW`] that had transitions; the clock is
/// an argument, so a window closes when the caller says it is time.
#[derive(Clone, Debug, PartialEq)]
pub struct RateMeter {
    start: Instant,
    transitions: u64,
    updates: u64,
}

impl RateMeter {
    /// A window opening at `now` with these totals.
    pub fn new(now: Instant, transitions: u64, updates: u64) -> Self {
        Self {
            start: now,
            transitions,
            updates,
        }
    }

    /// With the totals at `now`: the ratio when a window closed with transitions in it (a
    /// new one opens whenever one closes, with or without).
    pub fn measure(&mut self, now: Instant, transitions: u64, updates: u64) -> Option<f64> {
        if now.saturating_duration_since(self.start) < RATE_WINDOW {
            return None;
        }
        let dt = transitions.saturating_sub(self.transitions);
        let du = updates.saturating_sub(self.updates);
        *self = Self::new(now, transitions, updates);
        (dt > 0).then(|| du as f64 / dt as f64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MAX: u64 = MAX_UPDATES_PER_STEP as u64;

    fn switches(learning: bool, updates_per_step: u64, adaptive: bool) -> Switches {
        Switches {
            learning,
            updates_per_step,
            adaptive,
        }
    }

    /// Runs what the budget allows, at most `limit` updates (the time left before the next
    /// transition, in updates); the updates run, in order.
    fn run(budget: &mut Budget, limit: usize) -> Vec<Update> {
        let mut ran = Vec::new();
        while let Some(u) = budget.next().filter(|_| ran.len() < limit) {
            budget.ran(u);
            ran.push(u);
        }
        ran
    }

    #[test]
    fn each_transition_owes_updates_per_step_and_a_learner_that_keeps_up_runs_exactly_those() {
        let mut b = Budget::new(switches(true, 3, false));
        assert_eq!(b.next(), None, "nothing before a transition");
        for _ in 0..5 {
            b.stored();
            assert_eq!(b.backlog(), 3);
            assert_eq!(run(&mut b, usize::MAX), [Update::Owed; 3]);
        }
        assert_eq!((b.backlog(), b.skipped(), b.extra_run()), (0, 0, 0));
    }

    #[test]
    fn the_backlog_is_capped_and_the_rest_counted_as_skipped() {
        let mut b = Budget::new(switches(true, 5, false));
        for _ in 0..12 {
            b.stored();
        }
        // 60 owed, then 65 and 69 wanted: 64 kept each time, 1 + 5 skipped.
        assert_eq!((b.backlog(), b.skipped()), (60, 0));
        b.stored();
        b.stored();
        assert_eq!((b.backlog(), b.skipped()), (MAX_BACKLOG, 1 + 5));
        // Ten run before the next transition: 54 + 5 owed, nothing skipped.
        assert_eq!(run(&mut b, 10).len(), 10);
        b.stored();
        assert_eq!((b.backlog(), b.skipped()), (59, 6));
        assert_eq!(run(&mut b, usize::MAX).len(), 59);
        assert_eq!(b.next(), None);
    }

    #[test]
    fn nothing_is_owed_while_paused_and_pausing_drops_the_backlog() {
        let mut b = Budget::new(switches(false, 1, true));
        for _ in 0..10 {
            b.stored();
        }
        assert_eq!((b.next(), b.backlog()), (None, 0), "stored, not owed");
        b.set(switches(true, 1, true));
        assert_eq!(b.next(), None, "resuming does not catch up");
        b.stored();
        b.stored();
        assert_eq!((b.backlog(), b.next()), (2, Some(Update::Owed)));
        b.set(switches(false, 1, true));
        assert_eq!((b.next(), b.backlog(), b.skipped()), (None, 0, 0));
    }

    #[test]
    fn adaptive_extra_updates_top_each_transition_up_to_the_cap_after_the_owed_ones() {
        let mut b = Budget::new(switches(true, 2, true));
        b.stored();
        let ran = run(&mut b, usize::MAX);
        assert_eq!(
            ran.len() as u64,
            MAX,
            "the whole cap when the time suffices"
        );
        assert_eq!(ran[..2], [Update::Owed; 2]);
        assert!(ran[2..].iter().all(|&u| u == Update::Extra));
        assert_eq!(b.extra_run(), MAX - 2);
        // With time for only ten, the next transition starts a fresh allowance: the unused
        // extras are not banked.
        b.stored();
        assert_eq!(run(&mut b, 10).len(), 10);
        b.stored();
        assert_eq!(run(&mut b, usize::MAX).len() as u64, MAX);
        // Several transitions arriving at once owe all their updates but allow one
        // transition's extras, not several.
        for _ in 0..3 {
            b.stored();
        }
        let ran = run(&mut b, usize::MAX);
        let owed = ran.iter().filter(|&&u| u == Update::Owed).count();
        assert_eq!((owed, ran.len() - owed), (6, MAX as usize - 2));
    }

    #[test]
    fn adaptive_off_drops_the_extras_and_leaves_exactly_updates_per_step() {
        let mut b = Budget::new(switches(true, 1, true));
        b.stored();
        assert_eq!(run(&mut b, 5).len(), 5);
        b.set(switches(true, 1, false));
        assert_eq!(b.next(), None, "the allowance left goes with the switch");
        let before = b.extra_run();
        for _ in 0..4 {
            b.stored();
            assert_eq!(run(&mut b, usize::MAX), [Update::Owed]);
        }
        assert_eq!(b.extra_run(), before);
    }

    #[test]
    fn updates_per_step_bounds_the_extras_from_zero_to_the_cap() {
        let mut b = Budget::new(switches(true, 0, true));
        b.stored();
        let ran = run(&mut b, usize::MAX);
        assert_eq!(
            ran,
            vec![Update::Extra; MAX as usize],
            "all extra at 0 per step"
        );
        b.set(switches(true, MAX, true));
        b.stored();
        assert_eq!(run(&mut b, usize::MAX), vec![Update::Owed; MAX as usize]);
        b.set(switches(true, 0, false));
        b.stored();
        assert_eq!(b.next(), None, "0 per step without adaptive: stored only");
    }

    #[test]
    fn an_abandoned_budget_owes_nothing_until_the_next_transition() {
        let mut b = Budget::new(switches(true, 4, true));
        b.stored();
        b.abandon();
        assert_eq!((b.next(), b.backlog()), (None, 0));
        b.stored();
        assert_eq!(b.backlog(), 4);
    }

    #[test]
    fn the_rate_meter_reports_updates_per_transition_once_a_window_closes() {
        let t0 = Instant::now();
        let mut m = RateMeter::new(t0, 0, 100);
        assert_eq!(m.measure(t0 + RATE_WINDOW / 2, 10, 130), None, "still open");
        assert_eq!(m.measure(t0 + RATE_WINDOW, 20, 150), Some(2.5));
        // A window without transitions reports nothing (the last ratio stands) and restarts.
        let t1 = t0 + RATE_WINDOW;
        assert_eq!(m.measure(t1 + RATE_WINDOW, 20, 170), None);
        assert_eq!(m.measure(t1 + 2 * RATE_WINDOW, 24, 170), Some(0.0));
    }
}
