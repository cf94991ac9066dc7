//! Recorded sessions as episodes and transitions: what `bag eval` reports on and what
//! `train --from-bag` fills the replay buffer with.
//!
//! A session is one bag folder (or `.mcap`), or a folder of bag folders (one per node, e.g.
//! `REC/sim_bridge/` and `REC/egtqc_policy/`), read as the union of its bags. Observations are
//! found by type (`egtqc_msgs/msg/Observation`), not by topic name, so a remapped or namespaced
//! bridge still works.

use std::borrow::Cow;
use std::path::{Path, PathBuf};

use egtqc_msgs::{LearnerStatus, Observation, RosType};
use egtqc_robot::policy_steps::{PolicySteps, RobotStep};

use egtqc_bag::{BagError, BagReader, BagWarning};
use egtqc_core::env::EnvSpec;
use egtqc_core::memory::{Memory, StepGoals};
use egtqc_core::run_config::TrainConfig;
use egtqc_core::trainer::{SourceError, TransitionSource};

/// Why a session could not be turned into episodes.
#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    /// A bag of the session failed to open or decode.
    #[error("{path}")]
    Bag {
        /// The bag.
        path: PathBuf,
        /// Cause.
        #[source]
        source: BagError,
    },
    /// The path is neither a bag nor a folder of bags.
    #[error("{0} is neither a bag (folder with metadata.yaml or .mcap, or an .mcap file) nor a folder of bag folders")]
    NotABag(PathBuf),
    /// No Observation topic in any bag of the session.
    #[error("{path}: no `{type_name}` topic (found: {found}); record the sim_bridge's observation topic (/sim_bridge/observation)")]
    NoObservations {
        /// The session.
        path: PathBuf,
        /// `egtqc_msgs/msg/Observation`.
        type_name: &'static str,
        /// Topics that were there.
        found: String,
    },
    /// A recorded vector does not have the task's size.
    #[error("episode {episode} step {step}: {field} has {got} values, the task `{task}` expects {expected}")]
    Size {
        /// Episode counter of the message.
        episode: u32,
        /// Step within it.
        step: u32,
        /// Which field.
        field: &'static str,
        /// Its length.
        got: usize,
        /// The task's size.
        expected: usize,
        /// Task name.
        task: String,
    },
    /// A non-finite value in a recorded observation, action or reward.
    #[error("episode {episode} step {step}: {field} holds a non-finite value")]
    NonFinite {
        /// Episode counter of the message.
        episode: u32,
        /// Step within it.
        step: u32,
        /// Which field.
        field: &'static str,
    },
}

/// One recorded step (an Observation message) and when it was logged.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordedStep {
    /// Log time, nanoseconds.
    pub log_time: u64,
    /// The message.
    pub msg: Observation,
}

/// A maximal run of consecutive steps of one episode (same `episode`, `step` + 1 each).
#[derive(Clone, Debug, PartialEq)]
pub struct Episode {
    /// The simulator's episode counter.
    pub episode: u32,
    /// Steps in order; `steps[0].msg.step` is 0 for an episode recorded from its reset.
    pub steps: Vec<RecordedStep>,
}

impl Episode {
    /// Transitions (steps after the first).
    pub fn len(&self) -> usize {
        self.steps.len().saturating_sub(1)
    }

    /// Whether the run holds no transition.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Recorded from its reset (step 0) to a terminal or truncated step: a whole episode.
    pub fn is_complete(&self) -> bool {
        self.steps.first().is_some_and(|s| s.msg.step == 0)
            && self
                .steps
                .last()
                .is_some_and(|s| s.msg.terminated || s.msg.truncated)
    }

    /// Whether the last step ends the episode (bootstrapping or not).
    pub fn is_done(&self) -> bool {
        self.steps
            .last()
            .is_some_and(|s| s.msg.terminated || s.msg.truncated)
    }

    /// Undiscounted return: the rewards of the steps after the first.
    pub fn undiscounted_return(&self) -> f64 {
        self.steps.iter().skip(1).map(|s| s.msg.reward).sum()
    }

    /// `G_t = Σ_k γ^k r_{t+1+k}` for every step but the last (the return that follows
    /// observation `t` within the recording).
    pub fn returns_to_go(&self, gamma: f64) -> Vec<f64> {
        let n = self.len();
        let mut out = vec![0.0; n];
        let mut g = 0.0;
        for t in (0..n).rev() {
            g = self.steps[t + 1].msg.reward + gamma * g;
            out[t] = g;
        }
        out
    }
}

/// A recorded session: observations in log-time order and the learner's status messages.
#[derive(Clone, Debug, Default)]
pub struct Session {
    /// Observation messages of all bags, sorted by log time.
    pub steps: Vec<RecordedStep>,
    /// `(log time ns, status)`, sorted by log time.
    pub status: Vec<(u64, LearnerStatus)>,
    /// Log times (ns, sorted) of the take-over messages a policy node recorded (its
    /// `…/intervention` topic, see [`is_intervention_topic`]); `None` when no bag of the
    /// session has that topic (so "no take-over" and "not recorded" stay apart).
    pub interventions: Option<Vec<u64>>,
    /// The bags read.
    pub bags: Vec<PathBuf>,
    /// What the readers worked around (damaged chunks, missing metadata), per bag.
    pub warnings: Vec<(PathBuf, BagWarning)>,
}

fn is_bag(path: &Path) -> bool {
    if path.is_file() {
        return path.extension().is_some_and(|e| e == "mcap");
    }
    path.join("metadata.yaml").is_file()
        || std::fs::read_dir(path).is_ok_and(|entries| {
            entries
                .filter_map(Result::ok)
                .any(|e| e.path().extension().is_some_and(|x| x == "mcap"))
        })
}

/// The bags of a session path: itself when it is a bag, else its bag subfolders (sorted).
///
/// # Errors
/// [`SessionError::NotABag`] when neither applies.
pub fn session_bags(path: &Path) -> Result<Vec<PathBuf>, SessionError> {
    if is_bag(path) {
        return Ok(vec![path.to_path_buf()]);
    }
    let mut bags: Vec<PathBuf> = std::fs::read_dir(path)
        .map_err(|e| SessionError::Bag {
            path: path.to_path_buf(),
            source: BagError::Io {
                path: path.to_path_buf(),
                source: e,
            },
        })?
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| p.is_dir() && is_bag(p))
        .collect();
    bags.sort();
    if bags.is_empty() {
        return Err(SessionError::NotABag(path.to_path_buf()));
    }
    Ok(bags)
}

/// Reads the Observation and LearnerStatus messages of a session (see the module docs).
///
/// # Errors
/// A bag that does not open or a message that does not decode, or no Observation topic at all.
pub fn load_session(path: &Path) -> Result<Session, SessionError> {
    let mut session = Session::default();
    let mut topics_seen = Vec::new();
    for bag in session_bags(path)? {
        let wrap = |source| SessionError::Bag {
            path: bag.clone(),
            source,
        };
        let reader = BagReader::open(&bag).map_err(wrap)?;
        let wanted: Vec<String> = reader
            .topics()
            .iter()
            .filter(|t| {
                t.type_name == Observation::TYPE_NAME
                    || t.type_name == LearnerStatus::TYPE_NAME
                    || is_intervention_topic(&t.name, &t.type_name)
            })
            .map(|t| t.name.clone())
            .collect();
        topics_seen.extend(
            reader
                .topics()
                .iter()
                .map(|t| format!("{} [{}]", t.name, t.type_name)),
        );
        let names: Vec<&str> = wanted.iter().map(String::as_str).collect();
        let messages = if names.is_empty() {
            None
        } else {
            Some(reader.messages(&names))
        };
        if let Some(mut messages) = messages {
            for m in messages.by_ref() {
                if m.topic.type_name == Observation::TYPE_NAME {
                    let msg = m.decode::<Observation>().map_err(wrap)?;
                    session.steps.push(RecordedStep {
                        log_time: m.log_time,
                        msg,
                    });
                } else if is_intervention_topic(&m.topic.name, &m.topic.type_name) {
                    session
                        .interventions
                        .get_or_insert_with(Vec::new)
                        .push(m.log_time);
                } else {
                    let msg = m.decode::<LearnerStatus>().map_err(wrap)?;
                    session.status.push((m.log_time, msg));
                }
            }
            session
                .warnings
                .extend(messages.warnings().iter().map(|w| (bag.clone(), w.clone())));
        }
        session
            .warnings
            .extend(reader.warnings().iter().map(|w| (bag.clone(), w.clone())));
        if reader
            .topics()
            .iter()
            .any(|t| is_intervention_topic(&t.name, &t.type_name))
        {
            session.interventions.get_or_insert_with(Vec::new);
        }
        session.bags.push(bag);
    }
    if session.steps.is_empty() {
        return Err(SessionError::NoObservations {
            path: path.to_path_buf(),
            type_name: Observation::TYPE_NAME,
            found: if topics_seen.is_empty() {
                "none".into()
            } else {
                topics_seen.join(", ")
            },
        });
    }
    session.steps.sort_by_key(|s| s.log_time);
    session.status.sort_by_key(|s| s.0);
    if let Some(times) = &mut session.interventions {
        times.sort_unstable();
    }
    // Two bags of one session may both have recorded a topic (a node's own recorder and a
    // system-wide one): the same message twice would double its transition.
    session.steps.dedup_by(|a, b| {
        a.log_time == b.log_time && a.msg.episode == b.msg.episode && a.msg.step == b.msg.step
    });
    session
        .status
        .dedup_by(|a, b| a.0 == b.0 && a.1.updates == b.1.updates);
    Ok(session)
}

/// Whether a bag topic is a policy node's take-over input: a `std_msgs/Float64MultiArray`
/// named `…/intervention` (`/egtqc_policy/intervention`, or under a namespace).
pub fn is_intervention_topic(name: &str, type_name: &str) -> bool {
    name.ends_with("/intervention") && type_name == "std_msgs/msg/Float64MultiArray"
}

/// Transitions of `episode` whose action a human commanded: the command after an
/// observation is the human's when a take-over message (`times`, sorted log times) came at
/// most `timeout` seconds before that observation was logged, as the node's
/// `intervention_timeout` decides.
pub fn intervened_steps(episode: &Episode, times: &[u64], timeout: f64) -> usize {
    let window = (timeout.max(0.0) * 1e9) as u64;
    let fresh = |at: u64| {
        let before = times.partition_point(|&t| t <= at);
        before > 0 && at - times[before - 1] <= window
    };
    episode
        .steps
        .windows(2)
        .filter(|w| fresh(w[0].log_time))
        .count()
}

/// Splits log-ordered steps into maximal runs of consecutive steps of one episode; a gap (a
/// lost message) or a new episode starts a new run.
pub fn split_episodes(steps: &[RecordedStep]) -> Vec<Episode> {
    let mut out: Vec<Episode> = Vec::new();
    for s in steps {
        let continues = out.last().and_then(|e| e.steps.last()).is_some_and(|p| {
            p.msg.episode == s.msg.episode
                && p.msg.step.checked_add(1) == Some(s.msg.step)
                && !(p.msg.terminated || p.msg.truncated)
        });
        match out.last_mut() {
            Some(e) if continues => e.steps.push(s.clone()),
            _ => out.push(Episode {
                episode: s.msg.episode,
                steps: vec![s.clone()],
            }),
        }
    }
    out
}

/// Sizes a session must have for a task: observation, action and (goal tasks) goal.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TaskShape {
    /// Task name, for messages.
    pub task: String,
    /// Flat observation size.
    pub obs_dim: usize,
    /// Action size.
    pub act_dim: usize,
    /// Goal size of a goal task.
    pub goal_dim: Option<usize>,
}

fn check_len(
    s: &Observation,
    field: &'static str,
    values: &[f64],
    expected: usize,
    task: &str,
) -> Result<(), SessionError> {
    if values.len() != expected {
        return Err(SessionError::Size {
            episode: s.episode,
            step: s.step,
            field,
            got: values.len(),
            expected,
            task: task.to_string(),
        });
    }
    if values.iter().any(|v| !v.is_finite()) {
        return Err(SessionError::NonFinite {
            episode: s.episode,
            step: s.step,
            field,
        });
    }
    Ok(())
}

/// Checks every step of `episodes` against `shape`: observation and goals on every step, the
/// applied action on every step after a run's first.
///
/// # Errors
/// [`SessionError::Size`] or [`SessionError::NonFinite`] for the first offending step.
pub fn check_shape(episodes: &[Episode], shape: &TaskShape) -> Result<(), SessionError> {
    for e in episodes {
        for (i, s) in e.steps.iter().enumerate() {
            let m = &s.msg;
            check_len(m, "observation", &m.observation, shape.obs_dim, &shape.task)?;
            if let Some(g) = shape.goal_dim {
                check_len(m, "achieved_goal", &m.achieved_goal, g, &shape.task)?;
                check_len(m, "desired_goal", &m.desired_goal, g, &shape.task)?;
            }
            if i > 0 {
                check_len(
                    m,
                    "applied_action",
                    &m.applied_action,
                    shape.act_dim,
                    &shape.task,
                )?;
                if !m.reward.is_finite() {
                    return Err(SessionError::NonFinite {
                        episode: m.episode,
                        step: m.step,
                        field: "reward",
                    });
                }
            }
        }
    }
    Ok(())
}

pub use egtqc_core::env::unscale_action;

/// Recorded episodes (the robot's control steps, consecutive within each) as the steps of a
/// policy trained with a time feature or action repeat ([`PolicySteps`]): each episode's
/// policy steps, split where a block of repeated actions was broken (another action applied
/// inside it: a watchdog's zeros, a take-over), since no transition spans that, as the
/// policy node learns it. The steps inside a block are dropped, and so is a block the
/// recording ends inside; a policy step keeps the log time of the robot step that closed it.
pub fn policy_episodes(episodes: &[Episode], steps: &mut PolicySteps) -> Vec<Episode> {
    let mut out = Vec::new();
    for e in episodes {
        steps.forget();
        let mut run: Option<Episode> = None;
        for s in &e.steps {
            let RobotStep::Policy { msg, broken } = steps.observe(&s.msg) else {
                continue;
            };
            let step = RecordedStep {
                log_time: s.log_time,
                msg,
            };
            match run.as_mut() {
                Some(r) if !broken => r.steps.push(step),
                _ => {
                    out.extend(run.take());
                    run = Some(Episode {
                        episode: e.episode,
                        steps: vec![step],
                    });
                }
            }
        }
        out.extend(run);
    }
    out
}

/// Recorded episodes as a [`TransitionSource`] for `train --from-bag`: (obs_t,
/// applied_action_{t+1} mapped back to [−1, 1], reward_{t+1}, obs_{t+1}, flags_{t+1}); goal
/// tasks with their goals, and a run that was cut before its end is abandoned (HER samples
/// whole episodes only). For a run with a time feature or action repeat the robot's steps
/// become its policy's first ([`policy_episodes`]).
#[derive(Clone, Debug)]
pub struct RecordedEpisodes {
    /// The robot's episodes, as recorded.
    pub episodes: Vec<Episode>,
    /// The run they fill.
    train: TrainConfig,
}

impl RecordedEpisodes {
    /// The episodes for a run of `train` (the ones the recording holds, or its policy's
    /// steps when `train` sets a time feature or action repeat).
    pub fn for_run(episodes: Vec<Episode>, train: &TrainConfig) -> Self {
        Self {
            episodes,
            train: train.clone(),
        }
    }

    /// The episodes as the run's policy steps, checked at the robot's sizes first when they
    /// are turned (so an error names what the robot recorded).
    fn policy_steps(
        &self,
        spec: &EnvSpec,
        goal_dim: Option<usize>,
    ) -> Result<Cow<'_, [Episode]>, SourceError> {
        let Some(mut steps) = PolicySteps::for_run(&self.train, spec.max_episode_steps)? else {
            return Ok(Cow::Borrowed(&self.episodes));
        };
        let robot = TaskShape {
            task: spec.name.clone(),
            obs_dim: self.train.robot_obs_dim(spec.obs_dim),
            act_dim: spec.act_dim(),
            goal_dim,
        };
        check_shape(&self.episodes, &robot)?;
        Ok(Cow::Owned(policy_episodes(&self.episodes, &mut steps)))
    }
}

impl TransitionSource for RecordedEpisodes {
    fn fill(
        &self,
        memory: &mut Memory,
        spec: &EnvSpec,
        goal_dim: Option<usize>,
    ) -> Result<u64, SourceError> {
        let episodes = self.policy_steps(spec, goal_dim)?;
        check_shape(
            &episodes,
            &TaskShape {
                task: spec.name.clone(),
                obs_dim: spec.obs_dim,
                act_dim: spec.act_dim(),
                goal_dim,
            },
        )?;
        let f32s = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<f32>>();
        let mut unit = vec![0.0f32; spec.act_dim()];
        let mut stored = 0u64;
        for e in episodes.iter().filter(|e| !e.is_empty()) {
            for w in e.steps.windows(2) {
                let (s, n) = (&w[0].msg, &w[1].msg);
                spec.unscale_action(&n.applied_action, &mut unit);
                let (obs, next) = (f32s(&s.observation), f32s(&n.observation));
                let (achieved, desired, next_achieved) = (
                    f32s(&s.achieved_goal),
                    f32s(&s.desired_goal),
                    f32s(&n.achieved_goal),
                );
                let goals = goal_dim.map(|_| StepGoals {
                    achieved: &achieved,
                    desired: &desired,
                    next_achieved: &next_achieved,
                });
                memory.push(
                    &obs,
                    &unit,
                    n.reward as f32,
                    &next,
                    n.terminated,
                    n.truncated,
                    goals,
                )?;
                stored += 1;
            }
            if !e.is_done() {
                memory.abandon_episode();
            }
        }
        Ok(stored)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn step(episode: u32, step: u32, reward: f64, done: bool) -> RecordedStep {
        RecordedStep {
            log_time: u64::from(episode * 100 + step),
            msg: Observation {
                episode,
                step,
                reward,
                truncated: done,
                ..Observation::default()
            },
        }
    }

    /// A recorded episode of 7 robot steps under action repeat 2 with the time feature:
    /// policy steps at 0, 2, 4, 6 with the pairs' rewards summed and the time left appended;
    /// an action changed inside the pair closing at 4 splits the policy episode there.
    #[test]
    fn recorded_robot_steps_become_the_policy_steps_of_a_wrapped_run() {
        let mut train = egtqc_core::run_config::RunConfig::parse(
            "[train]\ntask = \"pendulum\"\nsteps = 10\n",
            "t.toml",
        )
        .unwrap()
        .train;
        train.time_feature = true;
        train.action_repeat = 2;
        let mut steps = PolicySteps::for_run(&train, 4).unwrap().unwrap();
        let robot: Vec<RecordedStep> = (0..7)
            .map(|t| {
                let mut s = step(0, t, f64::from(t), t == 6);
                s.msg.observation = vec![f64::from(t)];
                s.msg.applied_action = match t {
                    0 => vec![],
                    4 => vec![-1.0],
                    _ => vec![1.0],
                };
                s
            })
            .collect();
        let episodes = split_episodes(&robot);
        assert_eq!(episodes.len(), 1);
        let policy = policy_episodes(&episodes, &mut steps);
        let view = |e: &Episode| -> Vec<(u32, f64, Vec<f64>)> {
            e.steps
                .iter()
                .map(|s| (s.msg.step, s.msg.reward, s.msg.observation.clone()))
                .collect()
        };
        assert_eq!(policy.len(), 2, "{policy:?}");
        assert_eq!(
            view(&policy[0]),
            [(0, 0.0, vec![0.0, 1.0]), (1, 3.0, vec![2.0, 0.75])]
        );
        // The broken pair (3, 4) begins a run of its own; its log time is step 4's.
        assert_eq!(
            view(&policy[1]),
            [(2, 7.0, vec![4.0, 0.5]), (3, 11.0, vec![6.0, 0.25])]
        );
        assert_eq!(policy[1].steps[0].log_time, robot[4].log_time);
        assert!(policy[1].is_done() && !policy[0].is_done());
        assert_eq!(policy[1].steps[1].msg.applied_action, [1.0]);
    }

    #[test]
    fn a_transition_is_the_humans_while_the_last_take_over_message_is_fresh() {
        // Steps logged every second (ns below are seconds here), a 2.5 s timeout.
        let steps: Vec<RecordedStep> = (0..8)
            .map(|k| RecordedStep {
                log_time: k * 1_000_000_000,
                ..step(0, k as u32, 0.0, false)
            })
            .collect();
        let episode = &split_episodes(&steps)[0];
        let s = |t: f64| (t * 1e9) as u64;
        // Messages at 0.5 s and 1.5 s: the commands after the observations at 1, 2, 3 and 4 s.
        assert_eq!(intervened_steps(episode, &[s(0.5), s(1.5)], 2.5), 4);
        // At an observation's own log time it counts; none at all, none counted.
        assert_eq!(intervened_steps(episode, &[s(6.0)], 0.0), 1);
        assert_eq!(intervened_steps(episode, &[], 2.5), 0);
        assert!(is_intervention_topic(
            "/robot1/egtqc_policy/intervention",
            "std_msgs/msg/Float64MultiArray"
        ));
        assert!(!is_intervention_topic(
            "/intervention",
            "sensor_msgs/msg/Joy"
        ));
    }

    #[test]
    fn runs_split_at_gaps_new_episodes_and_ends() {
        let steps = vec![
            step(0, 0, 0.0, false),
            step(0, 1, 1.0, false),
            step(0, 2, 2.0, true),
            step(1, 0, 0.0, false),
            step(1, 1, 5.0, false),
            step(1, 3, 7.0, false), // step 2 lost
            step(1, 4, 1.0, true),
        ];
        let eps = split_episodes(&steps);
        assert_eq!(eps.len(), 3);
        assert!(eps[0].is_complete() && !eps[1].is_complete() && !eps[2].is_complete());
        assert_eq!(eps[0].undiscounted_return(), 3.0);
        assert_eq!(eps[0].returns_to_go(0.5), vec![2.0, 2.0]);
        assert_eq!(eps[1].len(), 1);
        assert!(eps[2].is_done());
    }

    #[test]
    fn unscale_inverts_scale_and_clamps() {
        let spec = egtqc_core::env::EnvSpec {
            name: "t".into(),
            obs_dim: 1,
            action_low: vec![-2.0, 0.0],
            action_high: vec![2.0, 10.0],
            max_episode_steps: 1,
        };
        let mut task = [0.0; 2];
        spec.scale_action(&[0.25, -0.5], &mut task);
        let mut unit = [0.0f32; 2];
        unscale_action(&task, &spec.action_low, &spec.action_high, &mut unit);
        assert!((unit[0] - 0.25).abs() < 1e-6 && (unit[1] + 0.5).abs() < 1e-6);
        unscale_action(&[5.0, -1.0], &spec.action_low, &spec.action_high, &mut unit);
        assert_eq!(unit, [1.0, -1.0]);
    }
}
