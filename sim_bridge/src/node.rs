//! The DDS shell of the bridge: entities, the loop that feeds commands and resets to the
//! [`Bridge`] and steps it when the [`Pacer`] says so, publishing (and recording) what comes
//! out.
//!
//! Shutdown order: the bag is finished, then the DDS entities are dropped, then the node
//! (whose spinner is joined), then the participant, so RustDDS removes every reader and
//! writer while its event loop still runs.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use egtqc_core::env::{Env, EnvError};
use egtqc_msgs::srv::Trigger;
use egtqc_msgs::{
    Clock, DiagnosticArray, Float64MultiArray, JointState, Observation, TriggerRequest,
    TriggerResponse,
};
use egtqc_ros::params::{ParamSpec, TypedParams};
use egtqc_ros::qos::{control_loop_profile, default_profile};
use egtqc_ros::{
    open_context, topics, BagTopic, Network, NodeSetup, Recording, RecordingError, RosError,
    RosNode, Stop, Throttle,
};
use egtqc_tasks::dynamics::{make_shifted, Dynamics, ShiftError};
use ros2_client::{Publisher, Server, Subscription};
use thiserror::Error;

use crate::bridge::Bridge;
use crate::pacing::{Demand, Pacer};
use crate::params::{self, BridgeParams};
use crate::report::{diagnostics_message, RunSummary};

/// How the bridge is started.
#[derive(Clone, Debug)]
pub struct BridgeOptions {
    /// Task to simulate.
    pub task: String,
    /// Seed of the first episode's reset (episode k uses seed + k).
    pub seed: u64,
    /// ROS domain.
    pub domain_id: u16,
    /// DDS interfaces.
    pub network: Network,
    /// Run time limit, if any.
    pub duration: Option<Duration>,
    /// Record the session into `DIR/sim_bridge`.
    pub record: Option<PathBuf>,
}

/// Why the bridge could not run.
#[derive(Debug, Error)]
pub enum BridgeError {
    /// The task cannot be built. (The cause is the error's source, which `{:#}` prints after
    /// this message: naming it here too printed it twice.)
    #[error("task {task}")]
    Task {
        /// Task name.
        task: String,
        /// Why.
        #[source]
        source: EnvError,
    },
    /// The dynamics shift does not fit the task (a model shift of Pendulum, say).
    #[error("dynamics {dynamics} on task {task}")]
    Dynamics {
        /// Task name.
        task: String,
        /// The shift asked for.
        dynamics: Dynamics,
        /// Why.
        #[source]
        source: Box<ShiftError>,
    },
    /// The task's control period is not a usable duration.
    #[error("task {task} has control period {seconds} s")]
    Period {
        /// Task name.
        task: String,
        /// The period it reports.
        seconds: f64,
    },
    /// DDS, names, parameters or signals.
    #[error(transparent)]
    Ros(#[from] RosError),
    /// The session bag.
    #[error(transparent)]
    Recording(#[from] RecordingError),
}

/// The parameters `ros2 param` sees, with their defaults (see [`BridgeParams::declare`]).
pub fn parameters(realtime: bool, dynamics: &Dynamics) -> Vec<ParamSpec> {
    BridgeParams::declare(realtime, dynamics)
}

/// Builds `task` with the dynamics shift `dynamics` applied (none for the identity).
///
/// # Errors
/// [`BridgeError::Task`] when the task cannot be built, [`BridgeError::Dynamics`] when the
/// shift does not apply to it.
pub fn make_task(task: &str, dynamics: &Dynamics) -> Result<Box<dyn Env>, BridgeError> {
    make_shifted(task, dynamics).map_err(|e| match e {
        ShiftError::Env(source) => BridgeError::Task {
            task: task.to_string(),
            source,
        },
        source => BridgeError::Dynamics {
            task: task.to_string(),
            dynamics: *dynamics,
            source: Box::new(source),
        },
    })
}

/// Runs the bridge until SIGINT/SIGTERM or the end of `opts.duration`.
///
/// The task is built with the `dynamics` parameter's shift (read-only from here on, see
/// [`params::freeze`]).
///
/// # Errors
/// [`BridgeError`]: the task, the dynamics, the DDS entities, a bad parameter or the bag.
pub fn run(opts: &BridgeOptions, mut setup: NodeSetup) -> Result<RunSummary, BridgeError> {
    let mut params = BridgeParams::from_specs(&setup.params)?;
    params::freeze(&mut setup.params);
    let dynamics = params.dynamics;
    let env = make_task(&opts.task, &dynamics)?;
    let mut bridge = Bridge::new(env, opts.seed);
    let seconds = bridge.env().control_timestep();
    let period = Duration::try_from_secs_f64(seconds)
        .ok()
        .filter(|p| !p.is_zero())
        .ok_or_else(|| BridgeError::Period {
            task: opts.task.clone(),
            seconds,
        })?;
    let stop = Stop::install(opts.duration)?;
    // Declared before the shell: the participant outlives the entities (see the module docs).
    let context = open_context(opts.domain_id, &opts.network)?;
    let mut shell = Shell::create(&context, setup, opts, &dynamics)?;
    tracing::info!(
        "sim_bridge {} on ROS domain {} ({:?}): task {}, dynamics {}, control period {:.1} ms",
        shell.node.fully_qualified_name(),
        opts.domain_id,
        opts.network,
        opts.task,
        dynamics,
        period.as_secs_f64() * 1e3
    );
    let mut pacer = Pacer::new(period, Instant::now());
    shell.publish_step(&bridge, vec![bridge.observation()]);
    while !stop.should_stop() {
        let now = Instant::now();
        shell.take_commands(&mut bridge, now);
        shell.serve_resets(&mut bridge);
        shell.apply_parameter_changes(&mut params);
        let demand = Demand {
            fresh_command: bridge.has_fresh_command(),
            controlled: bridge.counters().commands_accepted > 0,
        };
        if pacer.due(now, &params, demand) {
            shell.step(&mut bridge, now, params.command_timeout);
        }
        if pacer.diagnostics_due(now) {
            let array = diagnostics_message(
                &bridge,
                &opts.task,
                pacer.timing(),
                shell.failures,
                params.realtime,
                &dynamics,
            );
            shell.publish_diagnostics(array);
        }
        std::thread::sleep(pacer.nap(Instant::now(), &params));
    }
    let failures = shell.failures;
    let recorded = shell.close()?;
    Ok(RunSummary::new(
        &bridge,
        failures,
        pacer.timing(),
        recorded.as_ref(),
    ))
}

/// The session bag: what the bridge published and the commands it accepted.
struct BridgeBag {
    rec: Recording,
    observation: BagTopic<Observation>,
    joint_states: BagTopic<JointState>,
    clock: BagTopic<Clock>,
    commands: BagTopic<Float64MultiArray>,
    diagnostics: BagTopic<DiagnosticArray>,
}

impl BridgeBag {
    /// Creates the bag; its metadata.yaml will hold `custom_data: {dynamics: <canonical>}`
    /// (`none` for the unshifted task).
    fn create(dir: &Path, dynamics: &Dynamics) -> Result<Self, RecordingError> {
        let mut rec = Recording::create(dir)?;
        rec.set_custom_data("dynamics", dynamics.to_string());
        Ok(Self {
            observation: rec.topic(topics::OBSERVATION)?,
            joint_states: rec.topic(topics::JOINT_STATES)?,
            clock: rec.topic(topics::CLOCK)?,
            commands: rec.topic(topics::COMMANDS)?,
            diagnostics: rec.topic(topics::DIAGNOSTICS)?,
            rec,
        })
    }
}

/// The bridge's DDS entities. Field order is drop order: entities, then the node.
struct Shell {
    joint_states: Publisher<JointState>,
    observation: Publisher<Observation>,
    clock: Publisher<Clock>,
    diagnostics: Publisher<DiagnosticArray>,
    commands: Subscription<Float64MultiArray>,
    reset: Server<TriggerRequest, TriggerResponse>,
    bag: Option<BridgeBag>,
    /// Publishes that failed.
    failures: u64,
    publish_warn: Throttle,
    command_warn: Throttle,
    node: RosNode,
}

impl Shell {
    fn create(
        context: &ros2_client::Context,
        setup: NodeSetup,
        opts: &BridgeOptions,
        dynamics: &Dynamics,
    ) -> Result<Self, BridgeError> {
        let mut node = RosNode::create(context, setup)?;
        let mut shell = Self {
            joint_states: node.publisher(topics::JOINT_STATES, control_loop_profile())?,
            observation: node.publisher(topics::OBSERVATION, control_loop_profile())?,
            clock: node.publisher(topics::CLOCK, control_loop_profile())?,
            diagnostics: node.publisher(topics::DIAGNOSTICS, default_profile())?,
            commands: node.subscription(topics::COMMANDS, default_profile())?,
            reset: node.server::<Trigger>(topics::RESET, default_profile())?,
            bag: match &opts.record {
                Some(dir) => Some(BridgeBag::create(
                    &dir.join(topics::SIM_BRIDGE_NODE),
                    dynamics,
                )?),
                None => None,
            },
            failures: 0,
            publish_warn: Throttle::new(Duration::from_secs(1)),
            command_warn: Throttle::new(Duration::from_secs(1)),
            node,
        };
        shell.node.start_spinner()?;
        Ok(shell)
    }

    /// Every command that arrived, in order (recorded whether or not the bridge takes it).
    fn take_commands(&mut self, bridge: &mut Bridge, now: Instant) {
        loop {
            match self.commands.take() {
                Ok(Some((msg, _))) => {
                    if let Some(bag) = &mut self.bag {
                        bag.rec.record(bag.commands, &msg);
                    }
                    if let Err(e) = bridge.offer_command(&msg.data, now) {
                        if let Some(n) = self.command_warn.allow(now) {
                            tracing::warn!("rejected command ({n} more suppressed): {e}");
                        }
                    }
                }
                Ok(None) => break,
                Err(e) => {
                    bridge.count_malformed();
                    if let Some(n) = self.command_warn.allow(now) {
                        tracing::warn!("undecodable command ({n} more suppressed): {e:?}");
                    }
                }
            }
        }
    }

    /// `reset` requests: a new episode each, answered with its number.
    fn serve_resets(&mut self, bridge: &mut Bridge) {
        while let Ok(Some((id, _))) = self.reset.receive_request() {
            let first = bridge.reset();
            let episode = first.episode;
            self.publish_step(bridge, vec![first]);
            let response = TriggerResponse {
                success: true,
                message: format!("started episode {episode}"),
            };
            if let Err(e) = self.reset.send_response(id, response) {
                tracing::warn!("reset response not sent: {e:?}");
            }
        }
    }

    fn apply_parameter_changes(&self, params: &mut BridgeParams) {
        for change in self.node.parameter_changes() {
            if let Err(e) = params.set(&change.name, &change.value) {
                tracing::warn!("parameter {} not applied: {e}", change.name);
            }
        }
    }

    /// One control step; a failing step starts a new episode.
    fn step(&mut self, bridge: &mut Bridge, now: Instant, timeout: Duration) {
        match bridge.step(now, timeout) {
            Ok(observations) => self.publish_step(bridge, observations),
            Err(e) => {
                tracing::error!("task step failed, starting a new episode: {e}");
                let first = bridge.reset();
                self.publish_step(bridge, vec![first]);
            }
        }
    }

    /// The observations of a step, then `/joint_states` and `/clock` of the state after it.
    fn publish_step(&mut self, bridge: &Bridge, observations: Vec<Observation>) {
        let joints = bridge.joint_state();
        let clock = bridge.clock();
        if let Some(bag) = &mut self.bag {
            for obs in &observations {
                bag.rec.record(bag.observation, obs);
            }
            bag.rec.record(bag.joint_states, &joints);
            bag.rec.record(bag.clock, &clock);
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

    fn publish_diagnostics(&mut self, array: DiagnosticArray) {
        if let Some(bag) = &mut self.bag {
            bag.rec.record(bag.diagnostics, &array);
        }
        if let Err(e) = self.diagnostics.publish(array) {
            tracing::debug!("diagnostics not published: {e:?}");
        }
    }

    fn check(&mut self, result: Result<(), String>, topic: &str) {
        if let Err(e) = result {
            self.failures += 1;
            if let Some(n) = self.publish_warn.allow(Instant::now()) {
                tracing::warn!("publishing on {topic} failed ({n} more suppressed): {e}");
            }
        }
    }

    /// Finishes the bag, then drops the entities and the node in order.
    fn close(mut self) -> Result<Option<egtqc_bag::RecordStats>, BridgeError> {
        let recorded = match self.bag.take() {
            Some(bag) => Some(bag.rec.finish()?),
            None => None,
        };
        drop(self);
        Ok(recorded)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use egtqc_bag::BagReader;

    #[test]
    fn the_bag_metadata_names_the_dynamics() {
        let dir = tempfile::tempdir().unwrap();
        for (name, text) in [("shifted", "friction=0.5,mass=2"), ("plain", "")] {
            let dynamics: Dynamics = text.parse().unwrap();
            let bag = dir.path().join(name);
            let mut b = BridgeBag::create(&bag, &dynamics).unwrap();
            b.rec
                .record(b.commands, &Float64MultiArray::from_vec(vec![0.5]));
            b.rec.finish().unwrap();
            let reader = BagReader::open(&bag).unwrap();
            let custom = reader.metadata().unwrap().custom_data.clone().unwrap();
            let want = if text.is_empty() {
                "none"
            } else {
                "mass=2,friction=0.5"
            };
            assert_eq!(custom["dynamics"], want);
            assert_eq!(custom["dynamics"].parse::<Dynamics>().unwrap(), dynamics);
        }
    }

    #[test]
    fn tasks_are_built_with_their_shift_and_bad_shifts_are_named() {
        let d: Dynamics = "action_delay=1".parse().unwrap();
        assert!(make_task("pendulum", &d).is_ok());
        let err = make_task("pendulum", &"mass=2".parse().unwrap())
            .err()
            .unwrap();
        assert!(matches!(err, BridgeError::Dynamics { .. }), "{err}");
        let msg = err.to_string();
        assert!(msg.contains("mass") && msg.contains("pendulum"), "{msg}");
        assert!(matches!(
            make_task("walker-fly", &d).err().unwrap(),
            BridgeError::Task { .. }
        ));
    }
}
