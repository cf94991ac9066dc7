//! The node without I/O: what `egtqc_policy` does with each observation, `get_action`
//! request, parameter change, learner event and clock tick, as a state machine ([`Serving`]).
//! It returns what to publish and what to hand the learner ([`Output`]); the DDS shell in
//! [`crate::node`] only moves messages between it, DDS and the learner thread, so everything
//! here is tested without DDS.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use egtqc_core::rng::Rng;
use egtqc_msgs::{
    DiagnosticArray, DiagnosticLevel, Float64MultiArray, GetActionRequest, GetActionResponse,
    Header, KeyValue, LearnerStatus, Observation, Time, TriggerResponse,
};
use egtqc_ros::params::TypedParams;
use egtqc_ros::{diagnostics, Throttle};
use ros2_client::ParameterValue;

use crate::online::LearnerStats;
use crate::params::PolicyParams;
use crate::policy::{Policy, Snapshot};
use crate::transitions::{Event, TransitionBuilder};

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
    /// The learner's switches changed (`learning`, `updates_per_step`).
    Switches {
        /// Whether updates run.
        learning: bool,
        /// Updates per stored transition.
        updates_per_step: u64,
    },
}

/// Counts of what the node saw and did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counters {
    /// Observations received (decodable ones).
    pub observations: u64,
    /// Observations refused: undecodable or not fitting the task.
    pub rejected_observations: u64,
    /// Policy commands published.
    pub commands: u64,
    /// `get_action` requests.
    pub requests: u64,
    /// `get_action` requests answered with an error.
    pub rejected_requests: u64,
    /// Times the observations went stale.
    pub watchdog_events: u64,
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
    /// The parameters at start.
    pub params: PolicyParams,
    /// The served checkpoint (default save folder).
    pub checkpoint: PathBuf,
    /// Seed of action sampling.
    pub seed: u64,
}

/// `egtqc_policy` as a state machine (see the module docs).
pub struct Serving {
    task: String,
    policy: Policy,
    transitions: TransitionBuilder,
    params: PolicyParams,
    checkpoint: PathBuf,
    rng: Rng,
    counters: Counters,
    watchdog: Watchdog,
    next_status: Instant,
    next_diagnostics: Instant,
    warn: Throttle,
    zero: Vec<f64>,
    out: Vec<Output>,
}

impl Serving {
    /// Starts serving at `now`: the first status is due at once, the first diagnostics one
    /// period later, the watchdog counts from now.
    pub fn new(config: ServingConfig, now: Instant) -> Self {
        let zero = vec![0.0; config.policy.spec().act_dim()];
        Self {
            task: config.task,
            policy: config.policy,
            transitions: config.transitions,
            params: config.params,
            checkpoint: config.checkpoint,
            rng: Rng::seed_from_u64(config.seed),
            counters: Counters::default(),
            watchdog: Watchdog::new(now),
            next_status: now,
            next_diagnostics: now + DIAGNOSTICS_PERIOD,
            warn: Throttle::new(Duration::from_secs(1)),
            zero,
            out: Vec::new(),
        }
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
        self.counters.observations += 1;
        self.watchdog.observed(now);
        match self.transitions.observe(msg) {
            Ok(event) => self.out.push(Output::Learn(event)),
            Err(e) => {
                self.counters.rejected_observations += 1;
                if let Some(k) = self.warn.allow(now) {
                    tracing::warn!("rejected observation ({k} more suppressed): {e}");
                }
                return;
            }
        }
        if msg.terminated || msg.truncated {
            return;
        }
        let deterministic = self.params.deterministic;
        match self.policy.decide(
            &msg.observation,
            &msg.desired_goal,
            deterministic,
            &mut self.rng,
        ) {
            Ok(d) => {
                let command = Float64MultiArray::from_vec(self.params.clip(d.action));
                self.out.push(Output::Command(command));
            }
            Err(e) => {
                if let Some(k) = self.warn.allow(now) {
                    tracing::warn!("no action for observation ({k} more suppressed): {e}");
                }
            }
        }
    }

    /// A message on the observation topic that did not deserialise.
    pub fn undecodable_observation(&mut self, now: Instant, error: &dyn std::fmt::Debug) {
        self.counters.rejected_observations += 1;
        if let Some(k) = self.warn.allow(now) {
            tracing::warn!("undecodable observation ({k} more suppressed): {error:?}");
        }
    }

    /// `n` [`Output::Command`]s went out.
    pub fn commands_published(&mut self, n: u64) {
        self.counters.commands += n;
    }

    /// Answers a `get_action` request.
    pub fn get_action(&mut self, req: &GetActionRequest) -> GetActionResponse {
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
                GetActionResponse::rejected(e.to_string(), self.policy.version())
            }
        }
    }

    /// A parameter changed (already validated by the node's declarations).
    ///
    /// # Errors
    /// The value does not fit [`PolicyParams`]; the parameters are then unchanged.
    pub fn set_parameter(&mut self, name: &str, value: &ParameterValue) -> Result<(), String> {
        let before = (self.params.learning, self.params.updates_per_step);
        self.params.set(name, value)?;
        let after = (self.params.learning, self.params.updates_per_step);
        if after != before {
            self.out.push(Output::Switches {
                learning: after.0,
                updates_per_step: after.1,
            });
        }
        Ok(())
    }

    /// The learner published new weights.
    pub fn new_weights(&mut self, snapshot: Snapshot) {
        self.policy.swap(snapshot);
    }

    /// Time passed: the watchdog, `~/status` and `/diagnostics` when due. `stats` is asked
    /// for the learner's numbers only when a message needs them.
    pub fn tick(&mut self, now: Instant, stats: impl FnOnce() -> LearnerStats) {
        if let Some((silence, became_stale)) =
            self.watchdog.check(now, self.params.watchdog_timeout)
        {
            if became_stale {
                self.counters.watchdog_events += 1;
                tracing::warn!(
                    "no observation for {:.2} s: commanding zeros",
                    silence.as_secs_f64()
                );
            }
            let zero = Float64MultiArray::from_vec(self.zero.clone());
            self.out.push(Output::SafeCommand(zero));
        }
        if now < self.next_status && now < self.next_diagnostics {
            return;
        }
        let stats = stats();
        if now >= self.next_status {
            self.next_status = now + STATUS_PERIOD;
            let status = self.status(&stats);
            self.out.push(Output::Status(status));
        }
        if now >= self.next_diagnostics {
            self.next_diagnostics = now + DIAGNOSTICS_PERIOD;
            let array = self.diagnostics(&stats);
            self.out.push(Output::Diagnostics(array));
        }
    }

    fn status(&self, s: &LearnerStats) -> LearnerStatus {
        LearnerStatus {
            header: Header::new(Time::now(), ""),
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
        }
    }

    fn diagnostics(&self, s: &LearnerStats) -> DiagnosticArray {
        let c = &self.counters;
        let (level, message) = if self.watchdog.stale {
            (
                DiagnosticLevel::Warn,
                "observations are stale: commanding zeros",
            )
        } else if c.rejected_observations + c.rejected_requests > 0 {
            (
                DiagnosticLevel::Warn,
                "malformed observations or requests were rejected",
            )
        } else {
            (DiagnosticLevel::Ok, "serving")
        };
        let values = vec![
            KeyValue::new("task", &self.task),
            KeyValue::new("policy_version", self.policy.version()),
            KeyValue::new("observations", c.observations),
            KeyValue::new("rejected_observations", c.rejected_observations),
            KeyValue::new("commands", c.commands),
            KeyValue::new("requests", c.requests),
            KeyValue::new("rejected_requests", c.rejected_requests),
            KeyValue::new("watchdog_events", c.watchdog_events),
            KeyValue::new("updates", s.updates),
            KeyValue::new("buffer_size", s.buffer_size),
            KeyValue::new("dropped_transitions", s.dropped_transitions),
            KeyValue::new("skipped_updates", s.skipped_updates),
            KeyValue::new("stream_gaps", s.gaps),
        ];
        diagnostics::array(vec![diagnostics::status(
            level,
            "egtqc_policy: policy",
            message,
            &self.task,
            values,
        )])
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
                params: PolicyParams::from_specs(&decl).unwrap(),
                checkpoint: PathBuf::from("runs/x/checkpoint"),
                seed: 0,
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
                    updates_per_step: 1
                },
                Output::Switches {
                    learning: false,
                    updates_per_step: 3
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
}
