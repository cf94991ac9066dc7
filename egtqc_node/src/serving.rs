//! The node without I/O: what `egtqc_policy` does with each observation, `get_action`
//! request, parameter change, learner event and clock tick, as a state machine ([`Serving`]).
//! It returns what to publish and what to hand the learner ([`Output`]); the DDS shell in
//! [`crate::node`] only moves messages between it, DDS and the learner thread, so everything
//! here is tested without DDS.
//!
//! Safety while learning lives here too (the rules are in [`crate::safety`]): every
//! observation feeds the episode scores, a rollback swaps the best snapshot back in and tells
//! the learner ([`Output::RollBack`]), commands go through the low-pass filter, the bounds and
//! the action-rate limit (in that order, see [`crate::safety`]), and rollbacks and pauses are
//! events: counted in `~/status`, named in the next `/diagnostics` message, which is published
//! at once (and so recorded in the bag).
//!
//! **A human can take over** through `~/intervention` ([`Serving::intervention`]): while its
//! latest message is younger than `intervention_timeout`, each control step is commanded with
//! the human's action instead of the policy's (through the same filter, bounds and rate
//! limit, so the hand-over is as smooth and as bounded as the rest). Those steps are counted
//! (`interventions`), the start and end of a take-over are `/diagnostics` events, and the
//! transitions are stored as usual: they learn the applied action the robot reports, which is
//! the human's. Malformed messages are refused and counted (`rejected_interventions`).
//!
//! **When the robot side goes silent** (sim_bridge killed, a robot driver restarting) the
//! watchdog commands zeros once per `watchdog_timeout` and, on the first of a stale period
//! after observations had come, cuts the episode in progress (one [`Event::Gap`] for the
//! learner, and the episode's score is dropped: no transition and no score spans the
//! silence, however the numbers after it line up), and pauses learning (an
//! [`Output::Switches`] with `learning` off: nothing new comes to learn from, and what was
//! owed is dropped rather than run on the eve of a restart). The first observation after it
//! resumes learning by itself, as the `learning` parameter says. Both are `/diagnostics`
//! events; `observations_stale` says which holds now. The parameter, and `~/status`'s
//! `learning`, are not changed by it.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use egtqc_core::env::GoalRule;
use egtqc_core::replay::RecentMix;
use egtqc_core::rng::Rng;
use egtqc_msgs::{
    DiagnosticArray, DiagnosticLevel, Float64MultiArray, GetActionRequest, GetActionResponse,
    Header, KeyValue, LearnerStatus, Observation, Time, TriggerResponse,
};
use egtqc_robot::policy_steps::RobotStep;
use egtqc_ros::params::{self, TypedParams};
use egtqc_ros::{diagnostics, Throttle};
use ros2_client::ParameterValue;

use crate::online::LearnerStats;
use crate::params::{PolicyParams, RECENT_MIX_HER};
use crate::policy::{Policy, Snapshot};
use crate::policy_steps::PolicyStream;
use crate::safety::{self, EpisodeTracker, Intervention, RollbackMonitor, TakeOver, Verdict};
use crate::transitions::{Event, ObservationError, TransitionBuilder};

/// Period of `~/status`.
pub const STATUS_PERIOD: Duration = Duration::from_millis(500);
/// Period of `/diagnostics`.
pub const DIAGNOSTICS_PERIOD: Duration = Duration::from_secs(1);

/// Something the shell must do.
#[derive(Clone, Debug, PartialEq)]
pub enum Output {
    /// The policy's command, on `/sim_bridge/commands`; report successful publishes with
    /// [`Serving::commands_published`].
    Command(Float64MultiArray),
    /// The watchdog's zero command, on `/sim_bridge/commands` (not counted as a command).
    SafeCommand(Float64MultiArray),
    /// `~/status`.
    Status(LearnerStatus),
    /// `/diagnostics`.
    Diagnostics(DiagnosticArray),
    /// An observation's meaning for the replay buffer, for the learner thread.
    Learn(Event),
    /// The learner's switches changed (`learning`, `updates_per_step`, `adaptive_updates`).
    Switches {
        /// Whether updates run.
        learning: bool,
        /// Updates per stored transition.
        updates_per_step: u64,
        /// Whether idle time goes into extra updates.
        adaptive: bool,
    },
    /// The node rolled back: the learner must continue from these weights.
    RollBack(RollbackOrder),
    /// `recent_fraction` / `recent_window` changed: the learner's minibatch mix from now on.
    RecentMix(Option<RecentMix>),
    /// `freeze_normalization` changed: whether the learner's input statistics stay as they
    /// are from the next stored transition on (inputs are normalized with them either way).
    FreezeNormalization(bool),
}

/// The weights a rollback returned to, for the learner thread.
#[derive(Clone)]
pub struct RollbackOrder {
    /// The best snapshot, now serving again.
    pub snapshot: Arc<Snapshot>,
    /// Rollbacks so far, this one included: the learner's snapshots carry it from now on.
    pub epoch: u64,
}

impl PartialEq for RollbackOrder {
    fn eq(&self, other: &Self) -> bool {
        Arc::ptr_eq(&self.snapshot, &other.snapshot) && self.epoch == other.epoch
    }
}

impl std::fmt::Debug for RollbackOrder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RollbackOrder")
            .field("version", &self.snapshot.version)
            .field("epoch", &self.epoch)
            .finish()
    }
}

/// Counts of what the node saw and did: the run summary's type, so the summary embeds
/// them as they are (see [`crate::summary`]).
pub use egtqc_summary::Counters;

/// Something a person next to the robot should hear about: in `/diagnostics` at once.
#[derive(Clone, Debug, PartialEq)]
struct Notice {
    level: DiagnosticLevel,
    text: String,
    /// Not published yet.
    pending: bool,
}

/// The watchdog: no fresh observation for `watchdog_timeout` → zeros, repeated each timeout.
#[derive(Debug)]
struct Watchdog {
    started: Instant,
    last_observation: Option<Instant>,
    last_command: Instant,
    stale: bool,
}

impl Watchdog {
    fn new(now: Instant) -> Self {
        Self {
            started: now,
            last_observation: None,
            last_command: now,
            stale: false,
        }
    }

    fn observed(&mut self, now: Instant) {
        self.last_observation = Some(now);
        self.stale = false;
    }

    /// `Some(silence)` when a zero command is due now; `silence` is how long no observation
    /// came. `became_stale` tells whether this is the first of a stale period.
    fn check(&mut self, now: Instant, timeout: Duration) -> Option<(Duration, bool)> {
        let silence = now.duration_since(self.last_observation.unwrap_or(self.started));
        if silence <= timeout || now.duration_since(self.last_command) <= timeout {
            return None;
        }
        let became_stale = !self.stale;
        self.stale = true;
        self.last_command = now;
        Some((silence, became_stale))
    }
}

/// What [`Serving::new`] needs.
pub struct ServingConfig {
    /// Task name (diagnostics, hardware id).
    pub task: String,
    /// The served policy.
    pub policy: Policy,
    /// Pairs observations into transitions.
    pub transitions: TransitionBuilder,
    /// The robot's steps as the policy's (a checkpoint trained with the time feature or
    /// action repeat), else `None`: the robot's observations are the policy's.
    pub policy_steps: Option<PolicyStream>,
    /// The goal rule of a goal task (episodes are then scored by success), else `None`.
    pub goal: Option<GoalRule>,
    /// The parameters at start.
    pub params: PolicyParams,
    /// The served checkpoint (default save folder).
    pub checkpoint: PathBuf,
    /// Seed of action sampling.
    pub seed: u64,
    /// Answer the observation that ends an episode too: a robot of a robot file resets
    /// itself after its last command and shows no reset observation of its own, so the
    /// last observation it shows ([`crate::robot`]) still needs a command. sim_bridge's own
    /// interface publishes the reset observation at once and waits for the command on that.
    pub answers_episode_ends: bool,
}

/// `egtqc_policy` as a state machine (see the module docs).
pub struct Serving {
    task: String,
    policy: Policy,
    transitions: TransitionBuilder,
    policy_steps: Option<PolicyStream>,
    episodes: EpisodeTracker,
    monitor: RollbackMonitor,
    params: PolicyParams,
    checkpoint: PathBuf,
    rng: Rng,
    counters: Counters,
    watchdog: Watchdog,
    next_status: Instant,
    next_diagnostics: Instant,
    warn: Throttle,
    zero: Vec<f64>,
    /// The last command sent (zeros before the first): what the rate limit moves from, and
    /// what the low-pass filter weighs in.
    last_command: Vec<f64>,
    /// Whether the low-pass filter weighs `last_command` in: not for an episode's first
    /// command (the robot was reset, the last episode's command says nothing of this one's).
    filter_primed: bool,
    /// A human's take-over through `~/intervention`.
    intervention: Intervention,
    notice: Option<Notice>,
    /// Commanding and learning (lifecycle `active`); otherwise observations and ticks are
    /// ignored and `get_action` is refused.
    active: bool,
    out: Vec<Output>,
    /// Goal task (hindsight replay): `recent_fraction` must stay 0.
    goal_task: bool,
    /// Learning is paused because observations stopped coming: when the last one came.
    stalled: Option<Instant>,
    /// See [`ServingConfig::answers_episode_ends`].
    answers_episode_ends: bool,
}

impl Serving {
    /// Starts serving at `now`: the first status is due at once, the first diagnostics one
    /// period later, the watchdog counts from now.
    pub fn new(config: ServingConfig, now: Instant) -> Self {
        let zero = vec![0.0; config.policy.spec().act_dim()];
        let goal_task = config.goal.is_some();
        Self {
            goal_task,
            answers_episode_ends: config.answers_episode_ends,
            task: config.task,
            policy: config.policy,
            transitions: config.transitions,
            policy_steps: config.policy_steps,
            episodes: EpisodeTracker::new(config.goal),
            monitor: RollbackMonitor::default(),
            params: config.params,
            checkpoint: config.checkpoint,
            rng: Rng::seed_from_u64(config.seed),
            counters: Counters::default(),
            watchdog: Watchdog::new(now),
            next_status: now,
            next_diagnostics: now + DIAGNOSTICS_PERIOD,
            warn: Throttle::new(Duration::from_secs(1)),
            last_command: zero.clone(),
            filter_primed: false,
            intervention: Intervention::default(),
            zero,
            notice: None,
            active: true,
            out: Vec::new(),
            stalled: None,
        }
    }

    /// As built by [`Serving::new`], but inactive (lifecycle `inactive`, after `configure`):
    /// nothing is commanded or learned until [`Serving::activate`].
    pub fn inactive(mut self) -> Self {
        self.active = false;
        self
    }

    /// Whether it commands and learns.
    pub fn is_active(&self) -> bool {
        self.active
    }

    /// Starts commanding at `now` (lifecycle `activate`): the watchdog counts from now, the
    /// status is due at once, and learning follows the `learning` parameter again.
    pub fn activate(&mut self, now: Instant) {
        self.active = true;
        self.watchdog = Watchdog::new(now);
        self.next_status = now;
        self.next_diagnostics = now + DIAGNOSTICS_PERIOD;
        self.push_switches();
    }

    /// Stops commanding (lifecycle `deactivate`): one zero command goes out so the robot
    /// holds still, learning pauses, and the episode in progress is forgotten (what the node
    /// sees after the pause does not continue it).
    pub fn deactivate(&mut self) {
        self.active = false;
        self.stalled = None;
        self.transitions.forget();
        if let Some(p) = &mut self.policy_steps {
            p.forget();
        }
        self.episodes.forget();
        self.last_command.clone_from(&self.zero);
        self.filter_primed = false;
        if let Some(steps) = self.intervention.reset() {
            tracing::info!("take-over of {steps} steps ended: the node is inactive");
        }
        self.out
            .push(Output::SafeCommand(Float64MultiArray::from_vec(
                self.zero.clone(),
            )));
        self.push_switches();
    }

    /// The learner's switches as they apply now: no learning while inactive, nor while the
    /// observations are stale.
    fn push_switches(&mut self) {
        let p = &self.params;
        self.out.push(Output::Switches {
            learning: p.learning && self.active && self.stalled.is_none(),
            updates_per_step: p.updates_per_step,
            adaptive: p.adaptive_updates,
        });
    }

    /// What to do, in order, since the last call.
    pub fn drain(&mut self) -> std::vec::Drain<'_, Output> {
        self.out.drain(..)
    }

    /// The current parameters.
    pub fn params(&self) -> &PolicyParams {
        &self.params
    }

    /// The counts so far.
    pub fn counters(&self) -> Counters {
        self.counters
    }

    /// Version of the weights in use.
    pub fn policy_version(&self) -> u64 {
        self.policy.version()
    }

    /// An observation arrived at `now`: hand its transition to the learner and, unless it
    /// ends an episode, answer with a command.
    pub fn observation(&mut self, now: Instant, msg: &Observation) {
        if !self.active {
            return;
        }
        self.counters.observations += 1;
        self.watchdog.observed(now);
        if let Some(last) = self.stalled.take() {
            self.observations_returned(now.duration_since(last));
        }
        let policy_step;
        let msg = match self.policy_steps.as_mut().map(|p| p.observe(msg)) {
            None => msg,
            Some(Err(e)) => return self.reject(now, &e),
            Some(Ok(RobotStep::Hold)) => {
                let command = self.held_command(now);
                self.out.push(Output::Command(command));
                return;
            }
            Some(Ok(RobotStep::Policy { msg, broken })) => {
                if broken && self.transitions.interrupt() {
                    self.episodes.forget();
                    self.out.push(Output::Learn(Event::Gap));
                }
                policy_step = msg;
                &policy_step
            }
        };
        match self.transitions.observe(msg) {
            Ok(event) => self.out.push(Output::Learn(event)),
            Err(e) => return self.reject(now, &e),
        }
        self.score(msg);
        if msg.step == 0 {
            self.filter_primed = false;
        }
        if (msg.terminated || msg.truncated) && !self.answers_episode_ends {
            return;
        }
        if let Some(action) = self.action_for(now, msg) {
            let command = Float64MultiArray::from_vec(self.limit(action));
            self.out.push(Output::Command(command));
        }
    }

    /// The command inside a block of repeated actions: the one in force again, but a human's
    /// take-over acts at once, not at the policy's next decision (a block it changed is
    /// learned as a gap).
    fn held_command(&mut self, now: Instant) -> Float64MultiArray {
        self.expire_intervention(now);
        let command = match self.intervention.command() {
            Some(action) => {
                self.counters.interventions += 1;
                self.limit(action)
            }
            None => self.last_command.clone(),
        };
        Float64MultiArray::from_vec(command)
    }

    /// An observation that does not fit the task: counted and logged (throttled), its
    /// episode's score forgotten, no command.
    fn reject(&mut self, now: Instant, e: &ObservationError) {
        self.episodes.forget();
        self.counters.rejected_observations += 1;
        if let Some(k) = self.warn.allow(now) {
            tracing::warn!(
                "rejected observation ({k} more suppressed): {}",
                egtqc_ros::with_causes(e)
            );
        }
    }

    /// The first observation after a stale period that paused learning: learning resumes
    /// (as the `learning` parameter says), as an event.
    fn observations_returned(&mut self, silence: Duration) {
        if self.params.learning {
            self.push_switches();
        }
        let text = format!(
            "observations are back after {:.2} s without: {}",
            silence.as_secs_f64(),
            if self.params.learning {
                "learning resumed"
            } else {
                "learning stays paused (parameter)"
            }
        );
        tracing::info!("{text}");
        self.notify(DiagnosticLevel::Ok, text);
    }

    /// The first zero command of a stale period: the episode in progress is cut (one gap for
    /// the learner) and, if observations had come, learning pauses until they come back.
    fn went_stale(&mut self, silence: Duration) {
        let mut text = format!(
            "no observation for {:.2} s: commanding zeros",
            silence.as_secs_f64()
        );
        if let Some(p) = &mut self.policy_steps {
            p.forget();
        }
        if self.transitions.interrupt() {
            self.episodes.forget();
            self.out.push(Output::Learn(Event::Gap));
            text.push_str("; the episode in progress is cut");
        }
        let Some(last) = self.watchdog.last_observation else {
            // None ever came: nothing was learned from, nothing to pause or announce.
            tracing::warn!("{text}");
            return;
        };
        self.stalled = Some(last);
        if self.params.learning {
            self.push_switches();
            text.push_str("; learning paused until observations come back");
        }
        tracing::warn!("{text}");
        self.notify(DiagnosticLevel::Warn, text);
    }

    /// This control step's action before the filter and limits: a fresh intervention's (the
    /// policy is then not asked, so its sampling draws nothing), else the policy's.
    fn action_for(&mut self, now: Instant, msg: &Observation) -> Option<Vec<f64>> {
        self.expire_intervention(now);
        if let Some(action) = self.intervention.command() {
            self.counters.interventions += 1;
            return Some(action);
        }
        let deterministic = self.params.deterministic;
        match self.policy.decide(
            &msg.observation,
            &msg.desired_goal,
            deterministic,
            &mut self.rng,
        ) {
            Ok(d) => Some(d.action),
            Err(e) => {
                if let Some(k) = self.warn.allow(now) {
                    tracing::warn!(
                        "no action for observation ({k} more suppressed): {}",
                        egtqc_ros::with_causes(&e)
                    );
                }
                None
            }
        }
    }

    /// An `~/intervention` message arrived at `now` (action in task units). Returns whether
    /// it was taken (the shell records those in the bag); a malformed one is refused and
    /// counted, and changes nothing. Ignored while inactive.
    pub fn intervention(&mut self, now: Instant, msg: &Float64MultiArray) -> bool {
        if !self.active {
            return false;
        }
        match self.intervention.receive(now, &msg.data, self.zero.len()) {
            Ok(started) => {
                if let Some(TakeOver::Started) = started {
                    let text = "a human took over the commands (~/intervention)".to_string();
                    tracing::info!("{text}");
                    self.notify(DiagnosticLevel::Ok, text);
                }
                true
            }
            Err(e) => {
                self.counters.rejected_interventions += 1;
                if let Some(k) = self.warn.allow(now) {
                    tracing::warn!("refused intervention ({k} more suppressed): {e}");
                }
                false
            }
        }
    }

    /// A message on `~/intervention` that did not deserialise: refused and counted.
    pub fn undecodable_intervention(&mut self, now: Instant, error: &dyn std::fmt::Debug) {
        self.refuse_intervention(now, &format!("undecodable: {error:?}"));
    }

    /// A take-over message refused before it became an action (a gamepad message the robot
    /// file's mapping cannot read, say): counted with the others, logged (rate-limited).
    pub fn refuse_intervention(&mut self, now: Instant, why: &dyn std::fmt::Display) {
        if !self.active {
            return;
        }
        self.counters.rejected_interventions += 1;
        if let Some(k) = self.warn.allow(now) {
            tracing::warn!("refused intervention ({k} more suppressed): {why}");
        }
    }

    /// Ends a take-over whose latest message timed out at `now`, as an event.
    fn expire_intervention(&mut self, now: Instant) {
        let timeout = self.params.intervention_timeout;
        if let Some(TakeOver::Ended { steps }) = self.intervention.expire(now, timeout) {
            let text = format!(
                "the policy commands again: the take-over ended after {steps} steps (no \
                 intervention for {:.2} s)",
                timeout.as_secs_f64()
            );
            tracing::info!("{text}");
            self.notify(DiagnosticLevel::Ok, text);
        }
    }

    /// Filters `action` (`action_filter`, from the last command, except for an episode's first
    /// command), clips it, then moves it at most `max_action_rate` from the last command; the
    /// bounds win where both cannot hold (bounds changed since the last command). With
    /// `action_filter` 0 nothing is computed for the filter: the commands are bit for bit
    /// what they were without it.
    fn limit(&mut self, mut action: Vec<f64>) -> Vec<f64> {
        if self.filter_primed {
            safety::low_pass(&mut action, &self.last_command, self.params.action_filter);
        }
        self.filter_primed = true;
        let mut action = self.params.clip(action);
        if self.params.max_action_rate > 0.0 {
            let before = action.clone();
            safety::limit_rate(&mut action, &self.last_command, self.params.max_action_rate);
            action = self.params.clip(action);
            self.counters.rate_limited += u64::from(action != before);
        }
        self.last_command.clone_from(&action);
        action
    }

    /// Scores the episode `msg` may end and acts on the verdict.
    fn score(&mut self, msg: &Observation) {
        let Some(episode) = self.episodes.observe(msg, self.policy.snapshot()) else {
            return;
        };
        let p = &self.params;
        let verdict = self.monitor.record(
            episode,
            self.policy.snapshot(),
            p.rollback_window,
            p.rollback_fraction,
            p.rollback,
        );
        match verdict {
            Verdict::RollBack { mean, threshold } => self.roll_back(mean, threshold),
            Verdict::NewBest => {
                if let Some(best) = self.monitor.best() {
                    tracing::debug!(
                        "best policy: version {} (mean {:.4})",
                        best.snapshot.version,
                        best.mean
                    );
                }
            }
            Verdict::Remeasured { mean } => {
                tracing::info!("the best policy's mean is re-measured at {mean:.4}");
            }
            Verdict::Filling | Verdict::Keep => {}
        }
    }

    /// Serves the best snapshot again and tells the learner to continue from it.
    fn roll_back(&mut self, mean: f64, threshold: f64) {
        let Some(best) = self.monitor.best().cloned() else {
            return;
        };
        self.counters.rollbacks += 1;
        let from = self.policy.version();
        self.policy.swap_shared(Arc::clone(&best.snapshot));
        self.episodes.forget();
        self.monitor.rolled_back();
        let text = format!(
            "rolled back from policy version {from} to version {}: mean {mean:.4} of the last \
             {} episodes < {threshold:.4} (rollback_fraction {} of the best's {:.4})",
            best.snapshot.version,
            self.params.rollback_window,
            self.params.rollback_fraction,
            best.mean,
        );
        tracing::warn!("{text}");
        self.notify(DiagnosticLevel::Warn, text);
        self.out.push(Output::RollBack(RollbackOrder {
            snapshot: best.snapshot,
            epoch: self.counters.rollbacks,
        }));
    }

    /// Queues an event for the next `/diagnostics` (joined to one not published yet).
    fn notify(&mut self, level: DiagnosticLevel, text: String) {
        let notice = match self.notice.take() {
            Some(n) if n.pending => Notice {
                level: n.level.max(level),
                text: format!("{}; {text}", n.text),
                pending: true,
            },
            _ => Notice {
                level,
                text,
                pending: true,
            },
        };
        self.notice = Some(notice);
    }

    /// A message on the observation topic that did not deserialise.
    pub fn undecodable_observation(&mut self, now: Instant, error: &dyn std::fmt::Debug) {
        self.episodes.forget();
        self.counters.rejected_observations += 1;
        if let Some(k) = self.warn.allow(now) {
            tracing::warn!("undecodable observation ({k} more suppressed): {error:?}");
        }
    }

    /// `n` [`Output::Command`]s went out.
    pub fn commands_published(&mut self, n: u64) {
        self.counters.commands += n;
    }

    /// `n` [`Output::SafeCommand`]s went out.
    pub fn safe_commands_published(&mut self, n: u64) {
        self.counters.safe_commands += n;
    }

    /// Answers a `get_action` request.
    pub fn get_action(&mut self, req: &GetActionRequest) -> GetActionResponse {
        if !self.active {
            return GetActionResponse::rejected(
                "egtqc_policy is inactive (lifecycle): activate it to get actions",
                self.policy.version(),
            );
        }
        self.counters.requests += 1;
        match self.policy.decide(
            &req.observation,
            &req.desired_goal,
            req.deterministic,
            &mut self.rng,
        ) {
            Ok(d) => GetActionResponse {
                success: true,
                message: String::new(),
                action: self.params.clip(d.action),
                return_mean: d.return_mean,
                return_std: d.return_std,
                return_atoms: d.atoms,
                policy_version: d.version,
            },
            Err(e) => {
                self.counters.rejected_requests += 1;
                GetActionResponse::rejected(egtqc_ros::with_causes(&e), self.policy.version())
            }
        }
    }

    /// A parameter changed (already validated by the node's declarations).
    ///
    /// # Errors
    /// The value does not fit [`PolicyParams`]; the parameters are then unchanged.
    pub fn set_parameter(&mut self, name: &str, value: &ParameterValue) -> Result<(), String> {
        let p = &self.params;
        let before = (p.learning, p.updates_per_step, p.adaptive_updates);
        let (mix_before, frozen_before) = (p.recent_mix(), p.freeze_normalization);
        if name == "recent_fraction"
            && self.goal_task
            && params::as_f64(value).is_ok_and(|f| f != 0.0)
        {
            return Err(RECENT_MIX_HER.into());
        }
        self.params.set(name, value)?;
        if self.params.recent_mix() != mix_before {
            self.out.push(Output::RecentMix(self.params.recent_mix()));
        }
        if self.params.freeze_normalization != frozen_before {
            self.out.push(Output::FreezeNormalization(
                self.params.freeze_normalization,
            ));
        }
        let p = &self.params;
        let after = (p.learning, p.updates_per_step, p.adaptive_updates);
        if after != before {
            self.push_switches();
        }
        if after.0 != before.0 {
            self.paused_or_resumed(after.0);
        }
        Ok(())
    }

    fn paused_or_resumed(&mut self, learning: bool) {
        let text = if learning && self.stalled.is_some() {
            "learning switched on: it resumes when observations come back".to_string()
        } else if learning {
            "learning resumed".to_string()
        } else {
            self.counters.pauses += 1;
            format!(
                "learning paused (pause {}): transitions are still stored",
                self.counters.pauses
            )
        };
        tracing::info!("{text}");
        self.notify(DiagnosticLevel::Ok, text);
    }

    /// The task served (what a fleet edge checks weights against).
    pub fn task(&self) -> &str {
        &self.task
    }

    /// The weights served now.
    pub fn served(&self) -> &Arc<Snapshot> {
        self.policy.snapshot()
    }

    /// Weights from a fleet learner: served at once, whatever this node's own rollbacks (an
    /// edge does not roll back; the learner decides for the fleet).
    pub fn fleet_weights(&mut self, snapshot: Snapshot) {
        let epoch = self.counters.rollbacks;
        self.policy.swap(snapshot.with_epoch(epoch));
    }

    /// The learner published new weights. Weights of an older rollback epoch were made from
    /// what the node has just rolled back from, and are dropped.
    pub fn new_weights(&mut self, snapshot: Snapshot) {
        if snapshot.epoch != self.counters.rollbacks {
            tracing::debug!(
                "dropped policy version {} of rollback epoch {}",
                snapshot.version,
                snapshot.epoch
            );
            return;
        }
        self.policy.swap(snapshot);
    }

    /// Time passed: the watchdog, `~/status` and `/diagnostics` when due, stamped with the
    /// wall clock. `stats` is asked for the learner's numbers only when a message needs them.
    pub fn tick(&mut self, now: Instant, stats: impl FnOnce() -> LearnerStats) {
        self.tick_at(now, Time::now(), stats);
    }

    /// [`Serving::tick`] on the node's clock: `now` for the periods and the watchdog, `stamp`
    /// for the messages (both simulated time under `use_sim_time`).
    pub fn tick_at(&mut self, now: Instant, stamp: Time, stats: impl FnOnce() -> LearnerStats) {
        if !self.active {
            return;
        }
        self.expire_intervention(now);
        if let Some((silence, became_stale)) =
            self.watchdog.check(now, self.params.watchdog_timeout)
        {
            if became_stale {
                self.counters.watchdog_events += 1;
                self.went_stale(silence);
            }
            let zero = Float64MultiArray::from_vec(self.zero.clone());
            // The robot holds zeros now: the rate limit ramps up from them.
            self.last_command.clone_from(&self.zero);
            self.out.push(Output::SafeCommand(zero));
        }
        if self.notice.as_ref().is_some_and(|n| n.pending) {
            // An event goes out at once, with the status that counts it.
            self.next_status = now;
            self.next_diagnostics = now;
        }
        if now < self.next_status && now < self.next_diagnostics {
            return;
        }
        let stats = stats();
        if now >= self.next_status {
            self.next_status = now + STATUS_PERIOD;
            let status = self.status(&stats, stamp);
            self.out.push(Output::Status(status));
        }
        if now >= self.next_diagnostics {
            self.next_diagnostics = now + DIAGNOSTICS_PERIOD;
            let array = self.diagnostics(&stats, stamp);
            if let Some(n) = &mut self.notice {
                n.pending = false;
            }
            self.out.push(Output::Diagnostics(array));
        }
    }

    fn status(&self, s: &LearnerStats, stamp: Time) -> LearnerStatus {
        LearnerStatus {
            header: Header::new(stamp, ""),
            gamma_h: s.gamma_h,
            gamma_velocity: s.gamma_velocity,
            j_alpha: s.j_alpha,
            alpha: s.alpha,
            entropy: s.entropy,
            critic_loss: s.critic_loss,
            actor_loss: s.actor_loss,
            updates: s.updates,
            buffer_size: s.buffer_size,
            policy_version: self.policy.version(),
            learning: self.params.learning,
            rollbacks: self.counters.rollbacks,
            best_policy_version: self.monitor.best().map_or(0, |b| b.snapshot.version),
            best_mean: self.monitor.best().map_or(0.0, |b| b.mean),
            current_mean: self
                .monitor
                .current_mean(self.params.rollback_window)
                .unwrap_or(0.0),
            window_episodes: self.monitor.window_episodes() as u64,
            episodes: self.monitor.episodes(),
            pauses: self.counters.pauses,
            update_backlog: s.update_backlog,
            skipped_updates: s.skipped_updates,
            dropped_transitions: s.dropped_transitions,
            updates_per_step_effective: s.updates_per_step_effective,
            interventions: self.counters.interventions,
            intervening: self.intervention.active(),
        }
    }

    /// The level and message of `/diagnostics`: a pending event first (at least at its own
    /// level), then the standing conditions.
    fn diagnostic_message(&self) -> (DiagnosticLevel, String) {
        let c = &self.counters;
        let (level, message) = if self.watchdog.stale && self.stalled.is_some() {
            (
                DiagnosticLevel::Warn,
                "observations are stale: commanding zeros, learning paused",
            )
        } else if self.watchdog.stale {
            (
                DiagnosticLevel::Warn,
                "observations are stale: commanding zeros",
            )
        } else if c.rejected_observations + c.rejected_requests + c.rejected_interventions > 0 {
            (
                DiagnosticLevel::Warn,
                "malformed observations, requests or interventions were rejected",
            )
        } else if self.intervention.active() {
            (
                DiagnosticLevel::Ok,
                "a human is commanding (~/intervention)",
            )
        } else {
            (DiagnosticLevel::Ok, "serving")
        };
        match &self.notice {
            Some(n) if n.pending => (level.max(n.level), n.text.clone()),
            _ => (level, message.to_string()),
        }
    }

    fn diagnostics(&self, s: &LearnerStats, stamp: Time) -> DiagnosticArray {
        let c = &self.counters;
        let (level, message) = self.diagnostic_message();
        let best = self.monitor.best();
        let mean = self.monitor.current_mean(self.params.rollback_window);
        let mut values = vec![
            KeyValue::new("task", &self.task),
            KeyValue::new("policy_version", self.policy.version()),
            KeyValue::new("observations", c.observations),
            KeyValue::new("rejected_observations", c.rejected_observations),
            KeyValue::new("commands", c.commands),
            KeyValue::new("safe_commands", c.safe_commands),
            KeyValue::new("requests", c.requests),
            KeyValue::new("rejected_requests", c.rejected_requests),
            KeyValue::new("watchdog_events", c.watchdog_events),
            KeyValue::new("observations_stale", self.watchdog.stale),
            KeyValue::new("updates", s.updates),
            KeyValue::new("buffer_size", s.buffer_size),
            KeyValue::new("dropped_transitions", s.dropped_transitions),
            KeyValue::new("skipped_updates", s.skipped_updates),
            KeyValue::new("stream_gaps", s.gaps),
            KeyValue::new("update_backlog", s.update_backlog),
            KeyValue::new("extra_updates", s.extra_updates),
            KeyValue::new(
                "updates_per_step_effective",
                format!("{:.3}", s.updates_per_step_effective),
            ),
            KeyValue::new("learning", self.params.learning),
            KeyValue::new("pauses", c.pauses),
            KeyValue::new("rollback", self.params.rollback),
            KeyValue::new("rollbacks", c.rollbacks),
            KeyValue::new("episodes", self.monitor.episodes()),
            KeyValue::new(
                "current_mean",
                mean.map_or("none".into(), |m| format!("{m:.4}")),
            ),
            KeyValue::new(
                "best_policy_version",
                best.map_or(0, |b| b.snapshot.version),
            ),
            KeyValue::new(
                "best_mean",
                best.map_or("none".into(), |b| format!("{:.4}", b.mean)),
            ),
            KeyValue::new("rate_limited_commands", c.rate_limited),
            KeyValue::new("action_filter", self.params.action_filter),
            KeyValue::new("intervening", self.intervention.active()),
            KeyValue::new("interventions", c.interventions),
            KeyValue::new("rejected_interventions", c.rejected_interventions),
            KeyValue::new(
                "last_event",
                self.notice.as_ref().map_or("none", |n| n.text.as_str()),
            ),
        ];
        values.extend(s.autosave_key_values());
        diagnostics::array_at(
            stamp,
            vec![diagnostics::status(
                level,
                "egtqc_policy: policy",
                message,
                &self.task,
                values,
            )],
        )
    }

    /// Where a `save_checkpoint` request saves now.
    pub fn save_dir(&self) -> PathBuf {
        self.params.save_dir(&self.checkpoint)
    }

    /// Where to save on a clean shutdown: `None` unless `save_on_exit` is set and the learner
    /// changed the weights (`updates` > 0).
    pub fn exit_save_dir(&self, updates: u64) -> Option<PathBuf> {
        (self.params.save_on_exit && updates > 0).then(|| self.save_dir())
    }

    /// The `save_checkpoint` reply for the learner's answer (`None`: the learner stopped
    /// before answering).
    pub fn save_reply(result: Option<Result<PathBuf, String>>) -> TriggerResponse {
        match result {
            Some(Ok(dir)) => TriggerResponse {
                success: true,
                message: format!("saved {}", dir.display()),
            },
            Some(Err(message)) => TriggerResponse {
                success: false,
                message,
            },
            None => TriggerResponse {
                success: false,
                message: "the learner stopped".into(),
            },
        }
    }

    /// The served checkpoint.
    pub fn checkpoint(&self) -> &Path {
        &self.checkpoint
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use egtqc_core::env::EnvSpec;
    use egtqc_core::{Learner, LearnerConfig};
    use egtqc_msgs::DiagnosticStatus;

    const TIMEOUT: Duration = Duration::from_millis(500);

    fn spec() -> EnvSpec {
        EnvSpec {
            name: "pendulum".into(),
            obs_dim: 3,
            action_low: vec![-2.0],
            action_high: vec![2.0],
            max_episode_steps: 200,
        }
    }

    fn learner() -> (Learner, LearnerConfig) {
        let config = LearnerConfig {
            actor_hidden: vec![16, 16],
            critic_hidden: vec![16, 16],
            critics: 2,
            atoms: 5,
            drop_per_net: 1,
            ..LearnerConfig::default()
        };
        let mut rng = Rng::seed_from_u64(3);
        (
            Learner::new(config.clone(), 3, 1, &mut rng).unwrap(),
            config,
        )
    }

    fn serving(t0: Instant) -> Serving {
        let (learner, config) = learner();
        let policy = Policy::new(Snapshot::of(&learner, 1), spec(), 0, config.kept_atoms());
        let decl = PolicyParams::declare("runs/x/checkpoint", &[-2.0], &[2.0]);
        Serving::new(
            ServingConfig {
                task: "pendulum".into(),
                policy,
                transitions: TransitionBuilder::new(spec(), 0),
                policy_steps: None,
                goal: None,
                params: PolicyParams::from_specs(&decl).unwrap(),
                checkpoint: PathBuf::from("runs/x/checkpoint"),
                seed: 0,
                answers_episode_ends: false,
            },
            t0,
        )
    }

    fn obs(step: u32, action: &[f64]) -> Observation {
        Observation {
            observation: vec![1.0, 0.0, 0.1 * f64::from(step)],
            applied_action: action.to_vec(),
            reward: -1.0,
            episode: 0,
            step,
            ..Observation::default()
        }
    }

    fn commands(out: &[Output]) -> Vec<&Float64MultiArray> {
        out.iter()
            .filter_map(|o| match o {
                Output::Command(c) => Some(c),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn observations_become_transitions_and_commands() {
        let t0 = Instant::now();
        let mut s = serving(t0);
        s.observation(t0, &obs(0, &[]));
        let out: Vec<Output> = s.drain().collect();
        assert_eq!(out[0], Output::Learn(Event::Start));
        assert_eq!(commands(&out).len(), 1);
        s.commands_published(1);
        s.observation(t0, &obs(1, &[0.5]));
        let out: Vec<Output> = s.drain().collect();
        assert!(matches!(&out[0], Output::Learn(Event::Transition(t)) if t.action == [0.25]));
        let c = commands(&out)[0];
        assert!(c.data.len() == 1 && c.data[0].abs() <= 2.0);
        // The last observation of an episode is stored but not answered.
        let mut last = obs(2, &[0.5]);
        last.truncated = true;
        s.observation(t0, &last);
        let out: Vec<Output> = s.drain().collect();
        assert!(commands(&out).is_empty() && matches!(out[0], Output::Learn(_)));
        assert_eq!((s.counters().observations, s.counters().commands), (3, 1));
        // A robot of a robot file resets by itself and needs that last command too.
        let mut robot = serving(t0);
        robot.answers_episode_ends = true;
        robot.observation(t0, &obs(0, &[]));
        robot.observation(t0, &obs(1, &[0.5]));
        robot.drain();
        robot.observation(t0, &last);
        let out: Vec<Output> = robot.drain().collect();
        assert!(matches!(&out[0], Output::Learn(Event::Transition(t)) if t.truncated));
        assert_eq!(commands(&out).len(), 1, "answered");
    }

    /// A checkpoint trained with the time feature and action repeat 2: the node answers the
    /// robot's first observation with the action `get_action` gives for it with the time
    /// left appended (what `egtqc eval` feeds the policy), commands it again on the next
    /// robot step, and learns one transition of the two steps, rewards summed.
    #[test]
    fn a_time_feature_and_action_repeat_policy_is_served_on_robot_steps() {
        use egtqc_core::env::TaskInterface;
        use egtqc_core::run_config::RunConfig;
        let run = "[train]\ntask = \"pendulum\"\nsteps = 10\ntime_feature = true\n\
                   action_repeat = 2\n";
        let train = RunConfig::parse(run, "t.toml").unwrap().train;
        let interface = TaskInterface {
            name: "pendulum".into(),
            obs_dim: 3,
            action_low: vec![-2.0],
            action_high: vec![2.0],
            max_episode_steps: 200,
            control_timestep: 0.1,
            goal: None,
        };
        let t0 = Instant::now();
        let mut s = serving(t0);
        s.policy_steps = PolicyStream::for_run(&interface, &train).unwrap();
        s.params.deterministic = true;
        let robot = |step: u32, action: &[f64]| Observation {
            observation: vec![1.0, 0.1 * f64::from(step)],
            ..obs(step, action)
        };
        let first = command_at(&mut s, t0, &robot(0, &[])).unwrap();
        let asked = s.get_action(&GetActionRequest {
            observation: vec![1.0, 0.0, 1.0],
            desired_goal: vec![],
            deterministic: true,
        });
        assert_eq!(
            first.to_bits(),
            asked.action[0].to_bits(),
            "time feature 1 appended"
        );
        s.observation(t0, &robot(1, &[first]));
        let out: Vec<Output> = s.drain().collect();
        assert_eq!(commands(&out).len(), 1);
        assert_eq!(commands(&out)[0].data[0].to_bits(), first.to_bits(), "held");
        assert!(
            !out.iter().any(|o| matches!(o, Output::Learn(_))),
            "nothing to learn"
        );
        s.observation(t0, &robot(2, &[first]));
        let out: Vec<Output> = s.drain().collect();
        let Some(Output::Learn(Event::Transition(t))) = out.first() else {
            panic!("{out:?}")
        };
        assert_eq!(t.obs, [1.0, 0.0, 1.0]);
        assert_eq!(t.next_obs, [1.0, 0.2, 1.0 - 1.0 / 200.0]);
        assert_eq!(t.reward, -2.0, "the two steps' rewards");
        assert_eq!(commands(&out).len(), 1, "a new decision");
        // A human's take-over is commanded at once, inside a block too.
        let second = commands(&out)[0].data[0];
        assert!(s.intervention(t0, &intervention(&[1.5])));
        assert_eq!(command_at(&mut s, t0, &robot(3, &[second])), Some(1.5));
        assert_eq!(s.counters().interventions, 1);
        // A robot observation of the policy's size is the wrong size for the robot.
        s.observation(t0, &obs(4, &[1.5]));
        assert_eq!(s.counters().rejected_observations, 1);
    }

    #[test]
    fn inactive_serving_neither_commands_nor_learns() {
        let t0 = Instant::now();
        let mut s = serving(t0).inactive();
        assert!(!s.is_active());
        s.observation(t0, &obs(0, &[]));
        s.tick(t0 + TIMEOUT * 4, LearnerStats::default);
        assert_eq!(s.drain().count(), 0, "no command, no watchdog, no status");
        let req = GetActionRequest {
            observation: vec![1.0, 0.0, 0.0],
            desired_goal: vec![],
            deterministic: true,
        };
        let r = s.get_action(&req);
        assert!(!r.success && r.message.contains("inactive"), "{r:?}");
        assert_eq!(s.counters(), Counters::default());

        // Activating switches learning on (as the parameter says) and serves.
        let t1 = t0 + TIMEOUT * 5;
        s.activate(t1);
        let on = Output::Switches {
            learning: true,
            updates_per_step: 1,
            adaptive: false,
        };
        assert_eq!(s.drain().collect::<Vec<_>>(), [on]);
        s.observation(t1, &obs(0, &[]));
        s.observation(t1, &obs(1, &[0.5]));
        let out: Vec<Output> = s.drain().collect();
        assert_eq!(commands(&out).len(), 2);
        assert!(s.get_action(&req).success);
        // Not stale: the watchdog counts from the activation.
        s.tick(t1, LearnerStats::default);
        assert!(!s.drain().any(|o| matches!(o, Output::SafeCommand(_))));

        // Deactivating: one zero command, learning off, then nothing.
        s.deactivate();
        let out: Vec<Output> = s.drain().collect();
        assert_eq!(
            out,
            [
                Output::SafeCommand(Float64MultiArray::from_vec(vec![0.0])),
                Output::Switches {
                    learning: false,
                    updates_per_step: 1,
                    adaptive: false
                }
            ]
        );
        s.set_parameter("learning", &ParameterValue::Boolean(true))
            .unwrap();
        s.set_parameter("updates_per_step", &ParameterValue::Integer(2))
            .unwrap();
        assert!(
            s.drain().all(|o| matches!(
                o,
                Output::Switches {
                    learning: false,
                    ..
                }
            )),
            "no learning while inactive, whatever the parameter"
        );
        s.observation(t1, &obs(2, &[0.5]));
        s.tick(t1 + TIMEOUT * 4, LearnerStats::default);
        assert_eq!(s.drain().count(), 0);
        // After the pause the stream does not continue the old episode.
        s.activate(t1 + TIMEOUT * 5);
        let _ = s.drain().count();
        s.observation(t1 + TIMEOUT * 5, &obs(3, &[0.5]));
        assert_eq!(s.drain().next(), Some(Output::Learn(Event::Gap)));
    }

    #[test]
    fn messages_are_stamped_by_the_nodes_clock() {
        let t0 = Instant::now();
        let mut s = serving(t0);
        // Simulated time: the stamp is what the node's clock says, not the wall.
        let sim = Time {
            sec: 42,
            nanosec: 500,
        };
        s.tick_at(t0 + DIAGNOSTICS_PERIOD, sim, LearnerStats::default);
        let out: Vec<Output> = s.drain().collect();
        let stamps: Vec<Time> = out
            .iter()
            .filter_map(|o| match o {
                Output::Status(st) => Some(st.header.stamp),
                Output::Diagnostics(d) => Some(d.header.stamp),
                _ => None,
            })
            .collect();
        assert_eq!(stamps, [sim, sim], "{out:?}");
    }

    #[test]
    fn malformed_observations_are_counted_and_unanswered() {
        let t0 = Instant::now();
        let mut s = serving(t0);
        s.set_parameter("watchdog_timeout", &ParameterValue::Double(5.0))
            .unwrap();
        let mut bad = obs(0, &[]);
        bad.observation.push(f64::NAN);
        s.observation(t0, &bad);
        s.undecodable_observation(t0, &"truncated CDR");
        assert_eq!(s.drain().count(), 0);
        assert_eq!(s.counters().rejected_observations, 2);
        // Diagnostics then warn.
        s.tick(t0 + DIAGNOSTICS_PERIOD, LearnerStats::default);
        let diag = s
            .drain()
            .find_map(|o| match o {
                Output::Diagnostics(d) => Some(d),
                _ => None,
            })
            .unwrap();
        assert_eq!(diag.status[0].level, DiagnosticLevel::Warn as u8);
        assert!(diag.status[0].message.contains("malformed"));
    }

    #[test]
    fn get_action_answers_and_rejects() {
        let t0 = Instant::now();
        let mut s = serving(t0);
        let req = GetActionRequest {
            observation: vec![1.0, 0.0, 0.0],
            desired_goal: vec![],
            deterministic: true,
        };
        let a = s.get_action(&req);
        assert!(a.success && a.action.len() == 1 && a.policy_version == 1);
        assert_eq!(a.return_atoms.len(), 2 * (5 - 1));
        assert_eq!(s.get_action(&req).action, a.action, "deterministic");
        let bad = s.get_action(&GetActionRequest {
            observation: vec![1.0],
            ..req
        });
        assert!(!bad.success && bad.message.contains("expects 3"), "{bad:?}");
        assert_eq!(
            (s.counters().requests, s.counters().rejected_requests),
            (3, 1)
        );
    }

    #[test]
    fn parameter_changes_clip_and_switch_the_learner() {
        let t0 = Instant::now();
        let mut s = serving(t0);
        s.set_parameter("action_high", &ParameterValue::DoubleArray(vec![-1.5]))
            .unwrap();
        s.set_parameter("action_low", &ParameterValue::DoubleArray(vec![-1.6]))
            .unwrap();
        assert_eq!(s.drain().count(), 0, "bounds do not concern the learner");
        s.observation(t0, &obs(0, &[]));
        let out: Vec<Output> = s.drain().collect();
        let c = commands(&out)[0];
        assert!((-1.6..=-1.5).contains(&c.data[0]), "{c:?}");

        s.set_parameter("learning", &ParameterValue::Boolean(false))
            .unwrap();
        s.set_parameter("updates_per_step", &ParameterValue::Integer(3))
            .unwrap();
        let out: Vec<Output> = s.drain().collect();
        assert_eq!(
            out,
            [
                Output::Switches {
                    learning: false,
                    updates_per_step: 1,
                    adaptive: false
                },
                Output::Switches {
                    learning: false,
                    updates_per_step: 3,
                    adaptive: false
                }
            ]
        );
        assert!(s
            .set_parameter("updates_per_step", &ParameterValue::String("x".into()))
            .is_err());
        assert_eq!(s.params().updates_per_step, 3);
        // Status reports the switch.
        s.tick(t0, LearnerStats::default);
        assert!(s
            .drain()
            .any(|o| matches!(o, Output::Status(st) if !st.learning)));
    }

    #[test]
    fn watchdog_commands_zeros_once_per_timeout_and_recovers() {
        let t0 = Instant::now();
        let mut s = serving(t0);
        s.tick(t0 + TIMEOUT / 2, LearnerStats::default);
        assert!(!s.drain().any(|o| matches!(o, Output::SafeCommand(_))));
        let t1 = t0 + TIMEOUT + Duration::from_millis(10);
        s.tick(t1, LearnerStats::default);
        let zeros = s
            .drain()
            .filter(|o| matches!(o, Output::SafeCommand(c) if c.data == [0.0]))
            .count();
        assert_eq!(zeros, 1);
        s.tick(t1 + Duration::from_millis(10), LearnerStats::default);
        assert!(!s.drain().any(|o| matches!(o, Output::SafeCommand(_))));
        let t2 = t1 + TIMEOUT + Duration::from_millis(10);
        s.tick(t2, LearnerStats::default);
        assert!(s.drain().any(|o| matches!(o, Output::SafeCommand(_))));
        assert_eq!(s.counters().watchdog_events, 1, "one stale period");
        s.observation(t2, &obs(0, &[]));
        s.tick(t2 + TIMEOUT / 2, LearnerStats::default);
        assert!(!s.drain().any(|o| matches!(o, Output::SafeCommand(_))));
        // Stale again: a second event.
        s.tick(t2 + 3 * TIMEOUT, LearnerStats::default);
        assert_eq!(s.counters().watchdog_events, 2);
    }

    /// Under `use_sim_time` the shell hands the core the instants of a [`NodeClock`] fed by
    /// `/clock`: the watchdog then measures simulated silence. A paused simulator (or a
    /// lockstep one waiting for us) is no silence; simulated time passing without an
    /// observation is, however little wall time it took.
    #[test]
    fn the_watchdog_on_simulated_time() {
        use egtqc_ros::clock::NodeClock;
        let sim = |ms: u64| Time {
            sec: (ms / 1000) as i32,
            nanosec: ((ms % 1000) * 1_000_000) as u32,
        };
        let w0 = Instant::now();
        let mut clock = NodeClock::new(true);
        clock.on_clock(sim(100_000), w0);
        let mut s = serving(clock.instant(w0));
        s.observation(clock.instant(w0), &obs(0, &[]));
        let _ = s.drain().count();
        let zeros = |s: &mut Serving| {
            s.drain()
                .filter(|o| matches!(o, Output::SafeCommand(_)))
                .count()
        };
        // A minute of wall time with /clock standing still: no watchdog.
        s.tick(
            clock.instant(w0 + Duration::from_secs(60)),
            LearnerStats::default,
        );
        assert_eq!(zeros(&mut s), 0);
        // Two timeouts of simulated time in 10 wall milliseconds: stale.
        let w1 = w0 + Duration::from_secs(60) + Duration::from_millis(10);
        clock.on_clock(sim(100_000 + 2 * TIMEOUT.as_millis() as u64), w1);
        s.tick(clock.instant(w1), LearnerStats::default);
        assert_eq!(zeros(&mut s), 1);
    }

    #[test]
    fn status_and_diagnostics_follow_their_periods() {
        let t0 = Instant::now();
        let mut s = serving(t0);
        let mut asked = 0;
        let stats = LearnerStats {
            updates: 7,
            ..LearnerStats::default()
        };
        let kinds = |s: &mut Serving| {
            s.drain()
                .filter_map(|o| match o {
                    Output::Status(st) => {
                        assert_eq!(st.updates, 7);
                        Some("status")
                    }
                    Output::Diagnostics(_) => Some("diagnostics"),
                    _ => None, // the watchdog's zeros: no observations in this test
                })
                .collect::<Vec<_>>()
        };
        s.tick(t0, || {
            asked += 1;
            stats.clone()
        });
        assert_eq!(kinds(&mut s), ["status"]);
        s.tick(t0 + Duration::from_millis(100), || {
            asked += 1;
            stats.clone()
        });
        assert_eq!(asked, 1, "no stats asked for when nothing is due");
        s.tick(t0 + DIAGNOSTICS_PERIOD, || stats.clone());
        assert_eq!(kinds(&mut s), ["status", "diagnostics"]);
        assert!(kinds(&mut s).is_empty());
    }

    #[test]
    fn saves_go_next_to_the_checkpoint_unless_told_otherwise() {
        let t0 = Instant::now();
        let mut s = serving(t0);
        assert_eq!(s.save_dir(), PathBuf::from("runs/x/checkpoint-online"));
        assert_eq!(s.exit_save_dir(0), None, "nothing learned");
        assert!(s.exit_save_dir(5).is_some());
        s.set_parameter("save_on_exit", &ParameterValue::Boolean(false))
            .unwrap();
        assert_eq!(s.exit_save_dir(5), None);
        let ok = Serving::save_reply(Some(Ok(PathBuf::from("/tmp/x"))));
        assert!(ok.success && ok.message == "saved /tmp/x");
        assert!(!Serving::save_reply(Some(Err("disk full".into()))).success);
        assert_eq!(
            Serving::save_reply(None).message,
            "the learner stopped".to_string()
        );
    }

    /// Another policy: same shapes, other weights.
    fn snapshot(version: u64, seed: u64) -> Snapshot {
        let (_, config) = learner();
        let mut rng = Rng::seed_from_u64(seed);
        let other = Learner::new(config, 3, 1, &mut rng).unwrap();
        Snapshot::of(&other, version)
    }

    /// One episode of three observations with `reward` on each step: return 2·reward.
    fn episode(s: &mut Serving, t: Instant, id: u32, reward: f64) -> Vec<Output> {
        let mut out = Vec::new();
        for step in 0..3u32 {
            let mut o = obs(step, if step == 0 { &[] } else { &[0.5] });
            o.episode = id;
            o.reward = if step == 0 { 0.0 } else { reward };
            o.truncated = step == 2;
            s.observation(t, &o);
            out.extend(s.drain());
        }
        out
    }

    fn mean_action(s: &mut Serving) -> (Vec<f64>, u64) {
        let a = s.get_action(&GetActionRequest {
            observation: vec![0.3, -0.2, 0.1],
            desired_goal: vec![],
            deterministic: true,
        });
        (a.action, a.policy_version)
    }

    fn status_and_diagnostics(s: &mut Serving, t: Instant) -> (LearnerStatus, DiagnosticStatus) {
        s.tick(t, LearnerStats::default);
        let out: Vec<Output> = s.drain().collect();
        let status = out.iter().find_map(|o| match o {
            Output::Status(st) => Some(st.clone()),
            _ => None,
        });
        let diag = out.iter().find_map(|o| match o {
            Output::Diagnostics(d) => Some(d.status[0].clone()),
            _ => None,
        });
        (status.expect("status"), diag.expect("diagnostics"))
    }

    fn value<'a>(d: &'a DiagnosticStatus, key: &str) -> &'a str {
        &d.values.iter().find(|kv| kv.key == key).unwrap().value
    }

    #[test]
    fn a_policy_made_worse_is_rolled_back_to_the_best_snapshot() {
        let t0 = Instant::now();
        let mut s = serving(t0);
        for (name, value) in [
            ("rollback", ParameterValue::Boolean(true)),
            ("rollback_window", ParameterValue::Integer(3)),
            ("rollback_fraction", ParameterValue::Double(0.8)),
            ("watchdog_timeout", ParameterValue::Double(1e6)),
        ] {
            s.set_parameter(name, &value).unwrap();
        }
        let (best_action, _) = mean_action(&mut s);
        // Version 1 earns 10 per episode: after 3 episodes it is the best.
        for id in 0..3 {
            let out = episode(&mut s, t0, id, 5.0);
            assert!(!out.iter().any(|o| matches!(o, Output::RollBack(_))));
        }
        let t1 = t0 + DIAGNOSTICS_PERIOD;
        let (st, _) = status_and_diagnostics(&mut s, t1);
        assert_eq!((st.best_policy_version, st.best_mean), (1, 10.0));
        assert_eq!(
            (st.current_mean, st.window_episodes, st.episodes),
            (10.0, 3, 3)
        );
        // Version 2 is worse: 2 per episode, and acts differently.
        s.new_weights(snapshot(2, 99));
        let (worse_action, version) = mean_action(&mut s);
        assert_eq!(version, 2);
        assert_ne!(worse_action, best_action);
        // 10, 10, 2: mean 7.33 < 0.8 × 10, so the first bad episode rolls back.
        let out = episode(&mut s, t0, 3, 1.0);
        let order = out
            .iter()
            .find_map(|o| match o {
                Output::RollBack(r) => Some(r.clone()),
                _ => None,
            })
            .expect("a rollback");
        assert_eq!((order.snapshot.version, order.epoch), (1, 1));
        // The best weights serve again.
        assert_eq!(mean_action(&mut s), (best_action.clone(), 1));
        assert_eq!(s.policy_version(), 1);
        // Status and diagnostics say so, at once (not a period later).
        let t1 = t1 + Duration::from_millis(1);
        let (st, diag) = status_and_diagnostics(&mut s, t1);
        assert_eq!(
            (st.rollbacks, st.best_policy_version, st.policy_version),
            (1, 1, 1)
        );
        assert_eq!(st.window_episodes, 0, "the window restarts");
        assert_eq!(diag.level, DiagnosticLevel::Warn as u8);
        assert!(
            diag.message
                .contains("rolled back from policy version 2 to version 1"),
            "{diag:?}"
        );
        assert_eq!(value(&diag, "rollbacks"), "1");
        assert!(value(&diag, "last_event").contains("rolled back"));
        // Weights the learner made before it heard of the rollback are not served; those
        // made after it are.
        s.new_weights(snapshot(3, 98));
        assert_eq!(s.policy_version(), 1);
        s.new_weights(snapshot(4, 97).with_epoch(1));
        assert_eq!(s.policy_version(), 4);
        // The event was published once; the next diagnostics are periodic and plain again.
        let t2 = t1 + DIAGNOSTICS_PERIOD;
        let (_, diag) = status_and_diagnostics(&mut s, t2);
        assert_eq!(diag.message, "serving");
        assert_eq!(s.counters().rollbacks, 1);
    }

    #[test]
    fn without_the_switch_the_means_are_reported_but_nothing_rolls_back() {
        let t0 = Instant::now();
        let mut s = serving(t0);
        s.set_parameter("rollback_window", &ParameterValue::Integer(2))
            .unwrap();
        for id in 0..2 {
            episode(&mut s, t0, id, -1.0);
        }
        s.new_weights(snapshot(2, 99));
        let mut out = Vec::new();
        for id in 2..6 {
            out.extend(episode(&mut s, t0, id, -10.0));
        }
        assert!(!out.iter().any(|o| matches!(o, Output::RollBack(_))));
        assert_eq!(s.policy_version(), 2);
        let (st, diag) = status_and_diagnostics(&mut s, t0 + DIAGNOSTICS_PERIOD);
        assert_eq!((st.best_mean, st.current_mean), (-2.0, -20.0));
        assert_eq!((st.rollbacks, st.episodes), (0, 6));
        assert_eq!(value(&diag, "best_mean"), "-2.0000");
    }

    #[test]
    fn the_rate_limit_moves_commands_step_by_step_from_the_last_one() {
        let t0 = Instant::now();
        let mut s = serving(t0);
        s.set_parameter("watchdog_timeout", &ParameterValue::Double(1.0))
            .unwrap();
        s.set_parameter("max_action_rate", &ParameterValue::Double(1e-3))
            .unwrap();
        s.set_parameter("deterministic", &ParameterValue::Boolean(true))
            .unwrap();
        let mut last = 0.0;
        for step in 0..4 {
            s.observation(t0, &obs(step, if step == 0 { &[] } else { &[0.5] }));
            let out: Vec<Output> = s.drain().collect();
            let c = commands(&out)[0].data[0];
            assert!((c - last).abs() <= 1e-3 + 1e-12, "{last} → {c}");
            last = c;
        }
        assert!(last != 0.0 && s.counters().rate_limited > 0);
        // Watchdog zeros: the limit ramps up from them.
        let t1 = t0 + Duration::from_secs(2);
        s.tick(t1, LearnerStats::default);
        assert!(s.drain().any(|o| matches!(o, Output::SafeCommand(_))));
        s.observation(t1, &obs(4, &[0.0]));
        let out: Vec<Output> = s.drain().collect();
        assert!(commands(&out)[0].data[0].abs() <= 1e-3 + 1e-12);
        // Off again: the policy's (clipped) action unchanged.
        s.set_parameter("max_action_rate", &ParameterValue::Double(0.0))
            .unwrap();
        s.observation(t1, &obs(5, &[0.0]));
        let out: Vec<Output> = s.drain().collect();
        let unlimited = s.get_action(&GetActionRequest {
            observation: obs(5, &[]).observation,
            desired_goal: vec![],
            deterministic: true,
        });
        assert_eq!(commands(&out)[0].data, unlimited.action);
        assert!(
            (unlimited.action[0] - last).abs() > 1e-3,
            "the limit did act"
        );
        let (_, diag) = status_and_diagnostics(&mut s, t1 + DIAGNOSTICS_PERIOD);
        assert_eq!(
            value(&diag, "rate_limited_commands"),
            s.counters().rate_limited.to_string()
        );
    }

    #[test]
    fn pauses_and_resumes_are_events() {
        let t0 = Instant::now();
        let mut s = serving(t0);
        s.tick(t0, LearnerStats::default);
        s.drain().count();
        s.set_parameter("learning", &ParameterValue::Boolean(false))
            .unwrap();
        let t1 = t0 + Duration::from_millis(20);
        let (st, diag) = status_and_diagnostics(&mut s, t1);
        assert_eq!((st.learning, st.pauses), (false, 1));
        assert!(diag.message.starts_with("learning paused"), "{diag:?}");
        assert_eq!(diag.level, DiagnosticLevel::Ok as u8);
        s.set_parameter("learning", &ParameterValue::Boolean(true))
            .unwrap();
        assert_eq!(
            s.drain().collect::<Vec<_>>(),
            [Output::Switches {
                learning: true,
                updates_per_step: 1,
                adaptive: false
            }]
        );
        let (st, diag) = status_and_diagnostics(&mut s, t1 + Duration::from_millis(1));
        assert_eq!((st.learning, st.pauses), (true, 1));
        assert_eq!(diag.message, "learning resumed");
        // The learner's backlog numbers go through to status.
        s.tick(t1 + Duration::from_secs(5), || LearnerStats {
            update_backlog: 5,
            skipped_updates: 7,
            updates_per_step_effective: 0.5,
            ..LearnerStats::default()
        });
        let st = s
            .drain()
            .find_map(|o| match o {
                Output::Status(st) => Some(st),
                _ => None,
            })
            .unwrap();
        assert_eq!((st.update_backlog, st.skipped_updates), (5, 7));
        assert_eq!(st.updates_per_step_effective, 0.5);
        // adaptive_updates is a learner switch too.
        s.set_parameter("adaptive_updates", &ParameterValue::Boolean(true))
            .unwrap();
        assert!(s
            .drain()
            .any(|o| matches!(o, Output::Switches { adaptive: true, .. })));
        // So is freeze_normalization, told once per change and apart from the switches.
        s.set_parameter("freeze_normalization", &ParameterValue::Boolean(true))
            .unwrap();
        assert_eq!(
            s.drain().collect::<Vec<_>>(),
            [Output::FreezeNormalization(true)]
        );
        s.set_parameter("freeze_normalization", &ParameterValue::Boolean(true))
            .unwrap();
        assert_eq!(s.drain().count(), 0, "no change, nothing to tell");
        assert!(s
            .set_parameter("freeze_normalization", &ParameterValue::Integer(1))
            .is_err());
        assert!(s.params().freeze_normalization);
    }

    /// A bridge killed mid-episode and started again: the first zero command of the
    /// silence cuts the episode (one gap, nothing pairs across it, even an observation
    /// whose numbers follow the last ones) and pauses learning; the zeros repeat each
    /// timeout; the first observation after it resumes learning, by itself.
    #[test]
    fn a_bridge_restarted_mid_episode_is_cut_paused_and_resumed() {
        let t0 = Instant::now();
        let mut s = serving(t0);
        let ms = |n: u64| Duration::from_millis(n);
        for step in 0..3 {
            let action: &[f64] = if step == 0 { &[] } else { &[0.5] };
            s.observation(t0 + ms(50) * step, &obs(step, action));
        }
        s.tick(t0 + ms(100), LearnerStats::default);
        s.drain().count();
        let off = Output::Switches {
            learning: false,
            updates_per_step: 1,
            adaptive: false,
        };
        let zero = Output::SafeCommand(Float64MultiArray::from_vec(vec![0.0]));

        // Killed after step 2: the first zero command cuts and pauses, at once in diagnostics.
        let t1 = t0 + ms(100) + TIMEOUT + ms(10);
        s.tick(t1, LearnerStats::default);
        let out: Vec<Output> = s.drain().collect();
        assert_eq!(out[..3], [Output::Learn(Event::Gap), off, zero.clone()]);
        let Some(Output::Diagnostics(d)) = out.iter().find(|o| matches!(o, Output::Diagnostics(_)))
        else {
            panic!("the event goes out at once: {out:?}")
        };
        let d = &d.status[0];
        assert!(
            d.message.contains("the episode in progress is cut")
                && d.message.contains("learning paused"),
            "{d:?}"
        );
        assert_eq!(d.level, DiagnosticLevel::Warn as u8);
        assert_eq!(value(d, "observations_stale"), "true");
        // Still silent: zeros again, nothing more to cut or pause.
        s.tick(t1 + TIMEOUT + ms(10), LearnerStats::default);
        let out: Vec<Output> = s.drain().collect();
        assert!(out.contains(&zero), "{out:?}");
        assert!(
            !out.iter()
                .any(|o| matches!(o, Output::Learn(_) | Output::Switches { .. })),
            "{out:?}"
        );
        let (_, d) = status_and_diagnostics(&mut s, t1 + 3 * TIMEOUT);
        assert_eq!(
            d.message,
            "observations are stale: commanding zeros, learning paused"
        );
        assert_eq!(s.counters().watchdog_events, 1, "one stale period");

        // The restarted bridge's first observation happens to follow the last one seen: it
        // starts afresh all the same, learning resumes first, and it is answered.
        let t2 = t1 + 4 * TIMEOUT;
        s.observation(t2, &obs(3, &[0.5]));
        let out: Vec<Output> = s.drain().collect();
        let on = Output::Switches {
            learning: true,
            updates_per_step: 1,
            adaptive: false,
        };
        assert_eq!(out[..2], [on, Output::Learn(Event::Start)]);
        assert_eq!(commands(&out).len(), 1);
        s.commands_published(1);
        s.observation(t2 + ms(50), &obs(4, &[0.5]));
        let out: Vec<Output> = s.drain().collect();
        assert!(
            matches!(out[0], Output::Learn(Event::Transition(_))),
            "{out:?}"
        );
        let (_, d) = status_and_diagnostics(&mut s, t2 + ms(60));
        assert!(
            d.message.starts_with("observations are back after")
                && d.message.ends_with("learning resumed"),
            "{d:?}"
        );
        assert_eq!(value(&d, "observations_stale"), "false");
        assert_eq!(s.counters().watchdog_events, 1);
    }

    /// Before any observation the watchdog still commands zeros, but there is no episode to
    /// cut and nothing learned from to pause: no gap, no switches, no event.
    #[test]
    fn a_silence_before_the_first_observation_cuts_and_pauses_nothing() {
        let t0 = Instant::now();
        let mut s = serving(t0);
        s.tick(
            t0 + TIMEOUT + Duration::from_millis(10),
            LearnerStats::default,
        );
        let out: Vec<Output> = s.drain().collect();
        assert!(
            !out.iter()
                .any(|o| matches!(o, Output::Learn(_) | Output::Switches { .. })),
            "{out:?}"
        );
        assert_eq!(s.counters().watchdog_events, 1);
        s.observation(t0 + 2 * TIMEOUT, &obs(0, &[]));
        let out: Vec<Output> = s.drain().collect();
        assert_eq!(out[0], Output::Learn(Event::Start));
        assert!(!out.iter().any(|o| matches!(o, Output::Switches { .. })));
    }

    /// `recent_fraction` / `recent_window` reach the learner as the mix in force, only when
    /// it changes; a goal task refuses a non-zero fraction with the reason and keeps 0.
    #[test]
    fn the_minibatch_mix_follows_its_parameters() {
        let t0 = Instant::now();
        let mut s = serving(t0);
        s.drain().for_each(drop);
        s.set_parameter("recent_window", &ParameterValue::Integer(5000))
            .unwrap();
        assert_eq!(s.drain().count(), 0, "the window alone mixes nothing in");
        s.set_parameter("recent_fraction", &ParameterValue::Double(0.5))
            .unwrap();
        let mix = RecentMix {
            fraction: 0.5,
            window: 5000,
        };
        assert_eq!(
            s.drain().collect::<Vec<_>>(),
            [Output::RecentMix(Some(mix))]
        );
        s.set_parameter("recent_fraction", &ParameterValue::Double(0.0))
            .unwrap();
        assert_eq!(s.drain().collect::<Vec<_>>(), [Output::RecentMix(None)]);

        s.goal_task = true;
        let e = s
            .set_parameter("recent_fraction", &ParameterValue::Double(0.5))
            .unwrap_err();
        assert!(e.contains("goal task"), "{e}");
        assert_eq!(s.params().recent_fraction, 0.0);
        assert_eq!(s.drain().count(), 0);
    }

    /// The policy's deterministic action for `obs(step, …)`: what an unfiltered, unlimited
    /// command is.
    fn policy_action(s: &mut Serving, step: u32) -> f64 {
        s.get_action(&GetActionRequest {
            observation: obs(step, &[]).observation,
            desired_goal: vec![],
            deterministic: true,
        })
        .action[0]
    }

    fn command_at(s: &mut Serving, t: Instant, o: &Observation) -> Option<f64> {
        s.observation(t, o);
        let out: Vec<Output> = s.drain().collect();
        commands(&out).first().map(|c| c.data[0])
    }

    #[test]
    fn the_low_pass_blends_in_the_last_command_and_restarts_with_each_episode() {
        let t0 = Instant::now();
        let mut s = serving(t0);
        for (name, value) in [
            ("watchdog_timeout", ParameterValue::Double(1e6)),
            ("deterministic", ParameterValue::Boolean(true)),
            ("action_filter", ParameterValue::Double(0.75)),
        ] {
            s.set_parameter(name, &value).unwrap();
        }
        // An episode's first command is the policy's own: nothing to blend with yet.
        let first = command_at(&mut s, t0, &obs(0, &[])).unwrap();
        assert_eq!(first, policy_action(&mut s, 0));
        let mut last = first;
        for step in 1..4 {
            let c = command_at(&mut s, t0, &obs(step, &[last])).unwrap();
            let pi = policy_action(&mut s, step);
            assert_eq!(c, 0.75 * last + 0.25 * pi, "step {step}");
            last = c;
        }
        // A new episode: the filter restarts from the policy's action.
        let mut o = obs(0, &[]);
        o.episode = 1;
        assert_eq!(command_at(&mut s, t0, &o), Some(policy_action(&mut s, 0)));
        // Then the bounds: a filtered command stays inside them.
        s.set_parameter("action_high", &ParameterValue::DoubleArray(vec![-1.9]))
            .unwrap();
        let mut o = obs(1, &[0.0]);
        o.episode = 1;
        assert_eq!(command_at(&mut s, t0, &o), Some(-1.9));
        assert_eq!(s.counters().interventions, 0);
    }

    #[test]
    fn a_filter_of_zero_leaves_the_commands_bit_for_bit() {
        let t0 = Instant::now();
        let (mut plain, mut zero) = (serving(t0), serving(t0));
        zero.set_parameter("action_filter", &ParameterValue::Double(0.0))
            .unwrap();
        let mut last = Vec::new();
        for step in 0..5 {
            let o = obs(step, &last);
            let (a, b) = (
                command_at(&mut plain, t0, &o),
                command_at(&mut zero, t0, &o),
            );
            assert_eq!(a.map(f64::to_bits), b.map(f64::to_bits), "step {step}");
            last = vec![a.unwrap()];
        }
    }

    fn intervention(data: &[f64]) -> Float64MultiArray {
        Float64MultiArray::from_vec(data.to_vec())
    }

    #[test]
    fn a_human_takes_over_while_interventions_are_fresh() {
        let t0 = Instant::now();
        let mut s = serving(t0);
        for (name, value) in [
            ("watchdog_timeout", ParameterValue::Double(1e6)),
            ("deterministic", ParameterValue::Boolean(true)),
            ("intervention_timeout", ParameterValue::Double(0.5)),
        ] {
            s.set_parameter(name, &value).unwrap();
        }
        let policy = command_at(&mut s, t0, &obs(0, &[])).unwrap();
        assert!(s.intervention(t0, &intervention(&[1.25])));
        // The human's command goes out instead of the policy's, and the transitions go on.
        s.observation(t0, &obs(1, &[policy]));
        let out: Vec<Output> = s.drain().collect();
        assert!(matches!(&out[0], Output::Learn(Event::Transition(_))));
        assert_eq!(commands(&out)[0].data, [1.25]);
        // Still through the bounds.
        let t1 = t0 + Duration::from_millis(400);
        assert!(s.intervention(t1, &intervention(&[5.0])));
        assert_eq!(command_at(&mut s, t1, &obs(2, &[1.25])), Some(2.0));
        assert_eq!(s.counters().interventions, 2);
        // Status and diagnostics say who commands.
        let (status, diag) = status_and_diagnostics(&mut s, t1);
        assert!(diag.message.contains("took over"), "{diag:?}");
        assert_eq!(value(&diag, "intervening"), "true");
        assert_eq!(value(&diag, "interventions"), "2");
        assert_eq!((status.interventions, status.intervening), (2, true));
        // Timed out (0.5 s after the last message): the policy commands again.
        let t2 = t1 + Duration::from_millis(501);
        let c = command_at(&mut s, t2, &obs(3, &[2.0])).unwrap();
        assert_eq!(c, policy_action(&mut s, 3));
        assert_eq!(s.counters().interventions, 2);
        let (_, diag) = status_and_diagnostics(&mut s, t2 + DIAGNOSTICS_PERIOD);
        assert!(
            diag.message.contains("take-over ended after 2 steps"),
            "{diag:?}"
        );
        assert_eq!(value(&diag, "intervening"), "false");
        let (status, _) = status_and_diagnostics(&mut s, t2 + 2 * DIAGNOSTICS_PERIOD);
        assert_eq!((status.interventions, status.intervening), (2, false));
        // A take-over also ends on the clock alone, between observations.
        assert!(s.intervention(t2, &intervention(&[0.0])));
        s.tick(t2 + Duration::from_secs(1), LearnerStats::default);
        s.drain().for_each(drop);
        let (_, diag) = status_and_diagnostics(&mut s, t2 + 3 * DIAGNOSTICS_PERIOD);
        assert_eq!(value(&diag, "intervening"), "false");
    }

    #[test]
    fn an_intervention_goes_through_the_rate_limit_and_the_filter() {
        let t0 = Instant::now();
        let mut s = serving(t0);
        for (name, value) in [
            ("watchdog_timeout", ParameterValue::Double(1e6)),
            ("max_action_rate", ParameterValue::Double(0.1)),
            ("action_filter", ParameterValue::Double(0.5)),
        ] {
            s.set_parameter(name, &value).unwrap();
        }
        assert!(s.intervention(t0, &intervention(&[0.1])));
        // First of the episode: unfiltered, within the rate of the zeros before it.
        assert_eq!(command_at(&mut s, t0, &obs(0, &[])), Some(0.1));
        assert!(s.intervention(t0, &intervention(&[2.0])));
        // 0.5·0.1 + 0.5·2 = 1.05, then at most 0.1 from 0.1.
        assert_eq!(command_at(&mut s, t0, &obs(1, &[0.1])), Some(0.2));
        assert_eq!(s.counters().rate_limited, 1);
    }

    #[test]
    fn malformed_interventions_are_refused_and_counted() {
        let t0 = Instant::now();
        let mut s = serving(t0);
        s.set_parameter("watchdog_timeout", &ParameterValue::Double(1e6))
            .unwrap();
        s.set_parameter("deterministic", &ParameterValue::Boolean(true))
            .unwrap();
        assert!(!s.intervention(t0, &intervention(&[0.5, 0.5])));
        assert!(!s.intervention(t0, &intervention(&[])));
        assert!(!s.intervention(t0, &intervention(&[f64::NAN])));
        assert!(!s.intervention(t0, &intervention(&[f64::NEG_INFINITY])));
        s.undecodable_intervention(t0, &"truncated CDR");
        assert_eq!(s.counters().rejected_interventions, 5);
        // The policy still commands.
        let c = command_at(&mut s, t0, &obs(0, &[])).unwrap();
        assert_eq!(c, policy_action(&mut s, 0));
        assert_eq!(s.counters().interventions, 0);
        let (_, diag) = status_and_diagnostics(&mut s, t0 + DIAGNOSTICS_PERIOD);
        assert_eq!(diag.level, DiagnosticLevel::Warn as u8);
        assert!(diag.message.contains("interventions"), "{diag:?}");
        assert_eq!(value(&diag, "rejected_interventions"), "5");
        // Inactive: ignored, not counted.
        s.deactivate();
        assert!(!s.intervention(t0, &intervention(&[0.5])));
        assert_eq!(s.counters().rejected_interventions, 5);
    }

    #[test]
    fn deactivating_ends_a_take_over() {
        let t0 = Instant::now();
        let mut s = serving(t0);
        s.set_parameter("deterministic", &ParameterValue::Boolean(true))
            .unwrap();
        assert!(s.intervention(t0, &intervention(&[1.0])));
        s.deactivate();
        s.activate(t0);
        s.drain().for_each(drop);
        let c = command_at(&mut s, t0, &obs(0, &[])).unwrap();
        assert_eq!(c, policy_action(&mut s, 0), "a human must publish again");
    }
}
