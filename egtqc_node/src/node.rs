//! The ROS 2 side of `egtqc_policy`: observation in, command out, the inference service, the
//! status and diagnostics topics, checkpoint saving, and the watchdog.
//!
//! The loop is event-driven (mio): an observation or a request is handled as soon as DDS
//! delivers it, which is what keeps the `get_action` round trip well under a millisecond.
//! Periodic work (status, diagnostics, watchdog, picking up new weights) runs on a 10 ms
//! poll timeout.

use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::sync::mpsc::Receiver;
use std::time::{Duration, Instant};

use anyhow::{bail, Context as _, Result};
use egtqc_bag::{QosSummary, Recorder, RecorderOptions, TopicId};
use egtqc_core::checkpoint;
use egtqc_core::memory::Memory;
use egtqc_core::rng::Rng;
use egtqc_msgs::srv::{GetAction, Trigger};
use egtqc_msgs::{
    DiagnosticLevel, Float64MultiArray, GetActionResponse, Header, KeyValue, LearnerStatus,
    Observation, Time, TriggerResponse,
};
use egtqc_ros::params::{self, ParamSpec};
use egtqc_ros::qos::{control_loop_profile, default_profile};
use egtqc_ros::{diagnostics, open_context, topics, Network, NodeSetup, RosNode, Stop, Throttle};
use ros2_client::{ParameterValue, RmwRequestId};
use rustdds::mio1::{Events, Interest, Poll, Token};

use crate::online::{LearnerStats, OnlineLearner, OnlineOptions};
use crate::policy::{Policy, Snapshot};
use crate::transitions::TransitionBuilder;

/// How the node is started.
#[derive(Clone, Debug)]
pub struct PolicyOptions {
    /// Expected task; must match the checkpoint's when given.
    pub task: Option<String>,
    pub checkpoint: PathBuf,
    pub domain_id: u16,
    pub network: Network,
    pub duration: Option<Duration>,
    pub record: Option<PathBuf>,
    pub seed: u64,
    /// Threads of the learner's matrix products.
    pub learner_threads: usize,
    /// New actor weights are served every this many updates.
    pub sync_interval: u64,
}

fn read_only(_: &ParameterValue) -> Result<(), String> {
    Err("read-only: restart the node to use another checkpoint".into())
}

fn non_negative_int(value: &ParameterValue) -> Result<(), String> {
    match value {
        ParameterValue::Integer(i) if (0..=64).contains(i) => Ok(()),
        other => Err(format!("must be an integer in 0..=64, got {other:?}")),
    }
}

/// The parameters `ros2 param` sees, with their defaults.
pub fn parameters(checkpoint: &str, action_low: &[f64], action_high: &[f64]) -> Vec<ParamSpec> {
    vec![
        ParamSpec::new("checkpoint", ParameterValue::String(checkpoint.into()))
            .with_check(read_only),
        ParamSpec::new("deterministic", ParameterValue::Boolean(false)),
        ParamSpec::new("learning", ParameterValue::Boolean(true)),
        ParamSpec::new("updates_per_step", ParameterValue::Integer(1)).with_check(non_negative_int),
        ParamSpec::new("watchdog_timeout", ParameterValue::Double(0.5))
            .with_check(params::positive),
        ParamSpec::new(
            "action_low",
            ParameterValue::DoubleArray(action_low.to_vec()),
        ),
        ParamSpec::new(
            "action_high",
            ParameterValue::DoubleArray(action_high.to_vec()),
        ),
        ParamSpec::new("save_directory", ParameterValue::String(String::new())),
        ParamSpec::new("save_on_exit", ParameterValue::Boolean(true)),
    ]
}

/// What a run did, printed as JSON when the node exits.
#[derive(Clone, Debug, Default)]
pub struct RunSummary {
    pub observations: u64,
    pub rejected_observations: u64,
    pub commands: u64,
    pub requests: u64,
    pub rejected_requests: u64,
    pub watchdog_events: u64,
    pub policy_version: u64,
    pub recorded_messages: u64,
    pub saved_checkpoint: Option<PathBuf>,
    pub stats: LearnerStats,
}

impl RunSummary {
    pub fn to_json(&self) -> String {
        let s = &self.stats;
        format!(
            "{{\"node\":\"egtqc_policy\",\"observations\":{},\"rejected_observations\":{},\
             \"commands\":{},\"requests\":{},\"rejected_requests\":{},\"watchdog_events\":{},\
             \"policy_version\":{},\"updates\":{},\"buffer_size\":{},\"transitions\":{},\
             \"dropped_transitions\":{},\"recorded_messages\":{},\"saved_checkpoint\":{},\"gamma_h\":{},\"alpha\":{}}}",
            self.observations,
            self.rejected_observations,
            self.commands,
            self.requests,
            self.rejected_requests,
            self.watchdog_events,
            self.policy_version,
            s.updates,
            s.buffer_size,
            s.transitions,
            s.dropped_transitions,
            self.recorded_messages,
            match &self.saved_checkpoint {
                Some(p) => format!("{:?}", p.display().to_string()),
                None => "null".to_string(),
            },
            s.gamma_h,
            s.alpha
        )
    }
}

/// The checkpoint and task facts the node starts from.
pub struct Loaded {
    pub checkpoint: checkpoint::Checkpoint,
    pub task: String,
    pub spec: egtqc_core::env::EnvSpec,
    pub goal_dim: usize,
}

/// Loads the checkpoint and checks it against `expected_task`.
///
/// # Errors
/// Unreadable or corrupt checkpoint, a task mismatch, or a task that cannot be built.
pub fn load(checkpoint_dir: &std::path::Path, expected_task: Option<&str>) -> Result<Loaded> {
    let ckpt = checkpoint::load(checkpoint_dir)
        .with_context(|| format!("loading checkpoint {}", checkpoint_dir.display()))?;
    let task = ckpt.meta.config.train.task.clone();
    if let Some(t) = expected_task {
        if t != task {
            bail!("--task {t} but the checkpoint was trained on {task}");
        }
    }
    let env = egtqc_tasks::make(&task).with_context(|| format!("task {task}"))?;
    let spec = env.spec().clone();
    let goal_dim = env.as_goal_env().map_or(0, |g| g.goal_dim());
    if ckpt.meta.obs_dim != spec.obs_dim + goal_dim || ckpt.meta.act_dim != spec.act_dim() {
        bail!(
            "checkpoint networks take {}→{} values, task {task} has {}+{}→{}",
            ckpt.meta.obs_dim,
            ckpt.meta.act_dim,
            spec.obs_dim,
            goal_dim,
            spec.act_dim()
        );
    }
    Ok(Loaded {
        checkpoint: ckpt,
        task,
        spec,
        goal_dim,
    })
}

struct Pending {
    id: RmwRequestId,
    reply: Receiver<Result<PathBuf, String>>,
}

/// Runs the node until SIGINT/SIGTERM or the end of `opts.duration`.
///
/// # Errors
/// Checkpoint, task or DDS setup failures.
pub fn run(opts: &PolicyOptions, loaded: Loaded, setup: NodeSetup) -> Result<RunSummary> {
    let stop = Stop::install(opts.duration)?;
    let Loaded {
        checkpoint: ckpt,
        task,
        spec,
        goal_dim,
    } = loaded;
    let config = ckpt.meta.config.clone();
    let mut policy = Policy::new(
        Snapshot::of(&ckpt.learner, 1),
        spec.clone(),
        goal_dim,
        config.learner.kept_atoms(),
    );
    // Continue on the experience the checkpoint was trained with (plain or hindsight): a
    // fresh, tiny buffer with updates on every step overfits and undoes the training.
    let mut ckpt = ckpt;
    let mut memory = match ckpt.take_memory() {
        Some(m) => m,
        None => Memory::new(
            config.train.buffer_size,
            spec.obs_dim,
            spec.act_dim(),
            (goal_dim > 0).then_some(goal_dim),
            config.train.her.unwrap_or_default(),
        ),
    };
    // A checkpoint saved inside an episode holds its first steps; what the node sees next
    // belongs to other episodes, and relabelling must not join the two.
    memory.abandon_episode();
    tracing::info!(
        "online learning starts with {} stored transitions",
        memory.len()
    );
    let goal_env = if goal_dim > 0 {
        Some(egtqc_tasks::make(&task)?)
    } else {
        None
    };

    let context = open_context(opts.domain_id, &opts.network)?;
    let mut node = RosNode::create(&context, setup)?;
    let n = node.node();
    let learner = OnlineLearner::spawn(
        ckpt.learner,
        memory,
        config,
        goal_env,
        OnlineOptions {
            initial_version: 1,
            learning: params::get_bool(n, "learning", true),
            updates_per_step: params::get_i64(n, "updates_per_step", 1).max(0) as u64,
            sync_interval: opts.sync_interval,
            threads: opts.learner_threads,
            channel: 4096,
            seed: opts.seed ^ 0x5eed,
        },
    )?;
    let mut observations =
        node.subscription::<Observation>(topics::OBSERVATION, default_profile())?;
    let commands = node.publisher::<Float64MultiArray>(topics::COMMANDS, control_loop_profile())?;
    let status_pub = node.publisher::<LearnerStatus>(topics::STATUS, default_profile())?;
    let diagnostics_pub =
        node.publisher::<egtqc_msgs::DiagnosticArray>(topics::DIAGNOSTICS, default_profile())?;
    let mut get_action = node.server::<GetAction>(topics::GET_ACTION, default_profile())?;
    let mut save = node.server::<Trigger>(topics::SAVE_CHECKPOINT, default_profile())?;
    node.start_spinner()?;
    let recording = match &opts.record {
        Some(dir) => Some(Recording::create(&dir.join(topics::POLICY_NODE))?),
        None => None,
    };
    let mut record_warn = Throttle::new(Duration::from_secs(1));

    let mut poll = Poll::new()?;
    const OBS: Token = Token(0);
    const GET: Token = Token(1);
    const SAVE: Token = Token(2);
    poll.registry()
        .register(&mut observations, OBS, Interest::READABLE)?;
    poll.registry()
        .register(&mut get_action, GET, Interest::READABLE)?;
    poll.registry()
        .register(&mut save, SAVE, Interest::READABLE)?;
    let mut events = Events::with_capacity(64);

    tracing::info!(
        "egtqc_policy {} on ROS domain {} ({:?}): task {task}, checkpoint {}",
        node.fully_qualified_name(),
        opts.domain_id,
        opts.network,
        opts.checkpoint.display()
    );

    let mut rng = Rng::seed_from_u64(opts.seed);
    let mut builder = TransitionBuilder::new(spec.clone(), goal_dim);
    let mut summary = RunSummary::default();
    let mut warn = Throttle::new(Duration::from_secs(1));
    let mut pending: Vec<Pending> = Vec::new();
    let mut last_obs: Option<Instant> = None;
    let mut stale = false;
    let mut last_watchdog_command = Instant::now();
    let mut next_status = Instant::now();
    let mut next_diagnostics = Instant::now() + Duration::from_secs(1);
    let started = Instant::now();
    let zero = vec![0.0; spec.act_dim()];

    while !stop.should_stop() {
        match poll.poll(&mut events, Some(Duration::from_millis(10))) {
            // A signal (the SIGTERM that stops us) interrupts the wait: not an error.
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e).context("waiting for DDS events"),
            Ok(()) => {}
        }
        let now = Instant::now();
        let n = node.node();
        let deterministic = params::get_bool(n, "deterministic", false);
        learner
            .shared()
            .learning
            .store(params::get_bool(n, "learning", true), Ordering::Relaxed);
        learner.shared().updates_per_step.store(
            params::get_i64(n, "updates_per_step", 1).max(0) as u64,
            Ordering::Relaxed,
        );
        let watchdog = Duration::from_secs_f64(params::get_f64(n, "watchdog_timeout", 0.5));
        let limits = (
            params::get_f64_array(n, "action_low"),
            params::get_f64_array(n, "action_high"),
        );
        if let Some(snapshot) = learner.take_snapshot() {
            policy.swap(snapshot);
        }

        // Observations: store the transition, act on all but terminal ones.
        loop {
            let msg = match observations.take() {
                Ok(Some((msg, _))) => msg,
                Ok(None) => break,
                Err(e) => {
                    summary.rejected_observations += 1;
                    if let Some(k) = warn.allow(now) {
                        tracing::warn!("undecodable observation ({k} more suppressed): {e:?}");
                    }
                    continue;
                }
            };
            summary.observations += 1;
            last_obs = Some(now);
            stale = false;
            match builder.observe(&msg) {
                Ok(event) => {
                    learner.offer(event);
                }
                Err(e) => {
                    summary.rejected_observations += 1;
                    if let Some(k) = warn.allow(now) {
                        tracing::warn!("rejected observation ({k} more suppressed): {e}");
                    }
                    continue;
                }
            }
            if msg.terminated || msg.truncated {
                continue;
            }
            match policy.decide(&msg.observation, &msg.desired_goal, deterministic, &mut rng) {
                Ok(d) => {
                    let command = Float64MultiArray::from_vec(clip(d.action, &limits));
                    if let Some(rec) = &recording {
                        rec.record(rec.commands, &command, &mut record_warn);
                    }
                    if commands.publish(command).is_ok() {
                        summary.commands += 1;
                    }
                }
                Err(e) => {
                    if let Some(k) = warn.allow(now) {
                        tracing::warn!("no action for observation ({k} more suppressed): {e}");
                    }
                }
            }
        }

        // Inference requests.
        while let Ok(Some((id, req))) = get_action.receive_request() {
            summary.requests += 1;
            let response = match policy.decide(
                &req.observation,
                &req.desired_goal,
                req.deterministic,
                &mut rng,
            ) {
                Ok(d) => GetActionResponse {
                    success: true,
                    message: String::new(),
                    action: clip(d.action, &limits),
                    return_mean: d.return_mean,
                    return_std: d.return_std,
                    return_atoms: d.atoms,
                    policy_version: d.version,
                },
                Err(e) => {
                    summary.rejected_requests += 1;
                    GetActionResponse::rejected(e.to_string(), policy.version())
                }
            };
            if let Err(e) = get_action.send_response(id, response) {
                tracing::warn!("get_action response not sent: {e:?}");
            }
        }

        // Checkpoint requests: answered when the learner thread has written the files.
        while let Ok(Some((id, _))) = save.receive_request() {
            let dir = match params::get_string(n, "save_directory", "") {
                d if d.is_empty() => default_save_dir(&opts.checkpoint),
                d => PathBuf::from(d),
            };
            pending.push(Pending {
                id,
                reply: learner.request_save(&dir),
            });
        }
        pending.retain(|p| match p.reply.try_recv() {
            Ok(result) => {
                let response = match result {
                    Ok(dir) => TriggerResponse {
                        success: true,
                        message: format!("saved {}", dir.display()),
                    },
                    Err(e) => TriggerResponse {
                        success: false,
                        message: e,
                    },
                };
                if let Err(e) = save.send_response(p.id, response) {
                    tracing::warn!("save_checkpoint response not sent: {e:?}");
                }
                false
            }
            Err(std::sync::mpsc::TryRecvError::Empty) => true,
            Err(std::sync::mpsc::TryRecvError::Disconnected) => {
                let _ = save.send_response(
                    p.id,
                    TriggerResponse {
                        success: false,
                        message: "the learner stopped".into(),
                    },
                );
                false
            }
        });

        // Watchdog: no fresh observation → the safe (zero) command, repeated each timeout.
        let since = now.duration_since(last_obs.unwrap_or(started));
        if since > watchdog && now.duration_since(last_watchdog_command) > watchdog {
            if !stale {
                summary.watchdog_events += 1;
                tracing::warn!(
                    "no observation for {:.2} s: commanding zeros",
                    since.as_secs_f64()
                );
            }
            stale = true;
            last_watchdog_command = now;
            let _ = commands.publish(Float64MultiArray::from_vec(zero.clone()));
        }

        if now >= next_status {
            next_status = now + Duration::from_millis(500);
            let s = learner.shared().stats();
            let status = LearnerStatus {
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
                policy_version: policy.version(),
                learning: learner.shared().learning.load(Ordering::Relaxed),
            };
            if let Some(rec) = &recording {
                rec.record(rec.status, &status, &mut record_warn);
            }
            let _ = status_pub.publish(status);
        }
        if now >= next_diagnostics {
            next_diagnostics = now + Duration::from_secs(1);
            let s = learner.shared().stats();
            let (level, message) = if stale {
                (
                    DiagnosticLevel::Warn,
                    "observations are stale: commanding zeros".to_string(),
                )
            } else if summary.rejected_observations + summary.rejected_requests > 0 {
                (
                    DiagnosticLevel::Warn,
                    "malformed observations or requests were rejected".to_string(),
                )
            } else {
                (DiagnosticLevel::Ok, "serving".to_string())
            };
            let values = vec![
                KeyValue::new("task", &task),
                KeyValue::new("policy_version", policy.version()),
                KeyValue::new("observations", summary.observations),
                KeyValue::new("rejected_observations", summary.rejected_observations),
                KeyValue::new("commands", summary.commands),
                KeyValue::new("requests", summary.requests),
                KeyValue::new("rejected_requests", summary.rejected_requests),
                KeyValue::new("watchdog_events", summary.watchdog_events),
                KeyValue::new("updates", s.updates),
                KeyValue::new("buffer_size", s.buffer_size),
                KeyValue::new("dropped_transitions", s.dropped_transitions),
                KeyValue::new("skipped_updates", s.skipped_updates),
                KeyValue::new("stream_gaps", s.gaps),
            ];
            let array = diagnostics::array(vec![diagnostics::status(
                level,
                "egtqc_policy: policy",
                message,
                &task,
                values,
            )]);
            if let Some(rec) = &recording {
                rec.record(rec.diagnostics, &array, &mut record_warn);
            }
            let _ = diagnostics_pub.publish(array);
        }
    }

    summary.policy_version = policy.version();
    summary.stats = learner.shared().stats();
    // What was learned online is worth keeping: save it on a clean shutdown.
    let n = node.node();
    if params::get_bool(n, "save_on_exit", true) && summary.stats.updates > 0 {
        let dir = match params::get_string(n, "save_directory", "") {
            d if d.is_empty() => default_save_dir(&opts.checkpoint),
            d => PathBuf::from(d),
        };
        match learner
            .request_save(&dir)
            .recv_timeout(Duration::from_secs(120))
        {
            Ok(Ok(dir)) => {
                tracing::info!("saved the online checkpoint to {}", dir.display());
                summary.saved_checkpoint = Some(dir);
            }
            Ok(Err(e)) => tracing::error!("could not save the online checkpoint: {e}"),
            Err(_) => tracing::error!("the learner did not save the online checkpoint in time"),
        }
    }
    learner.stop();
    if let Some(rec) = recording {
        let stats = rec.recorder.finish().context("finishing the bag")?;
        summary.recorded_messages = stats.bag.message_count;
        tracing::info!(
            "recorded {} messages into {}",
            stats.bag.message_count,
            stats.bag.folder.display()
        );
    }
    Ok(summary)
}

/// The node's own bag: the commands it sent, its learner status and diagnostics (the
/// observations are in the bridge's bag).
struct Recording {
    recorder: Recorder,
    commands: TopicId,
    status: TopicId,
    diagnostics: TopicId,
}

impl Recording {
    fn create(dir: &std::path::Path) -> Result<Self> {
        let recorder = Recorder::create(dir, RecorderOptions::default())
            .with_context(|| format!("creating the bag {}", dir.display()))?;
        let q = QosSummary::default;
        Ok(Self {
            commands: recorder.add_topic::<Float64MultiArray>(topics::COMMANDS, q())?,
            status: recorder
                .add_topic::<LearnerStatus>(&format!("/{}/status", topics::POLICY_NODE), q())?,
            diagnostics: recorder
                .add_topic::<egtqc_msgs::DiagnosticArray>(topics::DIAGNOSTICS, q())?,
            recorder,
        })
    }

    fn record<T: egtqc_msgs::RosType>(&self, topic: TopicId, msg: &T, throttle: &mut Throttle) {
        if let Err(e) = self.recorder.record(topic, Time::now().as_nanos(), msg) {
            if let Some(n) = throttle.allow(Instant::now()) {
                tracing::error!("recording failed ({n} more suppressed): {e}");
            }
        }
    }
}

/// Where `save_checkpoint` writes by default: next to the served checkpoint, never over it.
pub fn default_save_dir(checkpoint: &std::path::Path) -> PathBuf {
    let name = checkpoint
        .file_name()
        .map_or("checkpoint".into(), |n| n.to_string_lossy().into_owned());
    checkpoint.with_file_name(format!("{name}-online"))
}

/// Clips to the `action_low`/`action_high` parameters when they fit the action.
fn clip(mut action: Vec<f64>, (low, high): &(Vec<f64>, Vec<f64>)) -> Vec<f64> {
    if low.len() == action.len() && high.len() == action.len() {
        for ((a, &lo), &hi) in action.iter_mut().zip(low).zip(high) {
            if lo <= hi {
                *a = a.clamp(lo, hi);
            }
        }
    }
    action
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clipping_and_save_dirs() {
        let limits = (vec![-1.0, 0.0], vec![1.0, 0.5]);
        assert_eq!(clip(vec![2.0, 0.7], &limits), [1.0, 0.5]);
        assert_eq!(
            clip(vec![2.0], &limits),
            [2.0],
            "limits of another size are ignored"
        );
        assert_eq!(
            default_save_dir(std::path::Path::new("runs/demo/checkpoint")),
            PathBuf::from("runs/demo/checkpoint-online")
        );
    }
}
