//! The ROS 2 side of the bridge: entities, pacing, diagnostics.
//!
//! Pacing: in real time (default) a tick runs every control period of the task, and late
//! ticks are measured ([`LoopTiming`]). With `realtime` off the bridge runs in lockstep: it
//! steps as soon as a new command arrives (or the watchdog timeout passes), so a policy node
//! drives it as fast as both can go; until the first command arrives it free-runs.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context as _, Result};
use egtqc_bag::{QosSummary, Recorder, RecorderOptions, TopicId};
use egtqc_msgs::srv::Trigger;
use egtqc_msgs::{
    Clock, DiagnosticLevel, Float64MultiArray, JointState, KeyValue, Observation, TriggerResponse,
};
use egtqc_ros::diagnostics;
use egtqc_ros::params::{self, ParamSpec};
use egtqc_ros::qos::{control_loop_profile, default_profile};
use egtqc_ros::topics;
use egtqc_ros::{open_context, Network, NodeSetup, RosNode, Stop, Throttle};
use ros2_client::{ParameterValue, Publisher};

use crate::bridge::Bridge;
use crate::timing::{LoopTiming, TimingSummary};

/// How the bridge is started.
#[derive(Clone, Debug)]
pub struct BridgeOptions {
    pub task: String,
    pub seed: u64,
    pub domain_id: u16,
    pub network: Network,
    pub duration: Option<Duration>,
    pub record: Option<PathBuf>,
}

/// The parameters `ros2 param` sees, with their defaults.
pub fn parameters(realtime: bool) -> Vec<ParamSpec> {
    vec![
        ParamSpec::new("realtime", ParameterValue::Boolean(realtime)),
        ParamSpec::new("real_time_factor", ParameterValue::Double(1.0))
            .with_check(params::positive),
        ParamSpec::new("command_timeout", ParameterValue::Double(0.5)).with_check(params::positive),
    ]
}

/// What a run did, printed as JSON when the bridge exits.
#[derive(Clone, Debug, Default)]
pub struct RunSummary {
    pub steps: u64,
    pub episodes: u64,
    pub commands_accepted: u64,
    pub commands_rejected: u64,
    pub watchdog_steps: u64,
    pub malformed: u64,
    pub publish_failures: u64,
    pub recorded_messages: u64,
    pub recording_dropped: u64,
    pub timing: TimingSummary,
}

impl RunSummary {
    /// One JSON object (hand-written: the bridge has no JSON dependency to spare).
    pub fn to_json(&self) -> String {
        format!(
            "{{\"node\":\"sim_bridge\",\"steps\":{},\"episodes\":{},\"commands_accepted\":{},\
             \"commands_rejected\":{},\"watchdog_steps\":{},\"malformed\":{},\
             \"publish_failures\":{},\"recorded_messages\":{},\"recording_dropped\":{},\"ticks\":{},\"late_p50_us\":{:.1},\"late_p99_us\":{:.1},\
             \"late_max_us\":{:.1},\"overruns\":{}}}",
            self.steps,
            self.episodes,
            self.commands_accepted,
            self.commands_rejected,
            self.watchdog_steps,
            self.malformed,
            self.publish_failures,
            self.recorded_messages,
            self.recording_dropped,
            self.timing.ticks,
            self.timing.p50_us,
            self.timing.p99_us,
            self.timing.max_us,
            self.timing.overruns
        )
    }
}

/// The session bag: what the bridge published and the commands it accepted.
struct Recording {
    recorder: Recorder,
    observation: TopicId,
    joint_states: TopicId,
    clock: TopicId,
    commands: TopicId,
    diagnostics: TopicId,
}

impl Recording {
    fn create(dir: &Path) -> Result<Self> {
        let recorder = Recorder::create(dir, RecorderOptions::default())
            .with_context(|| format!("creating the bag {}", dir.display()))?;
        let q = QosSummary::default;
        Ok(Self {
            observation: recorder.add_topic::<Observation>(topics::OBSERVATION, q())?,
            joint_states: recorder.add_topic::<JointState>(topics::JOINT_STATES, q())?,
            clock: recorder.add_topic::<Clock>(topics::CLOCK, q())?,
            commands: recorder.add_topic::<Float64MultiArray>(topics::COMMANDS, q())?,
            diagnostics: recorder
                .add_topic::<egtqc_msgs::DiagnosticArray>(topics::DIAGNOSTICS, q())?,
            recorder,
        })
    }

    /// Records without blocking; failures (a dead recorder) are logged, rate-limited.
    fn record<T: egtqc_msgs::RosType>(&self, topic: TopicId, msg: &T, throttle: &mut Throttle) {
        if let Err(e) = self.recorder.record(topic, now_ns(), msg) {
            if let Some(n) = throttle.allow(Instant::now()) {
                tracing::error!("recording failed ({n} more suppressed): {e}");
            }
        }
    }
}

/// Wall-clock nanoseconds, the log time rosbag2 uses.
fn now_ns() -> u64 {
    egtqc_msgs::Time::now().as_nanos()
}

struct Outputs {
    joint_states: Publisher<JointState>,
    observation: Publisher<Observation>,
    clock: Publisher<Clock>,
    recording: Option<Recording>,
    failures: u64,
    throttle: Throttle,
    record_throttle: Throttle,
}

impl Outputs {
    fn publish_step(&mut self, bridge: &Bridge, observations: Vec<Observation>) {
        let joints = bridge.joint_state();
        let clock = bridge.clock();
        if let Some(rec) = &self.recording {
            for obs in &observations {
                rec.record(rec.observation, obs, &mut self.record_throttle);
            }
            rec.record(rec.joint_states, &joints, &mut self.record_throttle);
            rec.record(rec.clock, &clock, &mut self.record_throttle);
        }
        for obs in observations {
            let r = self.observation.publish(obs).map_err(|e| format!("{e:?}"));
            self.check(r, topics::OBSERVATION);
        }
        let r = self
            .joint_states
            .publish(joints)
            .map_err(|e| format!("{e:?}"));
        self.check(r, topics::JOINT_STATES);
        let r = self.clock.publish(clock).map_err(|e| format!("{e:?}"));
        self.check(r, topics::CLOCK);
    }

    fn record_command(&mut self, msg: &Float64MultiArray) {
        if let Some(rec) = &self.recording {
            rec.record(rec.commands, msg, &mut self.record_throttle);
        }
    }

    fn record_diagnostics(&mut self, msg: &egtqc_msgs::DiagnosticArray) {
        if let Some(rec) = &self.recording {
            rec.record(rec.diagnostics, msg, &mut self.record_throttle);
        }
    }

    fn check(&mut self, result: Result<(), String>, topic: &str) {
        if let Err(e) = result {
            self.failures += 1;
            if let Some(n) = self.throttle.allow(Instant::now()) {
                tracing::warn!("publishing on {topic} failed ({n} more suppressed): {e}");
            }
        }
    }
}

/// Runs the bridge until SIGINT/SIGTERM or the end of `opts.duration`.
///
/// # Errors
/// The task or the DDS entities cannot be created.
pub fn run(opts: &BridgeOptions, setup: NodeSetup) -> Result<RunSummary> {
    let env = egtqc_tasks::make(&opts.task).with_context(|| format!("task {}", opts.task))?;
    let mut bridge = Bridge::new(env, opts.seed);
    let period = Duration::from_secs_f64(bridge.env().control_timestep());
    let stop = Stop::install(opts.duration)?;

    let context = open_context(opts.domain_id, &opts.network)?;
    let mut node = RosNode::create(&context, setup)?;
    let mut out = Outputs {
        joint_states: node.publisher(topics::JOINT_STATES, control_loop_profile())?,
        observation: node.publisher(topics::OBSERVATION, control_loop_profile())?,
        clock: node.publisher(topics::CLOCK, control_loop_profile())?,
        recording: match &opts.record {
            Some(dir) => Some(Recording::create(&dir.join(topics::SIM_BRIDGE_NODE))?),
            None => None,
        },
        failures: 0,
        throttle: Throttle::new(Duration::from_secs(1)),
        record_throttle: Throttle::new(Duration::from_secs(1)),
    };
    let diagnostics_pub =
        node.publisher::<egtqc_msgs::DiagnosticArray>(topics::DIAGNOSTICS, default_profile())?;
    let commands = node.subscription::<Float64MultiArray>(topics::COMMANDS, default_profile())?;
    let reset = node.server::<Trigger>(topics::RESET, default_profile())?;
    node.start_spinner()?;
    tracing::info!(
        "sim_bridge {} on ROS domain {} ({:?}): task {}, control period {:.1} ms",
        node.fully_qualified_name(),
        opts.domain_id,
        opts.network,
        opts.task,
        period.as_secs_f64() * 1e3
    );

    let mut timing = LoopTiming::default();
    let mut bad_command_log = Throttle::new(Duration::from_secs(1));
    let mut next_tick = Instant::now();
    let mut last_step = Instant::now();
    let mut next_diagnostics = Instant::now() + Duration::from_secs(1);
    out.publish_step(&bridge, vec![bridge.observation()]);

    while !stop.should_stop() {
        let now = Instant::now();
        loop {
            match commands.take() {
                Ok(Some((msg, _))) => {
                    out.record_command(&msg);
                    if let Err(e) = bridge.offer_command(&msg.data, now) {
                        if let Some(n) = bad_command_log.allow(now) {
                            tracing::warn!("rejected command ({n} more suppressed): {e}");
                        }
                    }
                }
                Ok(None) => break,
                Err(e) => {
                    bridge.count_malformed();
                    if let Some(n) = bad_command_log.allow(now) {
                        tracing::warn!("undecodable command ({n} more suppressed): {e:?}");
                    }
                }
            }
        }
        while let Ok(Some((id, _))) = reset.receive_request() {
            let first = bridge.reset();
            let episode = first.episode;
            out.publish_step(&bridge, vec![first]);
            let response = TriggerResponse {
                success: true,
                message: format!("started episode {episode}"),
            };
            if let Err(e) = reset.send_response(id, response) {
                tracing::warn!("reset response not sent: {e:?}");
            }
        }

        let n = node.node();
        let realtime = params::get_bool(n, "realtime", true);
        let timeout = Duration::from_secs_f64(params::get_f64(n, "command_timeout", 0.5));
        let factor = params::get_f64(n, "real_time_factor", 1.0);
        let scaled_period = period.div_f64(factor);
        let due = if realtime {
            now >= next_tick
        } else {
            // Free-run until a controller shows up, then wait for its commands.
            bridge.has_fresh_command()
                || now.duration_since(last_step) >= timeout
                || bridge.counters().commands_accepted == 0
        };
        if due {
            if realtime {
                timing.record(now.duration_since(next_tick), scaled_period);
                next_tick += scaled_period;
                if next_tick < now {
                    next_tick = now + scaled_period; // re-base after an overrun
                }
            } else {
                next_tick = now;
            }
            match bridge.step(now, timeout) {
                Ok(observations) => out.publish_step(&bridge, observations),
                Err(e) => {
                    tracing::error!("task step failed, starting a new episode: {e}");
                    let first = bridge.reset();
                    out.publish_step(&bridge, vec![first]);
                }
            }
            last_step = now;
        }

        if now >= next_diagnostics {
            next_diagnostics = now + Duration::from_secs(1);
            let array = diagnostics_message(&bridge, &opts.task, &timing, out.failures, realtime);
            out.record_diagnostics(&array);
            if let Err(e) = diagnostics_pub.publish(array) {
                tracing::debug!("diagnostics not published: {e:?}");
            }
        }

        let wait = if realtime {
            next_tick
                .saturating_duration_since(Instant::now())
                .min(Duration::from_millis(1))
        } else {
            Duration::from_micros(100)
        };
        std::thread::sleep(wait);
    }

    let recorded = match out.recording.take() {
        Some(rec) => {
            let stats = rec.recorder.finish().context("finishing the bag")?;
            tracing::info!(
                "recorded {} messages into {} ({} dropped)",
                stats.bag.message_count,
                opts.record
                    .as_deref()
                    .unwrap_or(Path::new(""))
                    .join(topics::SIM_BRIDGE_NODE)
                    .display(),
                stats.dropped
            );
            Some(stats)
        }
        None => None,
    };
    let c = bridge.counters();
    Ok(RunSummary {
        recorded_messages: recorded.as_ref().map_or(0, |s| s.bag.message_count),
        recording_dropped: recorded.as_ref().map_or(0, |s| s.dropped),
        steps: c.steps,
        episodes: c.episodes,
        commands_accepted: c.commands_accepted,
        commands_rejected: c.commands_wrong_length + c.commands_non_finite,
        watchdog_steps: c.watchdog_steps,
        malformed: c.malformed,
        publish_failures: out.failures,
        timing: timing.summary(),
    })
}

fn diagnostics_message(
    bridge: &Bridge,
    task: &str,
    timing: &LoopTiming,
    publish_failures: u64,
    realtime: bool,
) -> egtqc_msgs::DiagnosticArray {
    let c = bridge.counters();
    let t = timing.summary();
    let rejected = c.commands_wrong_length + c.commands_non_finite + c.malformed;
    let (level, message) = if rejected > 0 {
        (
            DiagnosticLevel::Warn,
            format!("{rejected} commands rejected"),
        )
    } else if c.watchdog_steps > 0 && c.commands_accepted > 0 {
        (
            DiagnosticLevel::Warn,
            format!("{} steps without a fresh command", c.watchdog_steps),
        )
    } else {
        (DiagnosticLevel::Ok, "running".to_string())
    };
    let values = vec![
        KeyValue::new("task", task),
        KeyValue::new("realtime", realtime),
        KeyValue::new("steps", c.steps),
        KeyValue::new("episodes", c.episodes),
        KeyValue::new("commands_accepted", c.commands_accepted),
        KeyValue::new("commands_wrong_length", c.commands_wrong_length),
        KeyValue::new("commands_non_finite", c.commands_non_finite),
        KeyValue::new("commands_malformed", c.malformed),
        KeyValue::new("commands_clipped", c.commands_clipped),
        KeyValue::new("watchdog_steps", c.watchdog_steps),
        KeyValue::new("publish_failures", publish_failures),
        KeyValue::new("loop_late_p50_us", format!("{:.1}", t.p50_us)),
        KeyValue::new("loop_late_p99_us", format!("{:.1}", t.p99_us)),
        KeyValue::new("loop_overruns", t.overruns),
    ];
    diagnostics::array(vec![diagnostics::status(
        level,
        "sim_bridge: simulation",
        message,
        task,
        values,
    )])
}
