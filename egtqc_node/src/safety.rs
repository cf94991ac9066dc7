//! Safety while learning, without I/O: episode scores from the observation stream, the moving
//! means that decide a rollback to the best policy served so far, the action-rate limit, the
//! commands' low-pass filter and a human's take-over ([`Intervention`]).
//!
//! **Commands.** Each control step's command is made in this order: its source (a fresh
//! intervention's action, else the policy's), the low-pass [`low_pass`] (`action_filter`),
//! the bounds (`action_low`/`action_high`), the rate limit [`limit_rate`]
//! (`max_action_rate`), the bounds again. The filter comes first because the bounds and the
//! rate limit are the guarantees a person next to the robot relies on: whatever the filter
//! or a human asks for, what goes out is inside the bounds and within the rate of the last
//! command (the bounds win where both cannot hold, after the bounds changed).
//!
//! **Scores.** An episode runs from its step-0 observation to the one that is `terminated`
//! or `truncated`, through consecutive steps; one with a gap (a lost message), joined midway
//! or interrupted by a malformed observation is not scored. Its score is its success (1 or 0:
//! the goal rule's `is_success` on the last observation's goals, as `egtqc bag eval` decides)
//! on goal tasks and its return (the sum of the rewards of steps 1…T) otherwise. Each scored
//! episode is credited to the weights that were serving when it began.
//!
//! **Windows.** The current moving mean is the mean score of the last `rollback_window`
//! episodes; it exists once that many were scored since the start or the last rollback. The
//! best policy is the snapshot that began the newest episode of the best full window so far,
//! with that window's mean. The window slides over policy versions: the learner publishes new
//! weights every `sync_interval` updates, usually more than once per episode, so no single
//! version could ever fill a window alone.
//!
//! **The rule.** With `best` the best mean and `f` = `rollback_fraction`, the node rolls back
//! when a full window's mean falls below `best − (1 − f)·|best|`, i.e. when it has lost more
//! than a fraction `1 − f` of the best's magnitude. For success rates and non-negative returns
//! that is `f × best`; for negative returns (Pendulum: −150 at best) it is "worse by more than
//! (1 − f)·|best|" (−180 for `f` = 0.8), which `f × best` would get backwards. A best of 0
//! success never triggers one.
//!
//! **After a rollback** the window restarts, and the next full window re-measures the best:
//! its mean becomes the best's mean. The world a policy serves in can change (that is why it
//! keeps learning): a record the best weights no longer reach must not pin the learner to
//! them, roll back after roll back. For the same reason, a window that falls below the rule
//! while the best weights themselves are still serving (learning paused, or nothing published
//! since) re-measures the best instead of rolling back to the same weights.

use std::collections::VecDeque;
use std::sync::Arc;
use std::time::{Duration, Instant};

use egtqc_core::env::GoalRule;
use egtqc_msgs::Observation;
use thiserror::Error;

use crate::policy::Snapshot;

/// One scored episode.
#[derive(Clone, Debug)]
pub struct Episode {
    /// Sum of the rewards.
    pub ret: f64,
    /// Goal tasks: whether the last observation reached the goal.
    pub success: Option<bool>,
    /// The weights serving when the episode began.
    pub snapshot: Arc<Snapshot>,
}

impl Episode {
    /// Success (1/0) on goal tasks, the return otherwise.
    pub fn score(&self) -> f64 {
        self.success.map_or(self.ret, |s| f64::from(u8::from(s)))
    }
}

struct Running {
    episode: u32,
    step: u32,
    ret: f64,
    snapshot: Arc<Snapshot>,
}

/// Follows the observation stream episode by episode (see the module docs).
pub struct EpisodeTracker {
    goal: Option<GoalRule>,
    running: Option<Running>,
}

impl EpisodeTracker {
    /// A tracker for a task judged by `goal` (goal tasks) or by return (`None`).
    pub fn new(goal: Option<GoalRule>) -> Self {
        Self {
            goal,
            running: None,
        }
    }

    /// The next (well-formed) observation; `serving` is the snapshot in use now. Returns the
    /// episode it completes, if it completes a scored one.
    pub fn observe(&mut self, msg: &Observation, serving: &Arc<Snapshot>) -> Option<Episode> {
        let ended = msg.terminated || msg.truncated;
        if msg.step == 0 {
            self.running = (!ended).then(|| Running {
                episode: msg.episode,
                step: 0,
                ret: 0.0,
                snapshot: Arc::clone(serving),
            });
            return None;
        }
        let run = self.running.as_mut()?;
        if run.episode != msg.episode || msg.step != run.step + 1 {
            self.running = None;
            return None;
        }
        run.step = msg.step;
        run.ret += msg.reward;
        if !ended {
            return None;
        }
        let run = self.running.take()?;
        Some(Episode {
            ret: run.ret,
            success: self
                .goal
                .map(|g| g.is_success(&msg.achieved_goal, &msg.desired_goal)),
            snapshot: run.snapshot,
        })
    }

    /// Drops the episode in progress: a malformed observation broke it, or a rollback changed
    /// the weights it was credited to.
    pub fn forget(&mut self) {
        self.running = None;
    }
}

/// The best policy served so far.
#[derive(Clone, Debug)]
pub struct Best {
    /// Its window's mean score.
    pub mean: f64,
    /// Its weights.
    pub snapshot: Arc<Snapshot>,
}

/// What a scored episode decided.
#[derive(Clone, Debug, PartialEq)]
pub enum Verdict {
    /// The window is not full yet.
    Filling,
    /// Nothing changes.
    Keep,
    /// The window's mean is the best so far: its newest episode's weights are the best.
    NewBest,
    /// The best's mean was measured again (see the module docs) and is now `mean`.
    Remeasured {
        /// The new best mean.
        mean: f64,
    },
    /// Roll back to the best: the current mean fell below the threshold.
    RollBack {
        /// The current moving mean.
        mean: f64,
        /// `best − (1 − f)·|best|`.
        threshold: f64,
    },
}

/// The moving means and the best policy (see the module docs).
#[derive(Default)]
pub struct RollbackMonitor {
    scores: VecDeque<f64>,
    best: Option<Best>,
    remeasure: bool,
    episodes: u64,
}

/// The mean below which the node rolls back from `best` (see the module docs).
pub fn threshold(best: f64, fraction: f64) -> f64 {
    best - (1.0 - fraction) * best.abs()
}

impl RollbackMonitor {
    /// Scores `episode` into a window of `window` episodes; `serving` is the snapshot in use
    /// now and `enabled` whether rollbacks are switched on (the means are kept either way,
    /// so switching them on acts on what was already seen).
    pub fn record(
        &mut self,
        episode: Episode,
        serving: &Arc<Snapshot>,
        window: usize,
        fraction: f64,
        enabled: bool,
    ) -> Verdict {
        self.episodes += 1;
        self.scores.push_back(episode.score());
        while self.scores.len() > window.max(1) {
            self.scores.pop_front();
        }
        let Some(mean) = self.current_mean(window) else {
            return Verdict::Filling;
        };
        let Some(best) = &mut self.best else {
            self.best = Some(Best {
                mean,
                snapshot: episode.snapshot,
            });
            return Verdict::NewBest;
        };
        if std::mem::take(&mut self.remeasure) {
            best.mean = mean;
            return Verdict::Remeasured { mean };
        }
        if mean > best.mean {
            *best = Best {
                mean,
                snapshot: episode.snapshot,
            };
            return Verdict::NewBest;
        }
        let threshold = threshold(best.mean, fraction);
        if !(enabled && mean < threshold) {
            return Verdict::Keep;
        }
        if Arc::ptr_eq(serving, &best.snapshot) {
            best.mean = mean;
            return Verdict::Remeasured { mean };
        }
        Verdict::RollBack { mean, threshold }
    }

    /// The node rolled back: the window restarts and its first full mean re-measures the best.
    pub fn rolled_back(&mut self) {
        self.scores.clear();
        self.remeasure = true;
    }

    /// The mean of the last `window` scores, once there are that many.
    pub fn current_mean(&self, window: usize) -> Option<f64> {
        let n = window.max(1);
        (self.scores.len() >= n).then(|| self.scores.iter().rev().take(n).sum::<f64>() / n as f64)
    }

    /// Episodes in the current window.
    pub fn window_episodes(&self) -> usize {
        self.scores.len()
    }

    /// Episodes scored since the start.
    pub fn episodes(&self) -> u64 {
        self.episodes
    }

    /// The best policy so far, once a window was full.
    pub fn best(&self) -> Option<&Best> {
        self.best.as_ref()
    }
}

/// Moves each component of `action` at most `rate` from `previous` (same length; `rate` ≤ 0
/// or a length mismatch leaves `action` alone).
pub fn limit_rate(action: &mut [f64], previous: &[f64], rate: f64) {
    if rate > 0.0 && action.len() == previous.len() {
        for (a, &p) in action.iter_mut().zip(previous) {
            *a = a.clamp(p - rate, p + rate);
        }
    }
}

/// The first-order low-pass of `action_filter`: `action ← a·previous + (1 − a)·action`,
/// component by component, where `previous` is the last command sent. `a` ≤ 0 or a length
/// mismatch leaves `action` alone, bit for bit (nothing is computed).
///
/// A per-step weight rather than a time constant: the rate limit next to it is per control
/// step too, and the node only knows the control period the checkpoint was trained with, not
/// the one the robot runs at (sim_bridge's pacing, a robot file's /joint_states rate). A time
/// constant τ at control period Δt is the weight `a = exp(−Δt/τ)` (τ = 0.1 s at 50 Hz:
/// `a` ≈ 0.82); a step response reaches 63 % after `−1/ln a` steps.
pub fn low_pass(action: &mut [f64], previous: &[f64], a: f64) {
    if a > 0.0 && action.len() == previous.len() {
        for (x, &p) in action.iter_mut().zip(previous) {
            *x = a * p + (1.0 - a) * *x;
        }
    }
}

/// Why an `~/intervention` message was refused.
#[derive(Clone, Debug, Error, PartialEq)]
pub enum InterventionError {
    /// Not one value per action component.
    #[error("an intervention has {got} values, the action {expected}")]
    Length {
        /// Values in the message.
        got: usize,
        /// The action's size.
        expected: usize,
    },
    /// NaN or infinite.
    #[error("intervention value {index} is not finite ({value})")]
    NotFinite {
        /// Its index.
        index: usize,
        /// The value.
        value: f64,
    },
}

/// A take-over starting or ending: events for `/diagnostics`.
#[derive(Clone, Debug, PartialEq)]
pub enum TakeOver {
    /// The first fresh intervention: the human's commands replace the policy's.
    Started,
    /// The latest intervention grew older than `intervention_timeout`: the policy commands
    /// again.
    Ended {
        /// Control steps the human commanded in this take-over.
        steps: u64,
    },
}

/// A human's take-over through `~/intervention`: the latest well-formed message and when it
/// came. While it is younger than `intervention_timeout`, every control step is commanded
/// with it instead of the policy's action; a human who stops publishing (or whose joystick
/// node dies) hands the robot back to the policy after the timeout, never leaving it on a
/// stale command. Refusing a malformed message keeps the previous one, with its age: a
/// garbled stream times out like a silent one.
#[derive(Debug, Default)]
pub struct Intervention {
    latest: Option<(Instant, Vec<f64>)>,
    /// Steps commanded in the take-over in progress (`None`: none in progress).
    takeover: Option<u64>,
}

impl Intervention {
    /// A message arrived at `now`, for an action of `act_dim` values. Returns
    /// [`TakeOver::Started`] when it starts a take-over.
    ///
    /// # Errors
    /// [`InterventionError`]: the message is refused and changes nothing.
    pub fn receive(
        &mut self,
        now: Instant,
        data: &[f64],
        act_dim: usize,
    ) -> Result<Option<TakeOver>, InterventionError> {
        if data.len() != act_dim {
            return Err(InterventionError::Length {
                got: data.len(),
                expected: act_dim,
            });
        }
        if let Some((index, &value)) = data.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(InterventionError::NotFinite { index, value });
        }
        self.latest = Some((now, data.to_vec()));
        if self.takeover.is_some() {
            return Ok(None);
        }
        self.takeover = Some(0);
        Ok(Some(TakeOver::Started))
    }

    /// Ends the take-over in progress if its latest message is older than `timeout` at `now`.
    pub fn expire(&mut self, now: Instant, timeout: Duration) -> Option<TakeOver> {
        let steps = self.takeover?;
        let (at, _) = self.latest.as_ref()?;
        if now.saturating_duration_since(*at) <= timeout {
            return None;
        }
        self.takeover = None;
        self.latest = None;
        Some(TakeOver::Ended { steps })
    }

    /// The human's command for this control step (call [`Intervention::expire`] first),
    /// counted as a step of the take-over; `None`: the policy commands.
    pub fn command(&mut self) -> Option<Vec<f64>> {
        let steps = self.takeover.as_mut()?;
        *steps += 1;
        self.latest.as_ref().map(|(_, action)| action.clone())
    }

    /// Whether a take-over is in progress.
    pub fn active(&self) -> bool {
        self.takeover.is_some()
    }

    /// Forgets the take-over (the node deactivated): a human must publish again after it
    /// comes back. Returns the steps of the take-over it ended, if one was in progress.
    pub fn reset(&mut self) -> Option<u64> {
        self.latest = None;
        self.takeover.take()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use egtqc_core::env::GoalRewardKind;
    use egtqc_core::rng::Rng;
    use egtqc_core::{Learner, LearnerConfig};

    fn snapshot(version: u64) -> Arc<Snapshot> {
        let config = LearnerConfig {
            actor_hidden: vec![4],
            critic_hidden: vec![4],
            critics: 2,
            atoms: 3,
            drop_per_net: 1,
            ..LearnerConfig::default()
        };
        let mut rng = Rng::seed_from_u64(1);
        let learner = Learner::new(config, 2, 1, &mut rng).unwrap();
        Arc::new(Snapshot::of(&learner, version))
    }

    fn step(episode: u32, step: u32, reward: f64, end: bool) -> Observation {
        Observation {
            observation: vec![0.0, 0.0],
            reward,
            truncated: end,
            episode,
            step,
            ..Observation::default()
        }
    }

    fn scored(ret: f64, s: &Arc<Snapshot>) -> Episode {
        Episode {
            ret,
            success: None,
            snapshot: Arc::clone(s),
        }
    }

    #[test]
    fn episodes_are_scored_from_step_zero_to_their_end_without_gaps() {
        let s = snapshot(1);
        let mut t = EpisodeTracker::new(None);
        assert!(t.observe(&step(0, 0, 0.0, false), &s).is_none());
        assert!(t.observe(&step(0, 1, -1.0, false), &s).is_none());
        let e = t.observe(&step(0, 2, -2.5, true), &s).unwrap();
        assert_eq!((e.ret, e.success, e.score()), (-3.5, None, -3.5));
        // A gap, or joining midway: not scored.
        t.observe(&step(1, 0, 0.0, false), &s);
        t.observe(&step(1, 2, -1.0, false), &s);
        assert!(t.observe(&step(1, 3, -1.0, true), &s).is_none());
        assert!(t.observe(&step(2, 5, -1.0, true), &s).is_none());
        // Forgotten (a rollback): not scored either.
        t.observe(&step(3, 0, 0.0, false), &s);
        t.forget();
        assert!(t.observe(&step(3, 1, -1.0, true), &s).is_none());
    }

    #[test]
    fn goal_episodes_score_their_last_success_and_credit_the_first_weights() {
        let rule = GoalRule {
            goal_dim: 1,
            distance_threshold: 0.05,
            reward: GoalRewardKind::Sparse,
        };
        let (v1, v2) = (snapshot(1), snapshot(2));
        let mut t = EpisodeTracker::new(Some(rule));
        t.observe(&step(0, 0, 0.0, false), &v1);
        let mut last = step(0, 1, 0.0, true);
        last.achieved_goal = vec![0.5];
        last.desired_goal = vec![0.52];
        let e = t.observe(&last, &v2).unwrap();
        assert_eq!(
            (e.success, e.score(), e.snapshot.version),
            (Some(true), 1.0, 1)
        );
        t.observe(&step(1, 0, 0.0, false), &v2);
        last.episode = 1;
        last.desired_goal = vec![0.6];
        assert_eq!(t.observe(&last, &v2).unwrap().score(), 0.0);
    }

    #[test]
    fn the_threshold_reads_the_same_way_for_negative_returns() {
        assert_eq!(threshold(0.9, 0.8), 0.9 * 0.8);
        assert!((threshold(-150.0, 0.8) - -180.0).abs() < 1e-9);
        assert_eq!(threshold(0.0, 0.8), 0.0);
        assert_eq!(threshold(-150.0, 1.0), -150.0);
    }

    #[test]
    fn a_worse_policy_is_rolled_back_to_the_best_and_the_best_is_remeasured() {
        let (v1, v2) = (snapshot(1), snapshot(2));
        let mut m = RollbackMonitor::default();
        let record = |m: &mut RollbackMonitor, ret: f64, s: &Arc<Snapshot>| {
            m.record(scored(ret, s), s, 3, 0.8, true)
        };
        assert_eq!(record(&mut m, 10.0, &v1), Verdict::Filling);
        assert_eq!(record(&mut m, 10.0, &v1), Verdict::Filling);
        assert_eq!(record(&mut m, 10.0, &v1), Verdict::NewBest);
        assert_eq!(m.best().unwrap().snapshot.version, 1);
        // Version 2 is worse: 10, 10, 5 (mean 8.33 ≥ 8) keeps, 10, 5, 5 (6.67) rolls back.
        assert_eq!(record(&mut m, 5.0, &v2), Verdict::Keep);
        let Verdict::RollBack { mean, threshold } = record(&mut m, 5.0, &v2) else {
            panic!("no rollback")
        };
        assert!((mean - 20.0 / 3.0).abs() < 1e-12 && (threshold - 8.0).abs() < 1e-12);
        m.rolled_back();
        assert_eq!((m.window_episodes(), m.current_mean(3)), (0, None));
        // The best weights serve again, in a world where they earn less: re-measured once,
        // then judged against their new mean.
        for _ in 0..2 {
            assert_eq!(record(&mut m, 6.0, &v1), Verdict::Filling);
        }
        assert_eq!(record(&mut m, 6.0, &v1), Verdict::Remeasured { mean: 6.0 });
        assert_eq!(record(&mut m, 6.0, &v1), Verdict::Keep);
        assert_eq!(m.episodes(), 9);
    }

    #[test]
    fn rollbacks_need_the_switch_and_other_weights() {
        let (v1, v2) = (snapshot(1), snapshot(2));
        let mut m = RollbackMonitor::default();
        for _ in 0..2 {
            m.record(scored(-100.0, &v1), &v1, 2, 0.8, false);
        }
        assert_eq!(m.best().unwrap().mean, -100.0);
        // −130 < −120: below the rule, but rollbacks are off.
        for _ in 0..2 {
            assert_eq!(
                m.record(scored(-130.0, &v2), &v2, 2, 0.8, false),
                Verdict::Keep
            );
        }
        // The best weights still serving: re-measured, not rolled back to themselves.
        assert_eq!(
            m.record(scored(-130.0, &v1), &v1, 2, 0.8, true),
            Verdict::Remeasured { mean: -130.0 }
        );
        // Improvement moves the best to the newest episode's weights.
        m.record(scored(0.0, &v2), &v2, 2, 0.8, true);
        assert_eq!(
            m.record(scored(0.0, &v2), &v2, 2, 0.8, true),
            Verdict::NewBest
        );
        assert_eq!(m.best().unwrap().snapshot.version, 2);
    }

    #[test]
    fn the_rate_limit_bounds_each_component_and_can_be_off() {
        let mut a = [1.0, -1.0, 0.05];
        limit_rate(&mut a, &[0.0, 0.0, 0.0], 0.1);
        assert_eq!(a, [0.1, -0.1, 0.05]);
        let mut b = [1.0];
        limit_rate(&mut b, &[0.0], 0.0);
        assert_eq!(b, [1.0], "0 is off");
        limit_rate(&mut b, &[0.0, 0.0], 0.1);
        assert_eq!(b, [1.0], "another length is left alone");
    }

    #[test]
    fn the_low_pass_weighs_the_previous_command_and_zero_is_off() {
        let mut a = [1.0, -1.0];
        low_pass(&mut a, &[0.0, 1.0], 0.75);
        assert_eq!(a, [0.25, 0.5]);
        // A step response: 1 − aⁿ after n steps.
        let mut u = [0.0];
        for _ in 0..3 {
            let mut x = [1.0];
            low_pass(&mut x, &u, 0.5);
            u = x;
        }
        assert_eq!(u, [0.875]);
        // Off: every value, −0.0 and NaN included, passes bit for bit.
        let mut b = [-0.0, f64::NAN, 0.3];
        low_pass(&mut b, &[1.0, 1.0, 1.0], 0.0);
        assert!(b[0].to_bits() == (-0.0f64).to_bits() && b[1].is_nan() && b[2] == 0.3);
        let mut c = [1.0];
        low_pass(&mut c, &[0.0, 0.0], 0.5);
        assert_eq!(c, [1.0], "another length is left alone");
    }

    #[test]
    fn an_intervention_commands_while_fresh_and_times_out() {
        let t0 = Instant::now();
        let timeout = Duration::from_millis(500);
        let mut h = Intervention::default();
        assert!(!h.active() && h.command().is_none() && h.expire(t0, timeout).is_none());
        assert_eq!(h.receive(t0, &[0.5, -0.5], 2), Ok(Some(TakeOver::Started)));
        assert_eq!(h.receive(t0, &[0.4, -0.4], 2), Ok(None), "one take-over");
        let t1 = t0 + Duration::from_millis(400);
        assert_eq!(h.expire(t1, timeout), None);
        assert_eq!(h.command(), Some(vec![0.4, -0.4]));
        assert_eq!(
            h.command(),
            Some(vec![0.4, -0.4]),
            "held until it times out"
        );
        let t2 = t0 + Duration::from_millis(501);
        assert_eq!(h.expire(t2, timeout), Some(TakeOver::Ended { steps: 2 }));
        assert!(!h.active() && h.command().is_none());
        // A new message starts a new take-over; a reset ends it silently.
        assert_eq!(h.receive(t2, &[0.0, 0.0], 2), Ok(Some(TakeOver::Started)));
        assert_eq!(h.command(), Some(vec![0.0, 0.0]));
        assert_eq!(h.reset(), Some(1));
        assert!(h.command().is_none() && h.reset().is_none());
    }

    #[test]
    fn malformed_interventions_are_refused_and_keep_the_age_of_the_last_good_one() {
        let t0 = Instant::now();
        let timeout = Duration::from_millis(500);
        let mut h = Intervention::default();
        assert_eq!(
            h.receive(t0, &[0.5], 2),
            Err(InterventionError::Length {
                got: 1,
                expected: 2
            })
        );
        assert!(h.receive(t0, &[], 2).is_err());
        let e = h.receive(t0, &[0.5, f64::NAN], 2).unwrap_err();
        assert!(
            matches!(e, InterventionError::NotFinite { index: 1, .. }),
            "{e}"
        );
        assert!(h.receive(t0, &[f64::INFINITY, 0.0], 2).is_err());
        assert!(!h.active(), "refused messages start nothing");
        h.receive(t0, &[0.1, 0.2], 2).unwrap();
        let t1 = t0 + Duration::from_millis(300);
        assert!(h.receive(t1, &[f64::NAN, 0.0], 2).is_err());
        assert_eq!(h.command(), Some(vec![0.1, 0.2]));
        // The garbled stream times out from the last good message.
        let t2 = t0 + Duration::from_millis(600);
        assert_eq!(h.expire(t2, timeout), Some(TakeOver::Ended { steps: 1 }));
    }
}
