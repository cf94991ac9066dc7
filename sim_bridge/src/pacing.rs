//! When the bridge steps, without I/O: the clock is an argument.
//!
//! In real time (default) a tick runs every control period of the task divided by
//! `real_time_factor`, and late ticks are measured ([`LoopTiming`]); after an overrun the
//! schedule is re-based rather than caught up. With `realtime` off the bridge runs in
//! lockstep: it steps as soon as a new command arrives (or the command timeout passes), so a
//! policy node drives it as fast as both can go; until the first command arrives it
//! free-runs.

use std::time::{Duration, Instant};

use crate::params::BridgeParams;
use crate::timing::LoopTiming;

/// Period of `/diagnostics`.
pub const DIAGNOSTICS_PERIOD: Duration = Duration::from_secs(1);
/// Longest sleep between two looks at the command topic in real-time mode.
const REALTIME_NAP: Duration = Duration::from_millis(1);
/// Sleep between two looks at the command topic in lockstep.
const LOCKSTEP_NAP: Duration = Duration::from_micros(100);

/// What the bridge's state says about stepping in lockstep.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Demand {
    /// A command arrived since the last step.
    pub fresh_command: bool,
    /// Any valid command arrived yet (a controller is there).
    pub controlled: bool,
}

/// The bridge's schedule.
#[derive(Debug)]
pub struct Pacer {
    period: Duration,
    next_tick: Instant,
    last_step: Instant,
    next_diagnostics: Instant,
    timing: LoopTiming,
}

impl Pacer {
    /// A schedule for a task with control period `period`, starting at `now`.
    pub fn new(period: Duration, now: Instant) -> Self {
        Self {
            period,
            next_tick: now,
            last_step: now,
            next_diagnostics: now + DIAGNOSTICS_PERIOD,
            timing: LoopTiming::default(),
        }
    }

    /// Whether to step at `now`. A `true` is taken as the step having happened: the next
    /// tick is scheduled and, in real time, the lateness of this one recorded.
    pub fn due(&mut self, now: Instant, params: &BridgeParams, demand: Demand) -> bool {
        let due = if params.realtime {
            now >= self.next_tick
        } else {
            // Free-run until a controller shows up, then wait for its commands.
            demand.fresh_command
                || now.duration_since(self.last_step) >= params.command_timeout
                || !demand.controlled
        };
        if !due {
            return false;
        }
        if params.realtime {
            let period = params.scaled_period(self.period);
            self.timing
                .record(now.saturating_duration_since(self.next_tick), period);
            self.next_tick += period;
            if self.next_tick < now {
                self.next_tick = now + period; // re-base after an overrun
            }
        } else {
            self.next_tick = now;
        }
        self.last_step = now;
        true
    }

    /// Starts the schedule again at `now` after a pause (lifecycle `deactivate` and
    /// `activate`): the first tick is due at once and the pause is not counted as lateness.
    pub fn resume(&mut self, now: Instant) {
        self.next_tick = now;
        self.last_step = now;
        self.next_diagnostics = now;
    }

    /// While the bridge holds a state (`episode_end:=hold`: an episode's end, or a reset
    /// waiting for its first command): whether to publish it again at `now`, once per
    /// control period (scaled in real time), as a stopped robot's driver keeps publishing.
    /// Held ticks are not stepped, so they are not timed as steps.
    pub fn held_due(&mut self, now: Instant, params: &BridgeParams) -> bool {
        if now < self.next_tick {
            return false;
        }
        self.next_tick = now + params.scaled_period(self.period);
        true
    }

    /// The next held publication comes a full period after `now` (a reset was just
    /// answered: the robot's new state goes out after its answer, not with it).
    pub fn defer(&mut self, now: Instant, params: &BridgeParams) {
        self.next_tick = now + params.scaled_period(self.period);
    }

    /// How long to sleep at `now` before looking for commands again.
    pub fn nap(&self, now: Instant, params: &BridgeParams) -> Duration {
        if params.realtime {
            self.next_tick
                .saturating_duration_since(now)
                .min(REALTIME_NAP)
        } else {
            LOCKSTEP_NAP
        }
    }

    /// Whether `/diagnostics` is due at `now` (then it is scheduled a period later).
    pub fn diagnostics_due(&mut self, now: Instant) -> bool {
        if now < self.next_diagnostics {
            return false;
        }
        self.next_diagnostics = now + DIAGNOSTICS_PERIOD;
        true
    }

    /// Lateness of the real-time ticks so far.
    pub fn timing(&self) -> &LoopTiming {
        &self.timing
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const PERIOD: Duration = Duration::from_millis(20);
    const IDLE: Demand = Demand {
        fresh_command: false,
        controlled: true,
    };

    impl Demand {
        fn with_fresh_command(self) -> Self {
            Self {
                fresh_command: true,
                ..self
            }
        }
    }

    fn realtime(factor: f64) -> BridgeParams {
        BridgeParams {
            real_time_factor: factor,
            ..BridgeParams::default()
        }
    }

    #[test]
    fn real_time_ticks_once_per_scaled_period_and_rebases_after_overruns() {
        let t0 = Instant::now();
        let mut p = Pacer::new(PERIOD, t0);
        let params = realtime(2.0);
        assert!(p.due(t0, &params, IDLE), "first tick at once");
        assert!(!p.due(t0 + Duration::from_millis(5), &params, IDLE));
        assert_eq!(
            p.nap(t0 + Duration::from_millis(9), &params),
            Duration::from_millis(1)
        );
        assert!(p.due(t0 + Duration::from_millis(11), &params, IDLE));
        // 1 ms late against the 10 ms schedule.
        assert_eq!(p.timing().summary().max_us, 1000.0);
        // Far behind: one tick, counted as an overrun, and the schedule starts again.
        let late = t0 + Duration::from_millis(100);
        assert!(p.due(late, &params, IDLE));
        assert!(!p.due(late + Duration::from_millis(5), &params, IDLE));
        assert!(p.due(late + Duration::from_millis(10), &params, IDLE));
        let s = p.timing().summary();
        assert_eq!((s.ticks, s.overruns), (4, 1));
    }

    #[test]
    fn lockstep_free_runs_then_waits_for_commands_or_the_timeout() {
        let t0 = Instant::now();
        let mut p = Pacer::new(PERIOD, t0);
        let params = BridgeParams {
            realtime: false,
            ..BridgeParams::default()
        };
        let nobody = Demand {
            fresh_command: false,
            controlled: false,
        };
        assert!(p.due(t0, &params, nobody));
        assert!(p.due(t0, &params, nobody), "no controller yet: free-run");
        assert!(!p.due(t0 + Duration::from_millis(1), &params, IDLE));
        let fresh = Demand {
            fresh_command: true,
            controlled: true,
        };
        assert!(p.due(t0 + Duration::from_millis(2), &params, fresh));
        assert!(
            p.due(t0 + Duration::from_millis(502), &params, IDLE),
            "timeout"
        );
        assert_eq!(p.nap(t0, &params), LOCKSTEP_NAP);
        assert_eq!(p.timing().summary().ticks, 0, "lockstep is not timed");
    }

    #[test]
    fn a_resumed_schedule_ticks_at_once_and_does_not_count_the_pause() {
        let t0 = Instant::now();
        let mut p = Pacer::new(PERIOD, t0);
        let params = realtime(1.0);
        assert!(p.due(t0, &params, IDLE));
        let back = t0 + Duration::from_secs(30);
        p.resume(back);
        assert!(p.diagnostics_due(back), "the state shows at once");
        assert!(p.due(back, &params, IDLE));
        assert!(!p.due(back + Duration::from_millis(5), &params, IDLE));
        let s = p.timing().summary();
        assert_eq!((s.ticks, s.overruns, s.max_us), (2, 0, 0.0));
    }

    /// After `activate` the bridge re-announces its observation and, in lockstep, waits for
    /// the controller's answer: the pause must not count towards the command timeout, or the
    /// first step would run on the command from before the pause.
    #[test]
    fn a_resumed_lockstep_waits_for_the_answer_to_its_announcement() {
        let t0 = Instant::now();
        let mut p = Pacer::new(PERIOD, t0);
        let params = BridgeParams {
            realtime: false,
            ..BridgeParams::default()
        };
        assert!(p.due(t0, &params, IDLE.with_fresh_command()));
        let back = t0 + Duration::from_secs(30);
        p.resume(back);
        assert!(!p.due(back, &params, IDLE), "no step before the answer");
        assert!(!p.due(back + params.command_timeout / 2, &params, IDLE));
        let answered = back + Duration::from_millis(3);
        assert!(p.due(answered, &params, IDLE.with_fresh_command()));
        // The timeout still steps a controller that went quiet, counted from the last step.
        assert!(p.due(answered + params.command_timeout, &params, IDLE));
    }

    #[test]
    fn diagnostics_once_a_second() {
        let t0 = Instant::now();
        let mut p = Pacer::new(PERIOD, t0);
        assert!(!p.diagnostics_due(t0));
        assert!(p.diagnostics_due(t0 + DIAGNOSTICS_PERIOD));
        assert!(!p.diagnostics_due(t0 + DIAGNOSTICS_PERIOD));
    }

    #[test]
    fn a_held_state_goes_out_once_per_period_and_a_reset_defers_it() {
        let t0 = Instant::now();
        let mut p = Pacer::new(PERIOD, t0);
        let lockstep = BridgeParams {
            realtime: false,
            ..BridgeParams::default()
        };
        assert!(p.held_due(t0, &lockstep));
        assert!(!p.held_due(t0 + Duration::from_millis(19), &lockstep));
        assert!(p.held_due(t0 + Duration::from_millis(20), &lockstep));
        p.defer(t0 + Duration::from_millis(25), &lockstep);
        assert!(!p.held_due(t0 + Duration::from_millis(40), &lockstep));
        assert!(p.held_due(t0 + Duration::from_millis(45), &lockstep));
        let fast = realtime(4.0);
        assert!(!p.held_due(t0 + Duration::from_millis(49), &fast));
        assert!(p.held_due(t0 + Duration::from_millis(70), &fast));
        assert!(
            p.held_due(t0 + Duration::from_millis(75), &fast),
            "5 ms at 4×"
        );
    }
}
